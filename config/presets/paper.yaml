# Physics preset "paper": the assumptions of the paper (and of ems_dp up to 0.1), kept so that the
# paper-replication figures stay reproducible. Applied on top of vehicle.yaml with `--preset paper`
# (CLI) or the `physics_preset` parameter (nodes). Each field replaces the one of vehicle.yaml.
overrides:
  ambient:
    air_density_model: constant   # 1.2 kg/m^3 at any elevation
    air_density: 1.2
  engine:
    full_load_altitude: none      # the map's full load at any elevation
  motor:
    placeholder_losses: extrapolate
  inverter:
    included_in_motor_map: false  # 0.92 applied on top of the motor + controller map
    losses: efficiency
