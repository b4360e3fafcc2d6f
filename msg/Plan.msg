# The whole planned trajectory from `start_step` to the end of the route. SI units (REP-103).
# Arrays have one entry per step, except `soc` (one per step boundary: steps + 1).

uint8 STATUS_OK = 0
uint8 STATUS_BEST_EFFORT = 1       # some steps demand more than the drivetrain delivers (see flags)
uint8 STATUS_TARGET_ADJUSTED = 2   # final-SOC target unreachable: planned to the nearest reachable one
uint8 STATUS_FAILED = 3            # no plan could be made (message says why)

uint8 FLAG_BRAKE_BELOW_TABLE = 1   # braking beyond the tables' range: friction brakes take the rest
uint8 FLAG_BEYOND_DRIVETRAIN = 2   # demand above the drivetrain's capability: best effort
uint8 FLAG_SPEED_BEYOND_TABLE = 4  # speed above the tables' top speed

std_msgs/Header header             # stamp: time the plan was finished
uint32 route_id
uint32 plan_id
uint32 start_step                  # drive step index of the first planned step
float64 time_step                  # s
uint8 status                       # STATUS_*
string message                     # human-readable detail for non-OK status
string trigger                     # what caused the replan: initial, route, soc_drift, periodic, parameter
builtin_interfaces/Time route_stamp  # header stamp of the route prediction the plan was made from
float64 solve_time                 # s, wall time of the solve
float64 soc_initial                # -, measured SOC the plan starts from
float64 soc_target                 # -, requested final SOC
float64 soc_target_used            # -, final SOC planned for
float64 fuel_predicted             # kg, predicted fuel over the plan
uint8[] gear                       # per step, 1..G, 0 = neutral
uint8[] mode                       # per step, SetPoint.MODE_*
float64[] engine_torque            # N m per step
float64[] motor_torque             # N m per step
float64[] soc                      # -, predicted SOC at each step boundary
float64[] fuel                     # kg per step, predicted
uint8[] flags                      # per step, FLAG_* bits
float64[] equivalence_factor       # -, per step: energy price along the planned trajectory (see SetPoint)
