# Vehicle configuration of the parallel PHEV of the paper (SEAT Ibiza ST-like body).
# SI units throughout (REP-103); a unit appears in a name only where it is not SI.
# Values marked "Table I" are the paper's; every other value says where it comes from.
# The table cache is keyed by a hash of this file's parsed content (and of solver.yaml's grids),
# so editing any value here rebuilds the lookup tables on the next run.

body:
  mass: 1450.0                # kg, Table I (incl. battery and e-motor)
  frontal_area: 2.2           # m^2, Table I
  drag_coefficient: 0.325     # -, Table I
  rolling_resistance: 0.01    # -, Table I
  wheel_radius: 0.29          # m, Table I
  # kg m^2, all four wheels incl. brake discs: 1.0 kg m^2 per wheel is typical for 15" wheels
  # of a B-segment car (assumption; the paper names J_wheel but gives no value).
  wheel_inertia: 4.0
  gravity: 9.81               # m/s^2

ambient:
  # Air density of the aerodynamic drag, wherever road load is computed (the planner's wheel-power demand
  # and the forward model; the lookup tables are indexed by wheel power and do not depend on it).
  # isa: International Standard Atmosphere at the road elevation (troposphere, lapse rate 0.0065 K/m)
  #      from the sea-level temperature and pressure below; the shipped mountain drive at 1700-3400 m
  #      then sees 0.86-1.03 kg/m^3 instead of 1.2.
  # constant: `air_density` everywhere (the paper's assumption; the `paper` preset).
  air_density_model: isa
  sea_level_temperature: 288.15   # K, ISA standard day (set the day's value for a warm or cold day)
  sea_level_pressure: 101325.0    # Pa, ISA standard day (QNH)
  air_density: 1.2                # kg/m^3, used by the constant model
  # m above sea level, where a drive or route gives no absolute elevation (files with a grade column,
  # route predictions with slope only): the drive is taken to start at this elevation.
  default_elevation: 0.0

transmission:
  # 7-speed dry dual-clutch gearbox, VW 0AM "DQ200" published ratios (as fitted with the 1.4 TSI in
  # SEAT/VW B-segment cars); two output shafts with different final drives. The paper gives none.
  gear_ratios: [3.765, 2.273, 1.531, 1.122, 1.176, 0.951, 0.795]
  final_drive: [4.438, 4.438, 4.438, 4.438, 3.227, 3.227, 3.227]
  # -, constant gearbox + final drive efficiency (assumption: typical dry DCT incl. final drive).
  efficiency: 0.95
  # efficiency: the constant above, both directions (the paper's model; the default).
  # table: loss torque at the gearbox input per gear over input speed x signed input torque from
  #   `loss_table` (maps/PROVENANCE.md: a manual VW transaxle's published loss regression, spin and
  #   load-dependent losses, 85-97 % efficient), for this file's ratios. Not the default: it was
  #   measured on another gearbox, up to 87.5 N m input, and this drivetrain puts up to 510 N m in.
  losses: efficiency
  loss_table: maps/transmission_loss_vw.csv
  # kg charged per gear shift: the clutches' slip energy and the drivability of a shift, as a fuel
  # equivalent (Nuesch et al., Energies 2014). 0 (shifts are free) is the paper's problem. Above 0 the
  # solvers carry the last engaged gear as a state, and the forward model charges it at every shift.
  shift_fuel: 0.0
  # s a gear stays engaged after a shift before the next one (a stop does not end it); a shift the step's
  # demand forces (the engaged gear cannot meet it) is always allowed. 0: no minimum.
  min_dwell: 0.0

engine:
  # Honda Insight 1.0 L fuel-rate map (ANL data via ADVISOR), see maps/PROVENANCE.md.
  map: maps/engine_honda_insight_1l0_fuel.csv
  # Scaling to the paper's 51 kW / 110 Nm engine: torque axis and fuel rate scaled by the same factor
  # 110 / 90.8398 (keeps BSFC at equal relative load), speed axis unchanged, then capped.
  torque_scale: 1.21092
  fuel_scale: 1.21092
  speed_scale: 1.0
  torque_max: 110.0           # N m, Table I
  power_max: 51000.0          # W, Table I
  # rad/s, lowest engine speed with the clutch closed (1000 rpm: below it a DCT slips or lugs the engine;
  # assumption). The map itself starts at 800 rpm.
  speed_min_coupled: 104.72
  speed_max: 628.3            # rad/s, 6000 rpm: top row of the map
  # Idle / zero-torque fuel: the map has no column at 0 N m. Fuel rate is linear in torque at fixed speed
  # over the map's lower columns (Willans line; the data's first differences are constant), so the column
  # at 0 N m is the linear extrapolation of the first two columns. A coupled engine at 0 N m burns that;
  # a decoupled engine is stopped (start-stop) and burns nothing. Negative engine torque is not used.
  # kg of fuel charged per engine start: cranking, the enrichment of a restart, wear, as a fuel-equivalent.
  # 0 (starts are free) is the paper's problem. Above 0 the solvers carry the engine state (on/off) as a
  # second dimension, and the forward model burns it at every start.
  start_fuel: 0.0
  # Full load at altitude. The map's full-load curve was measured near sea level; a naturally aspirated
  # engine's full-load torque falls with the density of the air it breathes (at 3000 m ISA the density is
  # 0.74 of sea level's, and so is the torque: the SAE J1349 / DIN 70020 corrections).
  # air_density: full-load torque x rho(h) / rho(0) (never above the map), rho from `ambient` above, in
  #   planning, in the tables (an axis over elevation, solver.yaml) and in the forward model. With the
  #   constant air model rho(h) = rho(0): no derating.
  # none: the map's full load at any elevation (the paper's model; the `paper` preset).
  # Part load is taken from the map as it is: a throttled engine meets a torque below full load with the
  # throttle further open, at about the same fuel.
  full_load_altitude: air_density
  lower_heating_value: 4.26e+7 # J/kg, ADVISOR gasoline
  fuel_density: 749.0         # kg/m^3, ADVISOR gasoline

