# Parameters of the simulated powertrain node (the README's demo scenario; see planner.param.yaml)
/**:
  ros__parameters:
    # read-only (read at start)
    vehicle_config: ""          # '' = the shipped config/vehicle.yaml
    physics_preset: physical    # physical | paper
    solver_config: ""           # '' = the shipped config/solver.yaml (its time_step is the drive's)
    drive_file: ""              # '' = data/cycles/vail_to_golden_i70.csv
    start: 0.0                  # s, segment start
    duration: 1903.0            # s, segment length (0 = to the end of the drive, 5905 s)
    soc_initial: 0.9            # -
    mode: lockstep              # lockstep | realtime
    substeps: 10                # internal integration steps per drive step
    route_id: 1
    summary_file: ""            # write a JSON summary here at the end
    fallback_soc_target: 0.3    # -, the fallback rule (CD-CS, for missing or invalid set-points) depletes to it
    # live
    speed_factor: 1.0           # realtime: drive seconds per wall second
    max_rate: 200.0             # lockstep: at most this many steps per wall second (0 = unlimited)
    setpoint_timeout: 0.5       # s (wall), lockstep wait per step before the fallback rule runs
    startup_timeout: 120.0      # s (wall), wait for the planner's first set-point
    min_subscribers: 0          # wait for this many subscribers on every stream before driving (a recorded loop: 2)
