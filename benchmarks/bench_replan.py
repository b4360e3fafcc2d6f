"""Replan benchmark, as the planner node replans: from the SOC measured at a random step of the trip to
its end (prints figures; nothing is asserted).

For each trip: the cold first plan (a new route: its edges and the whole lattice; median of 3), then
--replans replans from random steps, each starting at the plan's SOC there plus a drift (uniform
+-0.01, the planner's default drift threshold), solved twice: exact (the whole lattice, edges computed
for the rest of the route) and fast (what PlannerCore does: the route's edges computed once, a band
search around the previous plan, the whole lattice where the band cannot hold the optimum). Then the
fuel difference between the two on the five drive / SOC cases, the fallback count, the peak RSS, the
cost-to-go storage and the table size. One core, after JIT warm-up.

Usage: python benchmarks/bench_replan.py [--replans 60] [--seed 0]
"""
import argparse
import resource
import time

import numpy as np

from ems_dp.app import Setup
from ems_dp.config import PACKAGE_ROOT
from ems_dp.planner_core import PlannerCore, PlannerSettings
from ems_dp.power_demand import drive_demand

CASES = (("Vail 1903 s", None, 1903.0, 0.9, 0.3), ("Vail 5905 s", None, None, 0.9, 0.3),
         ("WLTC 3b", "data/cycles/wltc_class3b.csv", None, 0.9, 0.6), ("UDDS", "data/cycles/udds.csv", None, 0.6, 0.5),
         ("HWFET", "data/cycles/hwfet.csv", None, 0.9, 0.5))


def replans(setup, lt, drive, s0, s1, n, rng):
    """(cold s, exact times, fast times, fallbacks, max |fuel diff| relative) over n random replans."""
    p = setup.params
    demand = drive_demand(drive, p)
    elev = drive.elevation if drive.absolute_elevation else np.empty(0)
    colds = []
    for _ in range(3):      # a new route each time: its edges, then the whole lattice (median of 3)
        core = PlannerCore(lt, PlannerSettings(soc_target=s1))
        core.accept_route(1, 0, 0.0, drive.dt, drive.speed, elev, drive.sin_slope, True, 0.0)
        t = time.perf_counter()
        core.install(core.solve(0, s0), "initial", 0.0)
        colds.append(time.perf_counter() - t)
    cold = float(np.median(colds))
    plan = core.plan
    exact, fast, fallbacks, worst = [], [], 0, 0.0
    lo, hi = p.e_min / p.e_cap, p.e_max / p.e_cap
    for _ in range(n):
        k = int(rng.integers(0, demand.n_steps - 10))
        soc = float(np.clip(plan.soc[k] + rng.uniform(-0.01, 0.01), lo, hi))
        t = time.perf_counter()
        a = lt.solve(demand.slice(k), soc, s1, start_step=k, on_unreachable="nearest")
        exact.append(time.perf_counter() - t)
        t = time.perf_counter()
        b = core.solve(k, soc)
        fast.append(time.perf_counter() - t)
        fallbacks += b.stats["band"] != "used"
        worst = max(worst, abs(b.fuel_total - a.fuel_total) / max(a.fuel_total, 1e-4))
    return cold, np.array(exact) * 1e3, np.array(fast) * 1e3, fallbacks, worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--replans", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    setup = Setup.load()
    tab = setup.tables()
    lt = setup.lookup()
    lt.warm_up(6000)
    print(f"tables: {tab.describe()}")
    rng = np.random.default_rng(a.seed)
    q = lambda x, pct: np.percentile(x, pct)  # noqa: E731
    for name, cycle, duration, s0, s1 in CASES:
        drive = setup.drive(PACKAGE_ROOT / cycle if cycle else None, 0.0, duration)
        cold, ex, fa, fb, worst = replans(setup, lt, drive, s0, s1, a.replans, rng)
        print(f"{name} ({drive.n_steps} steps): cold plan {cold * 1e3:.0f} ms; replan exact p50 {q(ex, 50):.1f} / "
              f"p99 {q(ex, 99):.1f} ms, fast p50 {q(fa, 50):.1f} / p99 {q(fa, 99):.1f} ms; {fb} of {a.replans} "
              f"fell back to the whole lattice; fuel fast vs exact at most {worst * 100:.5f} %")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    held = sum(b.nbytes for b in lt._flat if b is not None) / 1e6
    print(f"peak RSS of this process {rss:.0f} MB; cost-to-go storage {held:.1f} MB (budget "
          f"{lt.cost_to_go_bytes / 1e6:.0f} MB); tables {tab.nbytes / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
