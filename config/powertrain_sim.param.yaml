# Parameters of the simulated powertrain node
/**:
  ros__parameters:
    drive_file: ""              # '' = data/cycles/vail_to_golden_i70.csv
    start: 0.0                  # s, segment start
    duration: 0.0               # s, segment length (0 = to the end)
    soc_initial: 0.9            # -
    mode: lockstep              # lockstep | realtime
    speed_factor: 1.0           # realtime: drive seconds per wall second
    max_rate: 0.0               # lockstep: at most this many steps per wall second (0 = unlimited)
    setpoint_timeout: 0.5       # s (wall), lockstep wait per step before the fallback rule runs
    startup_timeout: 120.0      # s (wall), wait for the planner's first set-point
    substeps: 10                # internal integration steps per drive step
    route_id: 1
    vehicle_config: ""
    summary_file: ""
