"""The README's physics table: fuel of the forward-simulated LT-DP plan with one assumption of the physical
preset changed at a time (and the paper preset), with each variant's table build time and size and its
LT-DP solve time per drive (a warm solve).

Usage: python benchmarks/physics_table.py [variant ...]   (all variants by default; a few minutes)
"""
import copy
import dataclasses
import sys
import time
from pathlib import Path

from ems_dp.config import load_solver_config, load_vehicle_config
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.tables import build_tables
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.params import build_params
from ems_dp.vehicle.route import load_drive

CYCLES = Path(__file__).resolve().parents[1] / "data" / "cycles"
DRIVES = [("Vail 1903 s", "vail_to_golden_i70.csv", 1903.0, 0.9, 0.3), ("UDDS", "udds.csv", None, 0.6, 0.5),
          ("HWFET", "hwfet.csv", None, 0.9, 0.5)]


def variant(base, **fields):
    """base with fields section__name = value replaced."""
    data = copy.deepcopy(base.data)
    for key, value in fields.items():
        section, name = key.split("__")
        data[section][name] = value
    return dataclasses.replace(base, data=data)


def main(names):
    solver = load_solver_config()
    base = load_vehicle_config()
    variants = {"physical": base,
                "air density 1.2 everywhere": variant(base, ambient__air_density_model="constant",
                                                      ambient__air_density=1.2),
                "inverter on top of the map": variant(base, inverter__included_in_motor_map=False),
                "inverter table on the map": variant(base, inverter__included_in_motor_map=False,
                                                     inverter__losses="table"),
                "gearbox table": variant(base, transmission__losses="table"),
                "both loss tables": variant(base, inverter__included_in_motor_map=False,
                                            inverter__losses="table", transmission__losses="table"),
                "motor losses extrapolated": variant(base, motor__placeholder_losses="extrapolate"),
                "full load at any elevation": variant(base, engine__full_load_altitude="none"),
                "paper preset": load_vehicle_config(None, "paper"),
                "hot day (30 C)": variant(base, ambient__sea_level_temperature=303.15),
                "battery OCV/R over SOC": variant(base, battery__model="table"),
                "battery over SOC at 0 C": variant(base, battery__model="table", battery__temperature=273.15),
                "all loss tables + battery": variant(base, inverter__included_in_motor_map=False,
                                                     inverter__losses="table", transmission__losses="table",
                                                     battery__model="table")}
    drives = [(load_drive(CYCLES / f).segment(0.0, dur), s0, s1) for _, f, dur, s0, s1 in DRIVES]
    print(f"{'variant':28s} {'build':>7s} {'size':>8s}  " + "  ".join(f"{n:>18s}" for n, *_ in DRIVES))
    ref = None
    for name in names or list(variants):
        params = build_params(variants[name])
        t0 = time.perf_counter()
        tables = build_tables(params, solver)
        build = time.perf_counter() - t0
        lookup = LookupDP(tables, params)
        fuel, solve = [], []
        for drive, s0, s1 in drives:
            demand = drive_demand(drive, params)
            plan = lookup.solve(demand, s0, s1)
            t0 = time.perf_counter()
            lookup.solve(demand, s0, s1)            # (timed warm: the first paid for compilation)
            solve.append(time.perf_counter() - t0)
            fuel.append(simulate(params, drive, plan, s0).fuel_total * 1e3)
        ref = ref or (fuel if name == "physical" else None)
        cells = [f"{f:7.1f} g" + (f" {(f / r - 1) * 100:+6.2f} %" if ref else "") for f, r in zip(fuel, ref or fuel)]
        print(f"{name:28s} {build:5.1f} s {tables.nbytes / 1e6:5.1f} MB  " + "  ".join(f"{c:>18s}" for c in cells)
              + "   solve " + " / ".join(f"{x * 1e3:.0f}" for x in solve) + " ms", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
