# Powertrain set-point for one drive step, from the energy-management planner. SI units (REP-103).

uint8 MODE_STANDSTILL = 0     # vehicle held by the brakes, engine off
uint8 MODE_ELECTRIC = 1       # clutch open, engine off, motor drives / regenerates
uint8 MODE_HYBRID = 2         # clutch closed, engine on, engine + motor torque = request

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
