# Parameters of the route provider node (the README's demo scenario; see planner.param.yaml)
/**:
  ros__parameters:
    # read-only (read at start)
    vehicle_config: ""          # '' = the shipped config/vehicle.yaml
    physics_preset: physical    # physical | paper
    solver_config: ""           # '' = the shipped config/solver.yaml (its time_step is the route's)
    drive_file: ""              # '' = the shipped drive
    bag: ""                     # take the route from a recorded bag instead
    start: 0.0                  # s
    duration: 1903.0            # s (0 = to the end)
    route_id: 1
    horizon: 0.0                # s of prediction ahead (0 = whole trip)
    seed: 0
    # live
    update_period: 10           # steps between predictions (with any error or a horizon)
    noise_std: 0.0              # m/s, AR(1) speed prediction noise
    noise_correlation: 0.95
    profile: trace              # trace | segment_mean | speed_limit (navigation-grade road segments)
    segment_length: 500.0       # m
    speed_bias: 0.0             # -, relative (+0.15: predicted 15 % too fast)
    grade_bias: 0.0             # -, added to the road's grade
    min_subscribers: 0          # wait for this many ems/route subscribers before each prediction (recorded loop: 2)
    match_timeout: 60.0         # s (wall), the most that wait lasts (a planner compiling its kernels takes ~20 s to subscribe)
    # rclpy's own (live)
    use_sim_time: true          # stamps on the simulated powertrain's /clock
