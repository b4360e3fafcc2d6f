# Parameters of the planner node (ros2 run ems_dp planner --ros-args --params-file config/planner.param.yaml)
/**:
  ros__parameters:
    vehicle_config: ""          # '' = the shipped config/vehicle.yaml
    solver_config: ""           # '' = the shipped config/solver.yaml
    cache_dir: ""               # '' = $EMS_DP_CACHE_DIR or ~/.cache/ems_dp/tables
    soc_target: 0.3             # -, final SOC at the end of the trip (charge-depleting)
    soc_drift_threshold: 0.01   # -, replan when the measured SOC leaves the plan by more
    replan_period_steps: 60     # steps between periodic replans (0 = off)
    preallocate_steps: 2000     # route steps whose solver memory (~47 kB/step) is reserved at configure
    diagnostics_period: 1.0     # s
    battery_timeout: 3.0        # s, battery-state stamp older than this: diagnostics warn
    stale_limit: 10.0           # s, older than this: rejected, and no set-points from the old plan
    route_max_age: 0.0          # s, route prediction older than this is stale (0 = never; use with a horizon)
    use_sim_time: false         # true when the powertrain (e.g. powertrain_sim) publishes /clock
    autostart: true             # configure + activate without a lifecycle manager
