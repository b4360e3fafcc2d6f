"""The README's gear-shift figures: LT-DP and the standard DP with a cost per gear shift and a minimum dwell
(solvers/gear_state.py) on the physics table's three drives, against the same drives with free shifts.

Per drive and setting: gear shifts, the fuel burnt (without the shift charges) and the total with them,
the free-shift plan driven with the charges, LT-DP's cold and warm solve time, plan_check violations and,
with --dp, the standard DP with the gear as a state (its G x D + 1 layers: 4-11 GB and minutes per drive on
its 125 J grid) and LT-DP against it.

Usage: python benchmarks/drivability.py [--dp] [--shift KG] [--dwell S]   (defaults 0.0002 kg, 2 s)
"""
import argparse
import time

from physics_table import CYCLES, DRIVES

from ems_dp.config import load_solver_config, load_vehicle_config
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.table_cache import load_or_build
from ems_dp.solvers.plan_check import check_plan
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.metrics import gear_shifts
from ems_dp.vehicle.params import Params, build_params
from ems_dp.vehicle.route import load_drive


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dp", action="store_true", help="also the standard DP with the gear as a state")
    ap.add_argument("--shift", type=float, default=2e-4, help="kg per shift")
    ap.add_argument("--dwell", type=float, default=2.0, help="s, minimum dwell")
    a = ap.parse_args()
    vehicle, solver = load_vehicle_config(), load_solver_config()
    base = build_params(vehicle)
    tables = load_or_build(vehicle, solver, base, log=lambda m: None)
    settings = [("free", 0.0, 0.0), (f"{a.shift * 1e3:g} g", a.shift, 0.0),
                (f"{a.shift * 1e3:g} g + {a.dwell:g} s", a.shift, a.dwell)]
    print(f"{'drive':22s} {'SOC':>16s} {'setting':>14s} {'shifts':>6s} {'fuel':>9s} {'total':>9s} "
          f"{'free, charged':>13s} {'cold':>7s} {'warm':>7s} {'viol':>4s}"
          + ("   DP total   LT vs DP   DP time" if a.dp else ""))
    for name, f, dur, s0, s1 in DRIVES:
        drive = load_drive(CYCLES / f).segment(0.0, dur)
        free_plan = None
        for label, shift, dwell in settings:
            p = Params(**base._values._replace(gear_shift=shift, gear_dwell=dwell)._asdict())
            demand = drive_demand(drive, p)
            lookup = LookupDP(tables, p)
            t0 = time.perf_counter()
            plan = lookup.solve(demand, s0, s1)
            cold = time.perf_counter() - t0
            t0 = time.perf_counter()
            lookup.solve(demand, s0, s1)
            warm = time.perf_counter() - t0
            free_plan = free_plan or plan
            sim = simulate(p, drive, plan, s0)
            n = gear_shifts(plan.gear)
            total = sim.fuel_total * 1e3
            charged = simulate(p, drive, free_plan, s0).fuel_total * 1e3
            viol = check_plan(p, demand, plan).n_violations
            row = (f"{name:22s} {s0:.1f} -> {s1:.1f} {label:>14s} {n:6d} {total - n * shift * 1e3:7.1f} g "
                   f"{total:7.1f} g {charged:11.1f} g {cold * 1e3:5.0f} ms {warm * 1e3:5.0f} ms {viol:4d}")
            if a.dp:
                t0 = time.perf_counter()
                ref = StandardDP.from_config(p, solver).solve(demand, s0, s1)
                el = time.perf_counter() - t0
                row += (f"   {ref.fuel_total * 1e3:8.2f} g {(plan.fuel_total / ref.fuel_total - 1) * 100:+8.3f} %"
                        f" {el:6.0f} s  ({gear_shifts(ref.gear)} shifts, LT plan {plan.fuel_total * 1e3:.2f} g)")
            print(row, flush=True)


if __name__ == "__main__":
    main()
