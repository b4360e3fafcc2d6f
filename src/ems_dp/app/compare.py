"""Job: paper Tables III and IV on one drive, and the baselines: every strategy driven by the forward model.

Planners (dp, ltdp, ecms) plan the whole drive with perfect knowledge and their plans are forward-simulated;
controllers (aecms, cdcs) decide each step in the loop with the forward model, from its SOC.
"""
from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np

from ems_dp.app.plan_drive import SimulationResult, simulate_plan, simulation_result
from ems_dp.app.setup import Setup
from ems_dp.config import physics_summary
from ems_dp.plan import Plan
from ems_dp.runtime.closed_loop import run_controller
from ems_dp.solvers.ltdp.tables import Tables
from ems_dp.solvers.strategies import (
    CONTROLLERS,
    DEFAULT_STRATEGIES,
    LABELS,
    make_strategy,
    soc_corrected_fuel,
)
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.metrics import METRICS, differences_pct, vs_optimum_pct
from ems_dp.vehicle.route import Drive

LOOKUP_REPEATS = 3     # LT-DP solves per comparison; its time is their median


@dataclass(frozen=True)
class SolverRun:
    """One strategy on the drive: its plan (planners; None for controllers), its compute time and its
    forward simulation.

    solve_seconds: planners: the solve (LT-DP: median of LOOKUP_REPEATS); controllers: all decisions.
    """

    name: str
    plan: Plan | None
    solve_seconds: float
    run: SimulationResult
    steps: int
    soc_target: float
    soc_correction_factor: float
    fuel_corrected_kg: float     # kg at equal final SOC (strategies.soc_corrected_fuel)
    stats: dict

    @property
    def metrics(self) -> dict:
        return self.run.metrics

    @property
    def kind(self) -> str:
        return "controller" if self.plan is None else "planner"

    def to_dict(self) -> dict:
        m = self.metrics
        d = {"solve_s": self.solve_seconds, **{r.key: m[r.key] for r in METRICS},
             "speed_rms_error_mps": m["speed_rms_error_mps"]}
        if self.plan is not None:
            d["fuel_g_predicted"] = self.plan.fuel_total * 1e3
        return d

    def strategy_dict(self) -> dict:
        """`compare --json`'s `strategies` entry."""
        return {**self.to_dict(), "label": LABELS[self.name], "kind": self.kind,
                "solve_s_per_step": self.solve_seconds / max(self.steps, 1),
                "fuel_g_at_target_soc": self.fuel_corrected_kg * 1e3,
                "soc_correction_factor": self.soc_correction_factor, "soc_target": self.soc_target,
                **({"status": str(self.plan.status)} if self.plan is not None else {}), **self.stats}


@dataclass(frozen=True)
class CompareResult:
    """Standard DP (the reference) against LT-DP on one drive."""

    drive: Drive
    soc_initial: float
    soc_final: float
    physics: dict            # config.physics_summary
    runs: dict               # strategy name -> SolverRun, in the order asked for
    tables: Tables | None
    tables_seconds: float    # s to load (or build) the tables
    energy_step: float       # J, the standard DP's battery-energy grid
    torque_step: float       # N m, its motor-torque grid

    @property
    def dp(self) -> SolverRun | None:
        """The standard DP's run (None if it did not run)."""
        return self.runs.get("dp")

    @property
    def ltdp(self) -> SolverRun | None:
        """LT-DP's run (None if it did not run)."""
        return self.runs.get("ltdp")

    @property
    def paper_pair(self) -> bool:
        """Whether both of the paper's solvers ran (Tables III and IV)."""
        return self.dp is not None and self.ltdp is not None

    @property
    def speedup(self) -> float:
        """Standard DP solve time over the LT-DP's (paper Table III's improvement factor)."""
        return self.dp.solve_seconds / self.ltdp.solve_seconds

    @property
    def error_pct(self) -> dict:
        """LT-DP's signed difference against the standard DP per compared metric, percent (Table IV)."""
        return differences_pct(self.ltdp.metrics, self.dp.metrics)

    @property
    def agreement(self) -> dict:
        a, b = self.ltdp.plan, self.dp.plan
        return {"mode": float(np.mean(a.mode == b.mode)), "gear": float(np.mean(a.gear == b.gear)),
                "t_ice_rms_nm": float(np.sqrt(np.mean((a.t_ice - b.t_ice) ** 2)))}

    def vs_optimum_pct(self, name: str) -> float | None:
        """Fuel at equal final SOC of strategy `name` against the standard DP's, percent (None without dp)."""
        if self.dp is None or name not in self.runs:
            return None
        ref = self.dp.fuel_corrected_kg
        return vs_optimum_pct(self.runs[name].fuel_corrected_kg, ref)

    def to_dict(self) -> dict:
        """`ems-dp compare --json`: `cycle`, `physics`, `strategies`; with dp and ltdp also the paper's
        Table III/IV keys (`dp`, `ltdp`, `error_pct`, `speedup`, `agreement`, ...)."""
        d = self.drive
        t = self.tables
        out = {
            "cycle": {"name": d.name, "duration_s": d.duration, "distance_km": d.distance / 1e3,
                      "start_s": d.meta.get("start", 0.0), "soc_initial": self.soc_initial,
                      "soc_final_target": self.soc_final},
            "physics": self.physics,
            "strategies": {n: {**r.strategy_dict(), "fuel_at_target_soc_vs_dp_pct": self.vs_optimum_pct(n)}
                           for n, r in self.runs.items()},
            "timing": f"after JIT warm-up, one core; ltdp solve_s is the median of {LOOKUP_REPEATS} solves",
        }
        if "dp" in self.runs:
            out["dp_grid"] = {"energy_step_j": self.energy_step, "motor_torque_step_nm": self.torque_step}
        if t is not None:
            out["tables"] = {"seconds": self.tables_seconds, "build_seconds": t.build_seconds,
                             "size_mb": t.nbytes / 1e6, "shape": list(t.gear.shape)}
        if self.paper_pair:
            out.update({"dp": self.dp.to_dict(),
                        "ltdp": {**self.ltdp.to_dict(), "status": str(self.ltdp.plan.status)},
                        "error_pct": self.error_pct, "speedup": self.speedup, "agreement": self.agreement})
        return out


