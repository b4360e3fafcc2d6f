"""Job: paper Tables III and IV on one drive: the standard DP and LT-DP, each plan forward-simulated."""
from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np

from ..config import physics_summary
from ..metrics import METRICS, differences_pct
from ..power_demand import drive_demand
from ..route import Drive
from ..setpoints import Plan
from ..tables import Tables
from .plan import SimulationResult, simulate_plan
from .setup import Setup

LOOKUP_REPEATS = 3     # LT-DP solves per comparison; its time is their median


@dataclass(frozen=True)
class SolverRun:
    """One solver's plan of the drive, its solve time (s) and its forward simulation."""

    plan: Plan
    solve_seconds: float
    run: SimulationResult

    @property
    def metrics(self) -> dict:
        return self.run.metrics

    def to_dict(self) -> dict:
        m = self.metrics
        return {"solve_s": self.solve_seconds, **{r.key: m[r.key] for r in METRICS},
                "fuel_g_predicted": self.plan.fuel_total * 1e3, "speed_rms_error_mps": m["speed_rms_error_mps"]}


@dataclass(frozen=True)
class CompareResult:
    """Standard DP (the reference) against LT-DP on one drive."""

    drive: Drive
    soc_initial: float
    soc_final: float
    physics: dict            # config.physics_summary
    standard: SolverRun
    lookup: SolverRun
    tables: Tables
    tables_seconds: float    # s to load (or build) the tables
    energy_step: float       # J, the standard DP's battery-energy grid
    torque_step: float       # N m, its motor-torque grid

    @property
    def speedup(self) -> float:
        """Standard DP solve time over the LT-DP's (paper Table III's improvement factor)."""
        return self.standard.solve_seconds / self.lookup.solve_seconds

    @property
    def error_pct(self) -> dict:
        """LT-DP's signed difference against the standard DP per compared metric, percent (Table IV)."""
        return differences_pct(self.lookup.metrics, self.standard.metrics)

    @property
    def agreement(self) -> dict:
        a, b = self.lookup.plan, self.standard.plan
        return {"mode": float(np.mean(a.mode == b.mode)), "gear": float(np.mean(a.gear == b.gear)),
                "t_ice_rms_nm": float(np.sqrt(np.mean((a.t_ice - b.t_ice) ** 2)))}

    def to_dict(self) -> dict:
        """`ems-dp compare --json`."""
        d = self.drive
        t = self.tables
        return {
            "cycle": {"name": d.name, "duration_s": d.duration, "distance_km": d.distance / 1e3,
                      "start_s": d.meta.get("start", 0.0), "soc_initial": self.soc_initial,
                      "soc_final_target": self.soc_final},
            "physics": self.physics,
            "standard_dp_grid": {"energy_step_j": self.energy_step, "motor_torque_step_nm": self.torque_step},
            "standard": self.standard.to_dict(),
            "lookup": {**self.lookup.to_dict(), "status": str(self.lookup.plan.status)},
            "error_pct": self.error_pct,
            "speedup": self.speedup,
            "tables": {"seconds": self.tables_seconds, "build_seconds": t.build_seconds, "size_mb": t.nbytes / 1e6,
                       "shape": list(t.gear.shape)},
            "agreement": self.agreement,
            "timing": f"after JIT warm-up, one core; lookup solve_s is the median of {LOOKUP_REPEATS} solves",
        }


def compare(setup: Setup, drive: Drive, soc_initial: float, soc_final: float) -> CompareResult:
    """Plan `drive` with both solvers from soc_initial to soc_final and forward-simulate both plans.

    Solve times are taken after a JIT warm-up of each solver (the algorithms', not the compiler's).
    """
    p = setup.params
    demand = drive_demand(drive, p)
    t_tab = time.perf_counter()
    tab = setup.tables()
    t_tab = time.perf_counter() - t_tab
    lt = setup.lookup()
    sd = setup.standard()
    lt.warm_up()
    sd.solve(demand.slice(0, min(3, demand.n_steps)), soc_initial, p.e_min / p.e_cap)
    ps = sd.solve(demand, soc_initial, soc_final, progress=setup.progress("standard DP"))
    runs = [lt.solve(demand, soc_initial, soc_final) for _ in range(LOOKUP_REPEATS)]
    pl = runs[-1]
    setup.log("forward simulation ...")
    return CompareResult(
        drive=drive, soc_initial=soc_initial, soc_final=soc_final, physics=physics_summary(setup.vehicle),
        standard=SolverRun(ps, ps.solve_seconds, simulate_plan(setup, drive, ps, soc_initial)),
        lookup=SolverRun(pl, statistics.median(r.solve_seconds for r in runs),
                         simulate_plan(setup, drive, pl, soc_initial)),
        tables=tab, tables_seconds=t_tab, energy_step=sd.energy_step, torque_step=sd.t_step)
