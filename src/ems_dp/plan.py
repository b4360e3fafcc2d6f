"""The result of a solve: a per-step plan of gear, clutch and torque set-points with predictions.

A `Plan` is what both solvers return and what the forward model, the metrics, the CLI and the ROS
planner consume. Step i of a plan is step `start_step + i` of the drive it was solved for.
"""
from __future__ import annotations

import enum
import json
import warnings
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from ems_dp.contract import Flag, Mode, PlanStatus, SetPoint
from ems_dp.errors import EmsDpError

# Per-step flags (bit mask) and statuses, as defined in contract.Flag / contract.PlanStatus
FLAG_BRAKE_BELOW_TABLE = int(Flag.BRAKE_BELOW_TABLE)
FLAG_BEYOND_DRIVETRAIN = int(Flag.BEYOND_DRIVETRAIN)
FLAG_SPEED_BEYOND_TABLE = int(Flag.SPEED_BEYOND_TABLE)

STATUS_OK = PlanStatus.OK
STATUS_BEST_EFFORT = PlanStatus.BEST_EFFORT
STATUS_TARGET_ADJUSTED = PlanStatus.TARGET_ADJUSTED


class Solver(str, enum.Enum):
    """Which planner made a plan (Plan.solver): the same names as the strategies (`ems-dp compare
    --strategies`, the planner node's `strategy`, batch rows); a str, so JSON carries its value."""

    LTDP = "ltdp"            # lookup-table DP (solvers.ltdp)
    DP = "dp"                # the standard DP (solvers.standard_dp)
    ECMS = "ecms"            # ECMS with its factor bisected on the route (solvers.ecms)

    @classmethod
    def parse(cls, name: str) -> "Solver":
        """A solver from its name, or from the earlier spellings ("lookup", "standard"; a plan file
        written with them) with a DeprecationWarning."""
        if name in SOLVER_ALIASES:
            warnings.warn(f"solver name {name!r} is deprecated: use {SOLVER_ALIASES[name]!r}", DeprecationWarning,
                          stacklevel=2)
            name = SOLVER_ALIASES[name]
        try:
            return cls(name)
        except ValueError:
            raise EmsDpError(f"solver must be one of {', '.join(s.value for s in cls)}, got {name!r}") from None


SOLVER_ALIASES = {"lookup": "ltdp", "standard": "dp"}      # deprecated spellings -> names


class Band(str, enum.Enum):
    """How a replan searched near the previous trajectory (PlanStats.band; a str, so JSON and the plan
    files carry its value)."""

    OFF = "off"              # no band: a first solve, or a solver without one
    USED = "used"            # the optimum lies inside the band (or the kept cost-to-go was followed)
    FALLBACK = "fallback"    # the band could not hold it: the whole lattice decided (PlanStats.band_reason)


