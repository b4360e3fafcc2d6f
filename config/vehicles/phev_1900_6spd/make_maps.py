"""Write this vehicle's engine and motor map CSVs (the formats of config/maps) from the ADVISOR data files
named in PROVENANCE.md, whose numbers are copied below: the Saturn 1.9 L SOHC engine without enrichment
(FC_SI63_emis.m: the enriched map less its enrichment) and the Honda 49 kW permanent-magnet motor and
controller (MC_PM49.m, motoring quadrant).

Usage: python config/vehicles/phev_1900_6spd/make_maps.py   (rewrites the two CSVs next to this file)
"""
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
RPM = np.pi / 30.0
FT_LB = 1.35671                              # N m per the source's lb ft

# FC_SI63_emis.m
FC_SPD = np.array([701, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 5500]) * RPM
FC_TRQ = np.array([0.0, 14.2, 29.8, 43.1, 57.9, 72.0, 85.1, 100.1]) * FT_LB
FC_MAX = np.array([83.5, 101.4, 105.8, 107.0, 106.5, 106.5, 106.5, 102.5, 93.6, 86.9, 80.2]) * FT_LB
FUEL_RICH = np.array([
    [0.1935, 0.343, 0.430, 0.503, 0.585, 0.664, 0.736, 0.750],
    [0.1935, 0.306, 0.429, 0.534, 0.651, 0.763, 0.866, 1.088],
    [0.1935, 0.406, 0.591, 0.749, 0.925, 1.092, 1.247, 1.650],
    [0.1935, 0.547, 0.793, 1.004, 1.238, 1.461, 1.668, 2.270],
    [0.1935, 0.695, 1.003, 1.266, 1.559, 1.837, 2.334, 2.852],
    [0.1935, 0.855, 1.225, 1.540, 1.891, 2.421, 3.022, 3.446],
    [0.1935, 1.029, 1.460, 1.828, 2.249, 3.132, 3.564, 4.039],
    [0.1935, 1.338, 2.042, 2.543, 3.101, 3.632, 4.126, 4.541],
    [0.1935, 1.576, 2.369, 2.933, 3.561, 4.158, 4.714, 5.036],
    [0.1935, 1.843, 2.726, 3.352, 4.049, 4.714, 5.331, 5.528],
    [0.1935, 1.843, 2.726, 3.352, 4.049, 4.714, 5.331, 5.528]])
FUEL_DIF = np.array([
    [0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 0, 0, 0, 0, 0, 0.013],
    [0, 0, 0, 0, 0, 0, 0, 0.015],
    [0, 0, 0, 0, 0, 0, 0, 0.017],
    [0, 0, 0, 0, 0, 0, 0.012, 0.019],
    [0, 0, 0, 0, 0, 0.011, 0.019, 0.020],
    [0, 0, 0, 0, 0, 0.019, 0.021, 0.022],
    [0, 0.011, 0.016, 0.018, 0.019, 0.021, 0.022, 0.024],
    [0, 0.011, 0.017, 0.019, 0.021, 0.022, 0.024, 0.025],
    [0, 0.011, 0.018, 0.020, 0.022, 0.024, 0.026, 0.027]])

# MC_PM49.m, motoring columns (0 N m and the 0 rpm row are copies in the source: placeholders here)
MC_SPD = np.array([0, 500, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 5500, 6000, 6500, 7000,
                   7500, 8000, 8500]) * RPM
MC_TRQ = np.array([0.0, 19.6, 39.2, 78.4, 98.0, 117.6, 137.2, 156.8, 176.4, 235.2, 274.4])
MC_MAX = np.array([274.4, 274.4, 274.4, 274.4, 233.8, 187.0, 155.9, 133.6, 116.9, 103.9, 93.5, 85.0, 77.9,
                   71.9, 66.8, 62.3, 58.4, 55.0])
