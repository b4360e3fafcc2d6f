# State of the (simulated) powertrain after a drive step. SI units (REP-103).

uint8 EVENT_CLUTCH_SLIP = 1        # below the engine's coupled speed: clutch slipping
uint8 EVENT_ENGINE_CLAMPED = 2     # engine torque set-point above full load: clamped
uint8 EVENT_MOTOR_SATURATED = 4    # motor torque or battery power limit reached
uint8 EVENT_UNMET_TRACTION = 8     # demand above what the powertrain delivered

std_msgs/Header header             # stamp: drive time at the end of the step
uint32 route_id
uint32 step                        # number of steps completed (the next set-point needed is for this step)
float64 speed                      # m/s, vehicle speed
float64 speed_target               # m/s, drive-cycle speed at this time
float64 distance                   # m, driven since the start
float64 soc                        # -, battery state of charge (0..1)
float64 fuel_used                  # kg, since the start
float64 engine_speed               # rad/s, engine shaft (0 if declutched)
float64 engine_torque              # N m, step mean
float64 motor_speed                # rad/s
float64 motor_torque               # N m, step mean
float64 friction_brake_torque      # N m at the wheels, step mean (<= 0)
float64 battery_power              # W, internal battery power, step mean (discharge > 0)
uint8 gear
uint8 mode                         # SetPoint.MODE_*
uint8 events                       # EVENT_* bits during the step
bool fallback                      # the step ran on the built-in safe fallback rule
uint32 fallback_steps              # total steps run on the fallback so far
bool finished                      # the drive has ended
