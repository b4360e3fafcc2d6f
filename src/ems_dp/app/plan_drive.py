"""Jobs: plan a drive with either solver; forward-simulate a plan."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ems_dp.app.setup import Setup
from ems_dp.errors import EmsDpError
from ems_dp.plan import Plan, Solver
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import SimResult, simulate
from ems_dp.vehicle.metrics import consumption, drivability
from ems_dp.vehicle.route import Drive

SOLVERS = tuple(s.value for s in (Solver.LTDP, Solver.DP))      # what `ems-dp plan` plans with


@dataclass(frozen=True)
class PlanResult:
    """A plan of a whole drive segment."""

    plan: Plan
    drive: Drive

    def summary(self) -> dict:
        """`ems-dp plan --json` (without the output path)."""
        p = self.plan
        return {"solver": p.solver.value, "steps": p.n_steps, "solve_s": p.solve_seconds,
                "fuel_g_predicted": p.fuel_total * 1e3, "soc_final_predicted": p.soc_final,
                "status": str(p.status), "message": p.message}


@dataclass(frozen=True)
class SimulationResult:
    """A plan driven by the forward model: the trajectory and its Table IV figures.

    metrics: the `metrics.consumption` keys, engine_starts and gear_shifts (metrics.drivability), plus
    speed_rms_error_mps and speed_max_error_mps.
    """

    simulation: SimResult
    metrics: dict


def plan_drive(setup: Setup, drive: Drive, soc_initial: float, soc_final: float, solver: str = "ltdp"
               ) -> PlanResult:
    """Plan `drive` from soc_initial to soc_final with LT-DP ("ltdp") or the standard DP ("dp"; the
    deprecated spellings "lookup" and "standard" still work, see Solver.parse)."""
    which = Solver.parse(solver)
    if which.value not in SOLVERS:
        raise EmsDpError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    demand = drive_demand(drive, setup.params)
    if which == Solver.LTDP:
        plan = setup.lookup().solve(demand, soc_initial, soc_final)
    else:
        plan = setup.standard().solve(demand, soc_initial, soc_final, progress=setup.progress("standard DP"))
    plan.stats = dataclasses.replace(plan.stats, cycle=drive.name, distance_m=drive.distance)
    return PlanResult(plan=plan, drive=drive)


def simulate_plan(setup: Setup, drive: Drive, plan: Plan, soc_initial: float | None = None) -> SimulationResult:
    """Forward-simulate `plan` over `drive` from soc_initial (default: the plan's initial SOC)."""
    if plan.n_steps != drive.n_steps:
        raise EmsDpError(f"plan has {plan.n_steps} steps, the drive segment has {drive.n_steps}")
    soc0 = float(plan.soc[0]) if soc_initial is None else soc_initial
    return simulation_result(setup, drive, simulate(setup.params, drive, plan, soc_initial=soc0), soc0)


def simulation_result(setup: Setup, drive: Drive, sim: SimResult, soc_initial: float) -> SimulationResult:
    """A forward simulation from soc_initial with its Table IV figures."""
    m = consumption(setup.params, drive.distance, soc_initial, sim.soc_final, sim.fuel_total).to_dict()
    m.update(drivability(sim.gear, sim.mode))
    m["speed_rms_error_mps"] = sim.speed_rms_error
    m["speed_max_error_mps"] = sim.speed_max_error
    return SimulationResult(simulation=sim, metrics=m)
