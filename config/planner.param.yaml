# Parameters of the planner node (ros2 run ems_dp planner --ros-args --params-file config/planner.param.yaml).
# The shipped files together are the README's demo: the first 1903 s of the Vail -> Golden drive, SOC 0.9 to
# 0.3, lockstep at 200 steps/s against powertrain_sim (closed_loop.launch.py; `ems-dp loop --duration 1903`).
/**:
  ros__parameters:
    # read at configure (changed only while unconfigured)
    vehicle_config: ""          # '' = the shipped config/vehicle.yaml
    physics_preset: physical    # physical | paper
    solver_config: ""           # '' = the shipped config/solver.yaml
    cache_dir: ""               # '' = $EMS_DP_CACHE_DIR or ~/.cache/ems_dp/tables
    preallocate_steps: 2000     # route steps whose solver memory is reserved at configure (<= cost_to_go_mb)
    strategy: ltdp              # ltdp | ecms (plans) | aecms | cdcs (a decision per step, no plans)
    execution: demand           # demand: each step decided at ems/driver_demand against the plan | plan
    # live (ros2 param set takes effect at once; a new soc_target replans with trigger "parameter")
    soc_target: 0.3             # -, final SOC at the end of the trip (charge-depleting)
    soc_drift_threshold: 0.01   # -, replan when the measured SOC leaves the plan by more
    replan_period_steps: 60     # steps between periodic replans (0 = off)
    diagnostics_period: 1.0     # s
    battery_timeout: 3.0        # s, battery-state stamp older than this: diagnostics warn
    stale_limit: 10.0           # s, older than this: rejected, and no set-points from the old plan
    route_max_age: 0.0          # s, route prediction older than this is stale (0 = never; use with a horizon)
    deterministic: true         # lockstep: wait for replans and announced predictions (false on a vehicle)
    max_wait: 2.0               # s (wall), the longest such a wait
    # read-only
    min_subscribers: 0          # wait for this many ems/setpoint subscribers before the first set-point (recorded loop: 2)
    autostart: true             # configure + activate without a lifecycle manager
    # rclpy's own (live)
    use_sim_time: true          # the simulated powertrain publishes /clock; false on a vehicle