@dataclass(frozen=True)
class PlanStats:
    """What a solve reports beside its plan; None where its solver does not report it (and then it is not
    in the plan's JSON either). Seconds, counts, kg, J."""

    # LT-DP (solvers.ltdp.solver)
    sweep_s: float | None = None              # s in min-plus sweeps
    edges_s: float | None = None              # s building the edges
    nodes: int | None = None                  # lattice (or DP grid) nodes per step boundary
    edges_per_step: int | None = None
    extra_edges_per_step: float | None = None
    extra_edges_used: int | None = None
    cone_nodes: int | None = None
    stored_rows: int | None = None            # cost-to-go rows kept (the others swept again when followed)
    realise_retries: int | None = None        # edges with no exact realisation, dropped
    cost_corrections: int | None = None       # sweeps again after a realised edge came out dearer
    tail_resolves: int | None = None
    leftover_spent_j: float | None = None     # J above the target spent at the end
    cost_to_go_kg: float | None = None
    band: Band | None = None                  # how a replan used the band around the previous trajectory
    band_reason: str | None = None            # why the band did not hold (Band.FALLBACK)
    reused_cost_to_go: bool | None = None     # followed the kept cost-to-go instead of sweeping
    brake_below_table_steps: int | None = None
    battery_passes: int | None = None         # solves along the trajectory found (battery.model: table)
    battery_ref_moved_j: float | None = None  # J the last solve's trajectory moved from the one it was along
    gear_rounds: int | None = None            # path solves with the gears held (a cost per shift, a dwell)
    # standard DP
    max_controls: int | None = None
    # ECMS
    equivalence_factor: float | None = None   # -, its constant factor
    bisection_passes: int | None = None
    # set where the plan is used
    prediction_trusted: bool | None = None    # the planner core: the prediction was planned on as it is
    solve_cpu_s: float | None = None          # the planner node: CPU time of the solve's thread
    cycle: str | None = None                  # `ems-dp plan`: the drive planned
    distance_m: float | None = None

    def to_dict(self) -> dict:
        """The reported fields (JSON values: the band as its string)."""
        return {k: (v.value if isinstance(v, Band) else v) for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, d: dict) -> "PlanStats":
        """From to_dict's output; EmsDpError naming an unknown field."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise EmsDpError(f"plan stats: unknown field {', '.join(unknown)}")
        d = dict(d)
        if d.get("band") is not None:
            d["band"] = Band(d["band"])
        return cls(**d)


@dataclass(frozen=True)
class ValueWindow:
    """A plan's cost-to-go near its trajectory: what the execution at the measured demand needs of it.

    Row i is step boundary start_step + i of the plan (i = 0..n_steps, the last the terminal cost): the
    least fuel (kg) from battery energy base[i] + offsets[s] (J) to the trip's end, +inf where the solve
    did not compute it (outside its cone, band or the SOC window). `on`: with the engine running at that
    boundary, `off`: stopped (None: the same, no cost per engine start).
    """

    base: np.ndarray       # J per step boundary, [n + 1]
    offsets: np.ndarray    # J, ascending, [S]
    on: np.ndarray         # kg, [n + 1, S]
    off: np.ndarray | None = None

    @property
    def rows(self) -> int:
        return self.base.shape[0]


@dataclass
class Plan:
    """Planned trajectory. Arrays of length n_steps unless noted; SI units."""

    solver: Solver              # which planner made it
    start_step: int             # index of the first planned step in the drive
    dt: float                   # s
    gear: np.ndarray            # int, 1..G; 0 = standstill / neutral
    mode: np.ndarray            # int, MODE_STANDSTILL / MODE_ELECTRIC / MODE_HYBRID
    t_ice: np.ndarray           # N m, engine torque set-point
    t_em: np.ndarray            # N m, motor torque set-point (feed-forward)
    soc: np.ndarray             # -, predicted SOC at each step boundary, length n_steps + 1
    fuel: np.ndarray            # kg, predicted fuel per step
    flags: np.ndarray           # int, FLAG_* bit mask per step
    soc_target: float           # -, requested final SOC
    soc_target_used: float      # -, final SOC target actually planned for
    solve_seconds: float = 0.0  # s, wall time of the solve
    status: PlanStatus = STATUS_OK
    message: str = ""
    stats: PlanStats = field(default_factory=PlanStats)
    power: np.ndarray | None = None    # W, wheel power each step was planned for (the predicted demand)
    speed: np.ndarray | None = None    # m/s, its mean speed
    air_density: np.ndarray | None = None  # kg/m^3, its air density (the engine's full load)
    value: ValueWindow | None = None   # the cost-to-go near the trajectory (LT-DP)

    @property
    def n_steps(self) -> int:
        return len(self.gear)

    @property
    def clutch_closed(self) -> np.ndarray:
        """True where the engine is coupled and running."""
        return self.mode == int(Mode.HYBRID)

    @property
    def fuel_total(self) -> float:
        """Predicted fuel over the plan, kg."""
        return float(np.sum(self.fuel))

    @property
    def soc_final(self) -> float:
        return float(self.soc[-1])

    def to_dict(self) -> dict:
        return {
            "solver": self.solver.value, "start_step": self.start_step, "dt": self.dt,
            "soc_target": self.soc_target, "soc_target_used": self.soc_target_used,
            "solve_seconds": self.solve_seconds, "status": str(self.status), "message": self.message,
            "stats": self.stats.to_dict(),
            "gear": self.gear.tolist(), "mode": self.mode.tolist(), "t_ice": self.t_ice.tolist(),
            "t_em": self.t_em.tolist(), "soc": self.soc.tolist(), "fuel": self.fuel.tolist(),
            "flags": self.flags.tolist(),
        }

    def save(self, path) -> None:
        """Write as JSON."""
        Path(path).write_text(json.dumps(self.to_dict()))

    @classmethod
    def from_dict(cls, d: dict) -> "Plan":
        arr = {k: np.asarray(d[k]) for k in ("gear", "mode", "t_ice", "t_em", "soc", "fuel", "flags")}
        return cls(solver=Solver.parse(d["solver"]), start_step=int(d["start_step"]), dt=float(d["dt"]),
                   soc_target=float(d["soc_target"]), soc_target_used=float(d["soc_target_used"]),
                   solve_seconds=float(d.get("solve_seconds", 0.0)), status=PlanStatus(d.get("status", "ok")),
                   message=d.get("message", ""), stats=PlanStats.from_dict(d.get("stats", {})),
                   gear=arr["gear"].astype(int), mode=arr["mode"].astype(int),
                   t_ice=arr["t_ice"].astype(float), t_em=arr["t_em"].astype(float),
                   soc=arr["soc"].astype(float), fuel=arr["fuel"].astype(float),
                   flags=arr["flags"].astype(int))

    @classmethod
    def load(cls, path) -> "Plan":
        return cls.from_dict(json.loads(Path(path).read_text()))

    def setpoint(self, step: int) -> SetPoint:
        """Set-point for absolute drive step `step` (must lie inside the plan)."""
        i = step - self.start_step
        if not 0 <= i < self.n_steps:
            raise IndexError(f"step {step} outside plan [{self.start_step}, {self.start_step + self.n_steps})")
        return SetPoint(step=step, gear=int(self.gear[i]), mode=Mode(int(self.mode[i])), t_ice=float(self.t_ice[i]),
                        t_em=float(self.t_em[i]), soc_predicted=float(self.soc[i + 1]))
