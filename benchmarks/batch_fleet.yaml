# A fleet-style batch for `ems-dp batch` (figures in the README): the recorded 139 km mountain drive cut
# into 5-minute windows, three SOC pairs, the shipped 4 kWh battery and an 8 kWh variant, and three
# strategies: 19 windows x 3 x 2 x 3 = 342 cases (standard DP takes ~3 s a window, the rest ~0.1 s).
#   ems-dp batch benchmarks/batch_fleet.yaml --out batches/fleet --workers 2
#   ems-dp report --batch batches/fleet
drives:
  - path: ../data/cycles/vail_to_golden_i70.csv
    window_s: 300
soc_pairs:
  - [0.9, 0.8]
  - [0.7, 0.6]
  - [0.5, 0.45]
variants:
  - name: 4kWh
  - name: 8kWh
    overrides:
      battery: {capacity_kwh: 8.0}
strategies: [dp, ltdp, aecms]
