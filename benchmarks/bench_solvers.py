"""Solve-time benchmark of LT-DP and standard DP (prints figures; nothing is asserted).

Usage: python benchmarks/bench_solvers.py [--duration 1903] [--repeat 5]
"""
import argparse
import statistics
import time

from ems_dp.config import load_solver_config, load_vehicle_config
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.table_cache import load_or_build
from ems_dp.solvers.ltdp.tables import build_tables
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.params import build_params
from ems_dp.vehicle.route import load_drive, shipped_drive


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1903)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--soc-initial", type=float, default=0.9)
    ap.add_argument("--soc-final", type=float, default=0.3)
    a = ap.parse_args()
    veh, sol = load_vehicle_config(), load_solver_config()
    p = build_params(veh)
    tab = load_or_build(veh, sol, p, log=lambda m: None)
    t = time.perf_counter()
    build_tables(p, sol)
    t_build = time.perf_counter() - t
    d = load_drive(shipped_drive()).segment(0, a.duration)
    dem = drive_demand(d, p)
    lt = LookupDP.from_config(tab, p, sol)
    lt.warm_up()
    sd = StandardDP.from_config(p, sol)
    sd.solve(dem.slice(0, 3), a.soc_initial, p.e_min / p.e_cap)
    lt_times = [lt.solve(dem, a.soc_initial, a.soc_final).solve_seconds for _ in range(a.repeat)]
    std_times = [sd.solve(dem, a.soc_initial, a.soc_final).solve_seconds for _ in range(max(1, a.repeat // 2))]
    # replanning from the middle of the drive (what the planner node does)
    half = dem.n_steps // 2
    re_times = [lt.solve(dem.slice(half), 0.6, a.soc_final, start_step=half).solve_seconds
                for _ in range(a.repeat)]
    print(f"drive {d.name}: {dem.n_steps} steps, {d.distance / 1e3:.2f} km")
    print(f"table build (warm JIT)      {t_build:8.3f} s   ({tab.nbytes / 1e6:.1f} MB, shape {tab.gear.shape})")
    print(f"LT-DP full trip   median    {statistics.median(lt_times):8.3f} s   min {min(lt_times):.3f} s")
    print(f"LT-DP half trip   median    {statistics.median(re_times):8.3f} s")
    print(f"standard DP       median    {statistics.median(std_times):8.3f} s")
    print(f"speed-up (median/median)    {statistics.median(std_times) / statistics.median(lt_times):8.1f}")


if __name__ == "__main__":
    main()
