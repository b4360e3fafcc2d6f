"""Replan benchmark, as the planner node replans: from the SOC measured at a random step of the trip to
its end (prints figures; nothing is asserted).

For each trip: the cold first plan, then --replans replans from random steps, each starting at the
plan's SOC there plus a drift (uniform +-0.01, the planner's default drift threshold), all on one core
after JIT warm-up; then the process's peak RSS and the table size.

Usage: python benchmarks/bench_replan.py [--replans 60] [--seed 0]
"""
import argparse
import resource
import time

import numpy as np

from ems_dp.app import Setup
from ems_dp.power_demand import drive_demand


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--replans", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    setup = Setup.load()
    p = setup.params
    tab = setup.tables()
    lt = setup.lookup()
    t0 = time.perf_counter()
    lt.warm_up()
    print(f"tables: {tab.describe()}; warm-up {time.perf_counter() - t0:.2f} s")
    rng = np.random.default_rng(a.seed)
    soc_min, soc_max = p.e_min / p.e_cap, p.e_max / p.e_cap
    for duration in (1903.0, None):
        drive = setup.drive(None, 0.0, duration)
        demand = drive_demand(drive, p)
        t = time.perf_counter()
        plan = lt.solve(demand, 0.9, 0.3)
        cold = time.perf_counter() - t
        times = []
        for _ in range(a.replans):
            k = int(rng.integers(0, demand.n_steps - 10))
            soc = float(np.clip(plan.soc[k] + rng.uniform(-0.01, 0.01), soc_min, soc_max))
            t = time.perf_counter()
            lt.solve(demand.slice(k), soc, 0.3, start_step=k, on_unreachable="nearest")
            times.append(time.perf_counter() - t)
        ms = np.array(times) * 1e3
        print(f"{drive.n_steps} steps: cold plan {cold * 1e3:.0f} ms; replan p50 {np.percentile(ms, 50):.1f} ms, "
              f"p99 {np.percentile(ms, 99):.1f} ms, max {ms.max():.1f} ms ({a.replans} replans from random steps)")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of this process {rss:.0f} MB; tables {tab.nbytes / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
