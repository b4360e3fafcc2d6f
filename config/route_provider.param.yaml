# Parameters of the route provider node
/**:
  ros__parameters:
    drive_file: ""              # '' = the shipped drive
    bag: ""                     # take the route from a recorded bag instead
    start: 0.0                  # s
    duration: 0.0               # s (0 = to the end)
    route_id: 1
    horizon: 0.0                # s of prediction ahead (0 = whole trip)
    update_period: 10           # steps between horizon updates
    noise_std: 0.0              # m/s, AR(1) speed prediction noise
    noise_correlation: 0.95
    seed: 0
