# Grids of the solvers. They are part of the table-cache key (a change rebuilds the tables).

time_step: 1.0                # s, DP time grid (paper: 1 s)
energy_step: 1000.0           # J, battery-energy grid (paper: 1 kJ)

tables:
  # Wheel-power axis, W. The paper's +-40 kW does not cover its own drivetrain; this covers the real
  # range: traction up to what 51 kW engine + battery-limited motor can deliver at the wheels, braking
  # down to where regeneration is saturated at every speed (beyond it friction brakes take the rest, so a
  # deeper braking demand has the same edges as the lowest row; a traction demand above the top row is
  # infeasible and reported).
  power_min: -120000.0
  power_max: 110000.0
  power_step: 1000.0          # W (paper: 1 kW)
  speed_max_kmh: 160.0        # km/h (paper: 0..160)
  speed_step_kmh: 1.0         # km/h (paper: 1 km/h)
  # Battery-energy change per step is covered from the largest charge to the largest discharge the
  # battery current limits allow; the axis is derived from vehicle.yaml, not set here.

standard_dp:
  # J, battery-energy grid of the reference DP. Its cost-to-go is interpolated between grid nodes, and
  # it converges slowly: UDDS 0.6 -> 0.5 fuel is +0.11 % at 1000 J, +0.021 % at 250 J, +0.004 % at 125 J
  # against 62.5 J, so the reference runs at 125 J (LT-DP's lattice needs no interpolation: 1000 J).
  energy_step: 125.0
  motor_torque_step: 1.0      # N m, control grid of the reference DP (0.25 N m changes fuel by < 0.002 %)
