# Predicted route ahead of the vehicle on a uniform time grid. SI units (REP-103).
# `slope`, `elevation` or both are filled, each with the same length as `speed`. Both: the slope is the
# road grade and the elevation the altitude for the air density. Elevation only: the planner derives the
# slope from it. Slope only: the planner takes the configured default elevation for the air density.

std_msgs/Header header        # stamp: time the prediction was made
uint32 route_id               # identifies one drive; a new id means a new trip (plan from scratch)
uint32 start_step             # drive step index of the first sample
float64 start_time            # s, drive time of the first sample (= start_step * time_step)
float64 time_step             # s, sample spacing (> 0; must equal the planner's table time step)
float64[] speed               # m/s, predicted vehicle speed at each sample (finite, >= 0)
float64[] elevation           # m above sea level at each sample (empty: not known)
float64[] slope               # -, sin(road angle) at each sample, uphill positive (empty: derive from elevation)
bool ends_trip                # true if the last sample is the end of the trip (the final-SOC target applies there)
float64 trip_remaining_distance  # m, from the first sample to the end of the trip (0 = unknown); with a
                                 # shorter horizon the planner spends the battery in proportion to distance
uint32 next_update_step       # drive step at which the source will publish its next prediction (0: not
                              # announced); a deterministic (lockstep) planner waits for it before that step
