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
  # m, elevation axis of the tables where the engine's full load falls with altitude
  # (engine.full_load_altitude: air_density): the gear named per cell at the air density of each elevation
  # 0, step, .. max. The online solve evaluates every edge exactly at the step's own air density, and
  # takes the tables' gears of the two elevation rows around it (above max: the top row). Without derating
  # (or with the constant air model) the tables have one row.
  elevation_max: 5000.0
  elevation_step: 1000.0
  # Battery-energy change per step is covered from the largest charge to the largest discharge the
  # battery current limits allow; the axis is derived from vehicle.yaml, not set here.

ltdp:
  # MB of memory for one solve's cost-to-go. Beyond it the lattice keeps checkpoint rows only and sweeps
  # the rows between two of them again as the path reaches them: the same plan, no measurable extra time
  # (all rows of a cold 2 h plan would take ~280 MB; a replan's band search ~16 MB).
  cost_to_go_mb: 16.0

prediction:
  # What the planner makes of a route prediction before planning on it (ems_dp/prediction_trust.py). Not
  # part of the table key. Each new prediction is averaged with the earlier ones of the same steps (the
  # newest weighs ensemble_weight, the first few evenly): noise that is new at every update shrinks, a
  # prediction that agrees with itself is unchanged. Its fast part (speed minus its slow_window_s moving
  # average) is weighed by how well the fast parts predicted trust_lead_s ahead matched what was then
  # driven, and the variance it leaves unexplained is made up with the fast part of the last replay_s
  # driven (a smoothed navigation-grade prediction gets the road's stops and accelerations back; a
  # perfect one is used as it is). Chosen on the prediction-error study's five cases
  # (benchmarks/prediction_error.py).
  ensemble_weight: 0.15       # -, 1 = the newest prediction alone
  slow_window_s: 40.0         # s
  trust_lead_s: 60.0          # s
  replay_s: 600.0             # s
  min_evidence_s: 60.0        # s of driving compared before the fast part is judged

dp:
  # J, battery-energy grid of the reference DP. Its cost-to-go is interpolated between grid nodes, and
  # it converges slowly: UDDS 0.6 -> 0.5 fuel is +0.11 % at 1000 J, +0.021 % at 250 J, +0.004 % at 125 J
  # against 62.5 J, so the reference runs at 125 J (LT-DP's lattice needs no interpolation: 1000 J).
  energy_step: 125.0
  motor_torque_step: 1.0      # N m, control grid of the reference DP (0.25 N m changes fuel by < 0.002 %)

strategies:
  # The baselines compared with the DP plans (ems-dp compare --strategies; the planner's `strategy`).
  # Equivalence factors s are dimensionless: a step costs fuel + s * dE / LHV, dE the battery's internal
  # energy change (J, > 0 discharging) and LHV the fuel's lower heating value.
  # s that values a final SOC above or below the target when strategies are compared at equal final SOC:
  # the marginal fuel value of battery energy, as the ECMS factors bisected on the five shipped drive
  # cases measure it (2.14..2.43, mean 2.31; README "Baselines")
  soc_correction_factor: 2.3
  ecms:                       # constant s, bisected offline on the whole trip so it ends at the target
    factor_min: 0.0
    factor_max: 10.0
    soc_tolerance: 0.0001     # -, bisection stops when the final SOC is this close above the target
  # aecms and cdcs were tuned once, on WLTC 3b from SOC 0.9 to 0.6 (a grid: factor_initial 2.0..2.6,
  # kp 5..160, ki 0 / 0.01; engine_on_power 2.5..40 kW, soc_band 0.01..0.04): the least SOC-corrected fuel
  # among the settings that end within 0.01 of the target. The other drives were not used for tuning.
  aecms:                      # s adapted online from SOC feedback to a distance-proportional SOC reference
    factor_initial: 2.2
    kp: 5.0                   # 1 per unit SOC error
    ki: 0.01                  # 1 per (unit SOC error * s)
    factor_min: 0.0
    factor_max: 10.0
  cdcs:                       # charge-depleting until the target, then charge-sustaining
    soc_band: 0.04            # -, sustaining band around the target
    engine_on_power: 10000.0  # W wheel power above which the engine runs while sustaining
    engine_speed_min_rpm: 1500.0   # lowest engine speed the rule picks a gear for
