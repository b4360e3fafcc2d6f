"""Jobs on recorded drives (bags): replay the plans, re-simulate the drive, inspect, repair."""
from __future__ import annotations

from dataclasses import dataclass

from ems_dp.app.setup import Setup
from ems_dp.errors import EmsDpError
from ems_dp.recording.bag import repair
from ems_dp.recording.replay import Recording, ReplayResult, load_recording, recorded_drive, replay, summarize
from ems_dp.runtime.closed_loop import InProcessResult, run_inprocess
from ems_dp.runtime.planner_core import PlannerSettings
from ems_dp.runtime.prediction_trust import TrustSettings
from ems_dp.vehicle.metrics import consumption
from ems_dp.vehicle.route import Drive


@dataclass(frozen=True)
class ResimulationResult:
    """The recorded drive re-run in closed loop (in process) with other settings, beside the recording.
    Both dicts hold the `metrics.consumption` keys and the loop statistics (replans, fallback steps)."""

    drive: Drive
    soc_initial: float
    recorded: dict
    resimulated: InProcessResult

    def to_dict(self) -> dict:
        """`ems-dp replay --resimulate --json`."""
        return {"recorded": self.recorded, "resimulated": self.resimulated.to_dict()}


@dataclass(frozen=True)
class BagResult:
    """What `bag info` or `bag repair` found: replay.summarize's figures, or the repair's account."""

    action: str
    values: dict


def _load(bag) -> Recording:
    try:
        return load_recording(bag)
    except (OSError, ValueError) as exc:
        raise EmsDpError(f"{bag}: cannot read bag ({exc})") from None


def replay_bag(setup: Setup, bag) -> ReplayResult:
    """Re-solve every plan in `bag` with this configuration and compare with the recorded set-points."""
    rec = _load(bag)
    lt = setup.lookup()
    try:
        return replay(rec, lt, progress=setup.progress("replay"), trust=TrustSettings.from_config(setup.solver))
    except EmsDpError as exc:
        raise EmsDpError(f"{bag}: {exc}") from None


def resimulate_bag(setup: Setup, bag, soc_final: float | None = None, soc_drift: float = 0.01,
                   replan_period: int = 60, soc_initial: float = 0.9) -> ResimulationResult:
    """Drive the recorded route again in closed loop (PlannerCore + SimulatorCore, no ROS).

    soc_final: the final-SOC target (default: the recorded one); soc_initial: used only if the bag holds
    no battery state.
    """
    rec = _load(bag)
    if not rec.routes or not rec.states:
        raise EmsDpError(f"{bag}: the bag holds no route or powertrain state to re-simulate")
    try:
        drive = recorded_drive(rec)
    except EmsDpError as exc:
        raise EmsDpError(f"{bag}: {exc}") from None
    recorded = summarize(rec)
    soc0 = float(rec.battery[0][1]) if rec.battery else soc_initial
    target = soc_final if soc_final is not None else (float(rec.plans[0].soc_target) if rec.plans else 0.3)
    settings = PlannerSettings(soc_target=target, soc_drift=soc_drift, replan_period=replan_period)
    new = run_inprocess(setup.lookup(), drive, soc0, settings, trust=TrustSettings.from_config(setup.solver))
    recorded.update(consumption(setup.params, drive.distance, soc0, recorded.get("soc_final", soc0),
                                recorded.get("fuel_g", 0.0) / 1e3).to_dict())
    return ResimulationResult(drive=drive, soc_initial=soc0, recorded=recorded, resimulated=new)


def bag_info(bag) -> BagResult:
    """Message counts and closed-loop figures of a bag (replay.summarize)."""
    return BagResult("info", summarize(_load(bag)))


def repair_bag(bag) -> BagResult:
    """Re-index a bag whose recorder was killed (bag.repair)."""
    try:
        return BagResult("repair", repair(bag))
    except (OSError, ValueError) as exc:
        raise EmsDpError(f"{bag}: {exc}") from None
