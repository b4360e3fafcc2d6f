# The driver's request for one drive step, published by the powertrain (the vehicle's pedal
# interpretation, or the simulated driver) before it needs the step's set-point. SI units (REP-103).
# The planner decides the step's gear and torques for this demand (execution `demand`).

std_msgs/Header header        # stamp: drive time of the start of the step
uint32 route_id               # route (trip) the demand belongs to
uint32 step                   # drive step index the demand is for
float64 wheel_power           # W at the wheels, mean over the step (traction > 0, braking < 0)
float64 speed                 # m/s, mean vehicle speed over the step (>= 0)
bool stopped                  # standstill step: the brakes hold the car, no traction
float64 air_density           # kg/m^3, ambient air density in the step (the engine's full load depends
                              # on it); 0: not measured, the planner takes its route prediction's