def compare(setup: Setup, drive: Drive, soc_initial: float, soc_final: float,
            strategies=DEFAULT_STRATEGIES, lookup_repeats: int = LOOKUP_REPEATS) -> CompareResult:
    """Run each strategy on `drive` from soc_initial towards soc_final and forward-simulate it.

    Solve times are taken after a JIT warm-up of each solver (the algorithms', not the compiler's);
    LT-DP's is the median of lookup_repeats solves.
    """
    p = setup.params
    demand = drive_demand(drive, p)
    factor = setup.solver["strategies"]["soc_correction_factor"]
    tab, t_tab = None, 0.0
    if "ltdp" in strategies:
        t_tab = time.perf_counter()
        tab = setup.tables()
        t_tab = time.perf_counter() - t_tab
    sd = setup.standard()
    runs = {}
    for name in strategies:
        setup.log(f"{LABELS[name]} ...")
        plan, stats = None, {}
        if name in CONTROLLERS:
            ctl = make_strategy(name, p, setup.solver)
            run_controller(p, drive.segment(0, min(5.0, drive.duration)), ctl, soc_initial, soc_final)  # JIT
            sim, times, unmet = run_controller(p, drive, ctl, soc_initial, soc_final)
            solve_s = float(np.sum(times))
            stats = {"steps_unmet": len(unmet), "solve_ms_per_step_p99": float(np.percentile(times, 99) * 1e3)}
            run = simulation_result(setup, drive, sim, soc_initial)
        else:
            if name == "ltdp":
                lt = setup.lookup()
                lt.warm_up()
                solves = [lt.solve(demand, soc_initial, soc_final) for _ in range(max(1, lookup_repeats))]
                plan, solve_s = solves[-1], statistics.median(r.solve_seconds for r in solves)
            elif name == "dp":
                sd.solve(demand.slice(0, min(3, demand.n_steps)), soc_initial, p.e_min / p.e_cap)
                plan = sd.solve(demand, soc_initial, soc_final, progress=setup.progress("standard DP"))
                solve_s = plan.solve_seconds
            else:
                ec = make_strategy("ecms", p, setup.solver)
                ec.warm_up()
                plan = ec.solve(demand, soc_initial, soc_final, on_unreachable="nearest")
                solve_s, stats = plan.solve_seconds, plan.stats.to_dict()
            run = simulate_plan(setup, drive, plan, soc_initial)
        m = run.metrics
        runs[name] = SolverRun(name=name, plan=plan, solve_seconds=solve_s, run=run, steps=drive.n_steps,
                               soc_target=soc_final, soc_correction_factor=factor,
                               fuel_corrected_kg=soc_corrected_fuel(p, m["fuel_g"] / 1e3, m["soc_final"],
                                                                    soc_final, factor),
                               stats=stats)
    return CompareResult(drive=drive, soc_initial=soc_initial, soc_final=soc_final,
                         physics=physics_summary(setup.vehicle), runs=runs, tables=tab, tables_seconds=t_tab,
                         energy_step=sd.energy_step, torque_step=sd.t_step)