MC_EFF = 0.01 * np.array([   # columns 19.6 .. 274.4 N m
    [87.76, 84.71, 79.49, 78.10, 76.56, 75.09, 73.90, 71.33, 63.88, 59.75],
    [87.76, 84.71, 79.49, 78.10, 76.56, 75.09, 73.90, 71.33, 63.88, 59.75],
    [85.98, 86.96, 87.34, 86.64, 85.45, 84.73, 84.03, 83.26, 80.81, 77.35],
    [87.45, 88.53, 89.23, 89.37, 88.36, 88.08, 87.98, 87.33, 85.65, 82.47],
    [90.54, 90.31, 90.33, 90.42, 90.38, 90.13, 89.86, 89.38, 87.95, 87.25],
    [88.41, 91.83, 91.51, 91.56, 91.43, 91.28, 91.02, 91.23, 90.67, 90.67],
    [90.61, 91.38, 92.36, 92.29, 92.35, 92.16, 92.12, 93.52, 93.61, 93.61],
    [90.37, 92.79, 93.59, 94.31, 94.42, 94.68, 95.24, 95.42, 95.42, 95.42],
    [93.14, 94.56, 95.69, 95.67, 96.02, 96.07, 95.88, 95.88, 95.88, 95.88],
    [90.78, 93.73, 96.00, 96.13, 96.39, 96.23, 96.23, 96.23, 96.23, 96.23],
    [89.23, 93.00, 95.29, 96.05, 96.05, 96.05, 96.05, 96.05, 96.05, 96.05],
    [87.75, 92.89, 95.47, 95.83, 95.83, 95.83, 95.83, 95.83, 95.83, 95.83],
    [86.69, 92.47, 95.18, 95.40, 95.40, 95.40, 95.40, 95.40, 95.40, 95.40],
    [86.00, 92.05, 95.06, 95.48, 95.48, 95.48, 95.48, 95.48, 95.48, 95.48],
    [85.00, 91.13, 94.50, 94.70, 94.70, 94.70, 94.70, 94.70, 94.70, 94.70],
    [84.26, 90.75, 94.21, 94.21, 94.21, 94.21, 94.21, 94.21, 94.21, 94.21],
    [82.89, 90.31, 93.49, 93.49, 93.49, 93.49, 93.49, 93.49, 93.49, 93.49],
    [82.22, 89.96, 93.17, 93.17, 93.17, 93.17, 93.17, 93.17, 93.17, 93.17]])
PLACEHOLDER = 0.3


def main() -> None:
    fuel = (FUEL_RICH - FUEL_DIF)[:, 1:]       # the loader adds its own 0 N m column (Willans line)
    rows = ["# Fuel-rate map of the Saturn 1.9 L SOHC gasoline engine without enrichment (F. An, ANL), from",
            "# ADVISOR data file FC_SI63_emis.m (NREL, non-proprietary; 63 kW at 5500 rpm, 145 N m); the source",
            "# warns that the transient test data cover the map unevenly. fuel_g_per_s[i,j]: row i = speed_rad_s[i],",
            "# column j = torque_nm[j]; max_torque_nm is the full-load curve. Written by make_maps.py.",
            "# Derived from ADVISOR(R) data; see PROVENANCE.md for the licence notice.",
            "speed_rad_s,max_torque_nm," + ",".join(f"fuel_g_per_s@{t:.4f}nm" for t in FC_TRQ[1:])]
    rows += [f"{w:.4f},{m:.4f}," + ",".join(f"{f:.4f}" for f in r) for w, m, r in zip(FC_SPD, FC_MAX, fuel)]
    (HERE / "engine_saturn_1l9_fuel.csv").write_text("\n".join(rows) + "\n")
    eff = np.column_stack([np.full(MC_SPD.size, PLACEHOLDER), MC_EFF])
    eff[0, :] = PLACEHOLDER
    rows = ["# Efficiency map (motor + controller) of the Honda 49 kW continuous permanent-magnet motor, ADVISOR",
            "# data file MC_PM49.m (Honda R&D Americas, non-proprietary), motoring quadrant; 0-8500 rpm, 274 N m.",
            "# efficiency[i,j]: row i = speed_rad_s[i], column j = torque_nm[j]. The 0 rpm row and the 0 N m column",
            f"# are copies of their neighbours in the source, written here as placeholders ({PLACEHOLDER}).",
            "# Written by make_maps.py. Derived from ADVISOR(R) data; see PROVENANCE.md for the licence notice.",
            "speed_rad_s,max_torque_nm," + ",".join(f"efficiency@{t:.4f}nm" for t in MC_TRQ)]
    rows += [f"{w:.4f},{m:.4f}," + ",".join(f"{e:.4f}" for e in r) for w, m, r in zip(MC_SPD, MC_MAX, eff)]
    (HERE / "motor_pm49_efficiency.csv").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