motor:
  # 58 kW PM motor efficiency map (ADVISOR MC_PM58), see maps/PROVENANCE.md.
  map: maps/motor_pm58_efficiency.csv
  # Scaling to the paper's 80 kW / 400 Nm machine on the engine shaft: speed axis x1.5 (0-6000 rpm, so it
  # reaches engine speeds), torque axis unchanged; 400 N m holds to ~1875 rpm.
  speed_scale: 1.5
  torque_scale: 1.0
  torque_max: 400.0           # N m, Table I
  power_max: 80000.0          # W, Table I
  speed_max: 628.3            # rad/s, top row of the scaled map (6000 rpm)
  # Rows / columns whose every entry equals this are placeholders in the source, not measurements.
  # Their losses are replaced by linear extrapolation of the losses of the two nearest measured
  # rows / columns (clipped at >= 0): copper loss at standstill, no-load loss at zero torque.
  efficiency_placeholder: 0.3
  # Losses at the placeholders (zero-speed row, zero-torque column, the top-speed row with no data):
  # fit: a physical loss model fitted to the measured points by non-negative least squares,
  #      P_loss = c0 + c1 w + c2 w^2 + c3 w^3 + c4 T^2 + c5 T^2 w  (W; copper ~ T^2, iron / friction /
  #      windage ~ w, w^2, w^3), evaluated at the placeholders; measured points are kept as they are.
  #      The filled cells are then made non-decreasing in torque at every speed (the fit's no-load loss
  #      is capped by the measured 25 N m loss less the model's own rise to it).
  # extrapolate: linear extrapolation of the two nearest measured rows / columns (clipped at >= 0), which
  #      makes the no-load loss 0.6-5.7 kW at 1000-5600 rpm (the `paper` preset).
  placeholder_losses: fit
  # Losses are taken as symmetric in torque for generating (ADVISOR's own assumption).

inverter:
  efficiency: 0.92            # -, paper section 2.2.2
  # The motor map's efficiencies are of motor + controller (ADVISOR MC_PM58, see maps/PROVENANCE.md): the
  # inverter is already in the map. true: the map's losses stand alone and `efficiency` is not applied
  # (physically consistent). false: `efficiency` is applied on top of the map (the paper's chain, which
  # counts the controller twice; the `paper` preset).
  included_in_motor_map: true
  # With included_in_motor_map false, how the inverter's losses are counted:
  # efficiency: `efficiency` above in both directions of power (paper eq. 11; the `paper` preset).
  # table: the loss (W) over motor speed x motor torque from `loss_table`, added to the motor map's losses
  #   (one electric-drive map on the union of both grids: exact, and nothing added online). For motor maps
  #   of the motor alone. The shipped table is a model, not measurements (maps/PROVENANCE.md): a 300 V
  #   two-level IGBT inverter, 90-98.6 % efficient at 10-80 kW (97-98 % typical).
  losses: efficiency
  loss_table: maps/inverter_loss_igbt_spwm.csv

battery:
  capacity_kwh: 4.0           # kWh, Table I
  open_circuit_voltage: 300.0 # V, Table I (constant, as in the paper)
  internal_resistance: 0.36667  # ohm, Table I
  # A, current limits (assumption: ~15 C pulse for a 13.3 Ah high-power pack; the paper gives none).
  # They bound the battery power to about +-60 kW chemical and keep the cell far from the
  # resistance-limited maximum V0^2/(4 R) = 61 kW at the terminals.
  current_max_discharge: 200.0
  current_max_charge: 200.0
  soc_min: 0.15               # -, usable window (assumption for a PHEV pack)
  soc_max: 0.95
  # constant: open_circuit_voltage and internal_resistance at every state (the paper's model; the default).
  # table: open-circuit voltage and resistance (discharge and charge) over the state of charge from
  #   `cell_table`, measured on a cell (maps/PROVENANCE.md: a Saft 6 Ah Li-ion cell, NREL tests), at
  #   `temperature`, scaled to this pack at 25 C: the OCV curve's mean over SOC 0..1 is
  #   open_circuit_voltage (so capacity_kwh stays the energy from empty to full), the discharge resistance
  #   at SOC 0.5 is internal_resistance (the charge curve scaled alike); another temperature keeps those
  #   factors (a cold cell's higher resistance reaches the pack; its lower capacity is not modelled). The
  #   current limits then bound the internal power at the lowest OCV of the SOC window. Not the default:
  #   the cell is not this pack's.
  # The solvers' state is the battery's internal energy, and SOC everywhere in ems_dp (soc_min, soc_max,
  # set-points, BatteryState.percentage) is the state of energy, energy / capacity, which with the
  # constant model is the charge-based SOC (with the table it differs by up to ~0.03).
  model: constant
  cell_table: maps/battery_saft_6ah_li_ion.csv
  temperature: 298.15         # K, cell temperature of the table model (the table holds 0-41 C)

emissions:
  # Paper eq. 42 corrected: 110 g CO2 per MJ of electricity (~396 g/kWh, EU 2009 mix, paper ref. [21])
  # and 3.17 kg CO2 per kg of gasoline (the paper's "31.733 g/kg" is a typo for ~3173 g/kg).
  co2_electricity_g_per_mj: 110.0
  co2_per_fuel_mass: 3.17     # kg/kg
