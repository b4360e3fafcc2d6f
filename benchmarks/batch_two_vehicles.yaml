# Both vehicles in one batch: the shipped 4 kWh car and the second vehicle (config/vehicles/phev_1900_6spd,
# 10 kWh), on 5-minute windows of UDDS and HWFET, SOC 0.6 -> 0.55, three strategies: 6 windows x 2 x 3 = 36
# cases, a few minutes on 2 workers.
#   ems-dp batch benchmarks/batch_two_vehicles.yaml --out batches/two_vehicles --workers 2
#   ems-dp report --batch batches/two_vehicles
drives:
  - path: ../data/cycles/udds.csv
    window_s: 300
  - path: ../data/cycles/hwfet.csv
    window_s: 300
soc_pairs:
  - [0.6, 0.55]
variants:
  - name: paper_car_4kWh
  - name: phev_1900_6spd_10kWh
    vehicle_config: ../config/vehicles/phev_1900_6spd/vehicle.yaml
strategies: [dp, ltdp, aecms]
