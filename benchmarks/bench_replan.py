"""Replan benchmark, as the planner node replans: as the trip goes on, from the SOC measured at a step to
the trip's end (prints figures; nothing is asserted).

For each trip: the cold first plan (a new route: its edges and the whole lattice; median of 3), then
--replans replans at random steps in the order of the trip, each starting at the current plan's SOC there
plus a drift (uniform +-0.01, the planner's default drift threshold) and installed as the planner does.
Each is solved three ways: fast (what PlannerCore does: the route's edges and lattice once, the last
solve's cost-to-go followed again where it holds the new state, else a band search around the current
plan, the whole lattice where the band cannot hold the optimum), fresh band (the same band search
without the kept cost-to-go, as the first replan of a route or one after a big change pays) and exact
(the whole lattice, edges computed for the rest of the route, on the same lattice). Then the fuel
difference fast vs exact on the five drive / SOC cases, how many replans followed a kept cost-to-go or
fell back to the whole lattice, the peak RSS, the cost-to-go storage and the table size. One core,
after JIT warm-up.

Usage: python benchmarks/bench_replan.py [--replans 60] [--seed 0]
"""
import argparse
import resource
import time

import numpy as np

from ems_dp.app import Setup
from ems_dp.config import PACKAGE_ROOT
from ems_dp.contract import RouteUpdate
from ems_dp.plan import Band
from ems_dp.runtime.planner_core import PlannerCore, PlannerSettings
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.demand import drive_demand

CASES = (("Vail 1903 s", None, 1903.0, 0.9, 0.3), ("Vail 5905 s", None, None, 0.9, 0.3),
         ("WLTC 3b", "data/cycles/wltc_class3b.csv", None, 0.9, 0.6), ("UDDS", "data/cycles/udds.csv", None, 0.6, 0.5),
         ("HWFET", "data/cycles/hwfet.csv", None, 0.9, 0.5))


def timed(f):
    t = time.perf_counter()
    r = f()
    return r, (time.perf_counter() - t) * 1e3


def replans(setup, lt, ref, drive, s0, s1, n, rng):
    """Figures of n replans along the trip (see the module doc): a dict of arrays (ms) and counts."""
    p = setup.params
    demand = drive_demand(drive, p)
    elev = drive.elevation if drive.absolute_elevation else np.empty(0)
    colds = []
    for _ in range(3):      # a new route each time: its edges, then the whole lattice (median of 3)
        core = PlannerCore(lt, PlannerSettings(soc_target=s1))
        core.accept_route(RouteUpdate(1, 0, 0.0, drive.dt, drive.speed, elev, drive.sin_slope, True, 0.0))
        plan, ms = timed(lambda: core.solve(0, s0))
        core.install(plan, "initial", 0.0)
        colds.append(ms)
    ref_edges = ref.edges(demand)
    out = {"cold": float(np.median(colds)), "fast": [], "fresh": [], "exact": [], "reused": 0, "fallbacks": 0,
           "worst": 0.0}
    lo, hi = p.e_min / p.e_cap, p.e_max / p.e_cap
    for k in np.sort(rng.choice(np.arange(1, demand.n_steps - 10), n, replace=False)):
        k = int(k)
        soc = float(np.clip(core.plan.soc[k - core.plan.start_step] + rng.uniform(-0.01, 0.01), lo, hi))
        req = core.request(k, soc)
        b, ms = timed(lambda: core.solve_request(req))
        out["fast"].append(ms)
        out["reused"] += bool(b.stats.reused_cost_to_go)
        out["fallbacks"] += b.stats.band is not Band.USED
        offsets = core.lattice_offsets(k)
        ref.forget()
        _, ms = timed(lambda: ref.solve(demand.slice(k), req.soc, req.target, start_step=k, on_unreachable="nearest",
                                        engine_on=req.engine_on, near=req.near, edges=ref_edges.slice(k),
                                        offsets=offsets))
        out["fresh"].append(ms)
        a, ms = timed(lambda: ref.solve(demand.slice(k), req.soc, req.target, start_step=k, on_unreachable="nearest",
                                        engine_on=req.engine_on, offsets=offsets))
        out["exact"].append(ms)
        out["worst"] = max(out["worst"], abs(b.fuel_total - a.fuel_total) / max(a.fuel_total, 1e-4))
        core.install(b, req.trigger, 0.0)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--replans", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    setup = Setup.load()
    tab = setup.tables()
    lt = setup.lookup()
    lt.warm_up(6000)
    ref = LookupDP(tab, setup.params, lt.cost_to_go_bytes)     # the fresh and exact solves: buffers of their own
    ref.warm_up(6000)
    print(f"tables: {tab.describe()}")
    rng = np.random.default_rng(a.seed)
    q = lambda x, pct: np.percentile(x, pct)  # noqa: E731
    for name, cycle, duration, s0, s1 in CASES:
        drive = setup.drive(PACKAGE_ROOT / cycle if cycle else None, 0.0, duration)
        r = replans(setup, lt, ref, drive, s0, s1, a.replans, rng)
        fa, fr, ex = (np.array(r[x]) for x in ("fast", "fresh", "exact"))
        print(f"{name} ({drive.n_steps} steps): cold plan {r['cold']:.0f} ms; replan fast p50 {q(fa, 50):.1f} / "
              f"p99 {q(fa, 99):.1f} / max {fa.max():.1f} ms ({r['reused']} of {a.replans} followed the kept "
              f"cost-to-go, {r['fallbacks']} fell back to the whole lattice); fresh band p50 {q(fr, 50):.1f} / "
              f"p99 {q(fr, 99):.1f} ms; exact p50 {q(ex, 50):.1f} / p99 {q(ex, 99):.1f} ms; fuel fast vs exact at "
              f"most {r['worst'] * 100:.5f} %", flush=True)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    held = sum(b.nbytes for b in lt._flat + lt._flat_tail if b is not None) / 1e6
    print(f"peak RSS of this process (two solvers) {rss:.0f} MB; the planner's cost-to-go storage {held:.1f} MB "
          f"(budget {lt.cost_to_go_bytes / 1e6:.0f} MB); tables {tab.nbytes / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
