"""The energy management strategies ems_dp knows, behind two interfaces.

- planners return a Plan of the rest of the trip from (demand, SOC now, final-SOC target):
  `dp` (standard DP, the reference), `ltdp` (lookup-table DP) and `ecms` (constant factor, bisected);
- controllers decide one step at a time from the step's demand and the measured SOC (`decide`), with
  `reset(soc_initial, soc_target)` at the start of a trip: `aecms` (adaptive ECMS) and `cdcs`
  (rule-based charge depleting / sustaining).

Everything here is a pure function of (drive, vehicle config, solver config); `make_strategy` builds
any of them from the configs (LT-DP from its tables too), and is the one place that does.
"""
from __future__ import annotations

from ems_dp.config import SolverConfig
from ems_dp.errors import EmsDpError
from ems_dp.solvers.ecms import ECMS, AdaptiveECMS
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.rule_based import ChargeDepletingSustaining
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.vehicle.params import Params

PLANNERS = ("dp", "ltdp", "ecms")
CONTROLLERS = ("aecms", "cdcs")
STRATEGIES = PLANNERS + CONTROLLERS
DEFAULT_STRATEGIES = ("dp", "ltdp")
LABELS = {"dp": "standard DP", "ltdp": "LT-DP", "ecms": "ECMS", "aecms": "A-ECMS", "cdcs": "CD-CS"}


def parse_strategies(text: str) -> tuple[str, ...]:
    """'dp,ltdp,cdcs' -> ('dp', 'ltdp', 'cdcs'); EmsDpError naming the unknown ones."""
    names = tuple(dict.fromkeys(s.strip() for s in text.split(",") if s.strip()))
    unknown = [s for s in names if s not in STRATEGIES]
    if unknown or not names:
        raise EmsDpError(f"unknown strategy {', '.join(unknown) or '(none given)'}: choose from "
                         f"{', '.join(STRATEGIES)}")
    return names


def make_strategy(name: str, params: Params, solver: SolverConfig, tables=None):
    """The strategy `name` (STRATEGIES) configured from solver.yaml: a planner (`dp`, `ltdp`, `ecms`:
    `solve(demand, soc, target, ...)`) or a fresh controller (`aecms`, `cdcs`: `decide(...)`). `ltdp`
    needs its `tables` (solvers.ltdp.table_cache.load_or_build); the others need none."""
    if name in CONTROLLERS:
        return _controller(name, params, solver)
    if name == "ecms":
        return ECMS.from_config(params, solver)
    if name == "ltdp":
        if tables is None:
            raise EmsDpError("strategy 'ltdp' needs its tables")
        return LookupDP.from_config(tables, params, solver)
    if name == "dp":
        return StandardDP.from_config(params, solver)
    raise EmsDpError(f"unknown strategy {name!r}: choose from {', '.join(STRATEGIES)}")


def _controller(name: str, params: Params, solver: SolverConfig):
    """A fresh controller `aecms` or `cdcs` configured from solver.yaml's `strategies`."""
    if name == "aecms":
        return AdaptiveECMS.from_config(params, solver)
    if name == "cdcs":
        return ChargeDepletingSustaining.from_config(params, solver)
    raise EmsDpError(f"{name!r} is not a controller (controllers: {', '.join(CONTROLLERS)})")


def shortfall_charged_fuel(params: Params, fuel_kg: float, soc_final: float, soc_target: float,
                           factor: float) -> float:
    """Fuel (kg) with only a final SOC below the target charged (soc_corrected_fuel's rate), a surplus not
    credited: the planners' own objective (the target is a lower bound), under which standard DP is the
    optimum every strategy is measured against. (On a downhill the planners are indifferent to how much
    of the free braking energy they keep above the target; crediting it would rank plans by that.)"""
    return fuel_kg + factor * max(0.0, soc_target - soc_final) * params.e_cap / params.lhv


def soc_corrected_fuel(params: Params, fuel_kg: float, soc_final: float, soc_target: float, factor: float) -> float:
    """Fuel (kg) at equal final SOC: the battery energy a run ends below the target (above: negative),
    charged with the stated equivalence factor, fuel + factor * (target - final) * E_cap / LHV."""
    return fuel_kg + factor * (soc_target - soc_final) * params.e_cap / params.lhv
