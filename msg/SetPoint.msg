# Powertrain set-point for one drive step, from the energy-management planner. SI units (REP-103).

uint8 MODE_STANDSTILL = 0     # vehicle held by the brakes, engine off
uint8 MODE_ELECTRIC = 1       # clutch open, engine off, motor drives / regenerates
uint8 MODE_HYBRID = 2         # clutch closed, engine on, engine + motor torque = request

uint8 DECISION_PLANNED = 0    # the plan's set-point for the predicted demand (execution `plan`)
uint8 DECISION_VALUE = 1      # decided at the driver's demand against the plan's cost-to-go
uint8 DECISION_PRICE = 2      # decided at the driver's demand at a constant energy price (ECMS; past a plan)
uint8 DECISION_CONTROLLER = 3 # a controller's decision (A-ECMS, CD-CS)

std_msgs/Header header        # stamp: drive time of the start of the step
uint32 route_id               # route the plan was made for
uint32 plan_id                # plan that produced this set-point (increments per replan)
uint32 step                   # drive step index this set-point applies to
uint8 gear                    # 1..number of gears; 0 = neutral (standstill)
uint8 mode                    # MODE_*
bool clutch_closed            # engine coupled to the drive shaft
bool engine_on                # engine running (fuelled)
float64 engine_torque         # N m at the engine shaft (>= 0)
float64 motor_torque          # N m at the motor shaft, feed-forward (motoring > 0, generating < 0)
float64 soc_predicted         # -, planned SOC at the end of the step (0..1)
float64 equivalence_factor    # -, energy price of the decision: 1 J of battery energy is worth
                              # equivalence_factor / LHV kg of fuel (NaN: none). A stack that keeps its
                              # own torque split can minimise fuel + equivalence_factor * dE / LHV
float64 demand_power          # W, the driver's wheel power the set-point was decided for (NaN: planned)
uint8 decision                # DECISION_*
