# A second parallel P2 plug-in hybrid, assembled from public component data to show that the pipeline is
# not tied to the paper's car: a 1.9 L naturally aspirated engine (63 kW), a 49 kW permanent-magnet motor
# on the engine shaft, a 6-speed gearbox and a 10 kWh pack. Maps: engine_saturn_1l9_fuel.csv and
# motor_pm49_efficiency.csv (ADVISOR data, see PROVENANCE.md here; make_maps.py writes them). Body, ratios
# and battery are stated assumptions for a C-segment car, not one production model.
body:
  mass: 1650.0                # kg, C-segment PHEV with a 10 kWh pack (assumption)
  frontal_area: 2.3           # m^2 (assumption)
  drag_coefficient: 0.29      # - (assumption)
  rolling_resistance: 0.009   # - (assumption, low-rolling-resistance tyres)
  wheel_radius: 0.316         # m, 225/45 R17
  wheel_inertia: 4.0          # kg m^2, four wheels (assumption)
  gravity: 9.81               # m/s^2
ambient:
  air_density_model: isa
  sea_level_temperature: 288.15   # K, ISA standard day
  sea_level_pressure: 101325.0    # Pa
  air_density: 1.2                # kg/m^3, used by the constant model
  default_elevation: 0.0          # m
transmission:
  # 6-speed gearbox, one final drive (typical ratios of a 6-speed transverse gearbox; assumption)
  gear_ratios: [3.46, 2.05, 1.30, 0.97, 0.78, 0.64]
  final_drive: [3.94, 3.94, 3.94, 3.94, 3.94, 3.94]
  efficiency: 0.95            # -, gearbox + final drive (assumption, as the first vehicle)
  losses: efficiency
  loss_table: ../../maps/transmission_loss_vw.csv   # (made for the first vehicle's ratios: not usable here)
  # kg charged per gear shift: the clutches' slip energy and the drivability of a shift, as a fuel
  # equivalent (Nuesch et al., Energies 2014). 0 (shifts are free) is the paper's problem. Above 0 the
  # solvers carry the last engaged gear as a state, and the forward model charges it at every shift.
  shift_fuel: 0.0
  # s a gear stays engaged after a shift before the next one (a stop does not end it); a shift the step's
  # demand forces (the engaged gear cannot meet it) is always allowed. 0: no minimum.
  min_dwell: 0.0
engine:
  map: engine_saturn_1l9_fuel.csv
  torque_scale: 1.0
  fuel_scale: 1.0
  speed_scale: 1.0
  torque_max: 145.2           # N m, the map's full load
  power_max: 63000.0          # W, 63 kW at 5500 rpm (source)
  speed_min_coupled: 104.72   # rad/s, 1000 rpm
  speed_max: 575.95           # rad/s, 5500 rpm: top row of the map
  start_fuel: 0.0             # kg per start (0: free, as for the first vehicle)
  full_load_altitude: air_density   # naturally aspirated: full load x rho(h) / rho(0) (see config/vehicle.yaml)
  lower_heating_value: 4.26e+7 # J/kg, ADVISOR gasoline
  fuel_density: 749.0         # kg/m^3
motor:
  map: motor_pm49_efficiency.csv
  speed_scale: 1.0
  torque_scale: 1.0
  torque_max: 274.4           # N m, the map's limit
  power_max: 49000.0          # W, continuous rating (source)
  speed_max: 628.3            # rad/s, 6000 rpm: the engine shaft's range (the map goes to 8500 rpm)
  efficiency_placeholder: 0.3
  placeholder_losses: fit
inverter:
  efficiency: 0.95            # - (not applied: the map is motor + controller)
  included_in_motor_map: true
  losses: efficiency          # (with included_in_motor_map false; see config/vehicle.yaml)
  loss_table: ../../maps/inverter_loss_igbt_spwm.csv   # (computed for the first car's motor and 300 V)
battery:
  capacity_kwh: 10.0          # kWh (assumption, a mid-size PHEV pack)
  open_circuit_voltage: 350.0 # V (assumption)
  internal_resistance: 0.15   # ohm (assumption, ~25 mohm per 96s1p module string x 6)
  current_max_discharge: 200.0  # A (~70 kW)
  current_max_charge: 150.0     # A
  soc_min: 0.15
  soc_max: 0.95
  model: constant             # or table: OCV and R over SOC (see config/vehicle.yaml)
  cell_table: ../../maps/battery_saft_6ah_li_ion.csv
  temperature: 298.15         # K
emissions:
  co2_electricity_g_per_mj: 110.0
  co2_per_fuel_mass: 3.17     # kg/kg
