"""Job: the closed loop over DDS (route provider, planner, powertrain simulator, recorder processes)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ems_dp.app.plan_drive import plan_drive, simulate_plan
from ems_dp.app.setup import Setup
from ems_dp.config import PACKAGE_ROOT
from ems_dp.errors import EmsDpError
from ems_dp.recording.replay import load_recording, summarize
from ems_dp.runtime.loop_summary import LoopSummary
from ems_dp.vehicle.route import shipped_drive


@dataclass(frozen=True)
class LoopOptions:
    """How to run the loop: stepping (lockstep | realtime), rates, prediction horizon and noise, limits."""

    mode: str = "lockstep"
    max_rate: float = 200.0        # lockstep: steps per wall second at most (0 = unlimited)
    speed_factor: float = 1.0      # realtime: drive seconds per wall second
    horizon: float = 0.0           # s, route prediction horizon (0 = whole trip)
    noise_std: float = 0.0         # m/s, speed prediction noise
    timeout: float = 900.0         # wall s before giving up
    planner: dict = field(default_factory=dict)   # extra planner node parameters
    route: dict = field(default_factory=dict)     # extra route provider parameters (profile, segment_length,
                                                  # speed_bias, grade_bias, update_period, noise_correlation)


@dataclass(frozen=True)
class LoopResult:
    """A closed-loop run: the simulator's consumption figures and the recording's loop statistics
    (`closed_loop`), the drive driven (name, start_s, duration_s, distance_km), the offline LT-DP plan of
    the same drive for reference (`offline`, its consumption figures; None if skipped)."""

    closed_loop: LoopSummary
    drive: dict
    offline: dict | None
    bag: Path
    log_dir: Path

    @property
    def domain_id(self) -> int:
        return self.closed_loop.domain_id

    def to_dict(self) -> dict:
        """`ems-dp loop --json`: `closed_loop` (LoopSummary's fields and `drive`), `offline_ltdp`."""
        return {"closed_loop": {**self.closed_loop.to_dict(), "drive": self.drive}, "offline_ltdp": self.offline}


def run_loop(setup: Setup, drive_file=None, start: float = 0.0, duration: float | None = None,
             soc_initial: float = 0.9, soc_final: float = 0.3, options: LoopOptions | None = None,
             bag=None, log_dir=None, offline: bool = True) -> LoopResult:
    """Drive [start, start + duration] s of `drive_file` (default: the shipped drive) in closed loop.

    Every node gets the configuration of `setup` (Setup.node_params). bag: directory to write (default
    bags/run_<time>); log_dir: node logs (default beside the bag). offline: also plan the drive offline.
    """
    from ems_dp.ros.launch import run_closed_loop
    o = options or LoopOptions()
    drive_path = Path(drive_file or shipped_drive()).resolve()
    drive = setup.drive(drive_path, start, duration)       # validates the segment before any process starts
    setup.check_soc(soc_initial, soc_final)
    setup.tables()     # build the cache once here, not in the planner process
    bag = Path(bag) if bag else PACKAGE_ROOT / "bags" / time.strftime("run_%Y%m%d_%H%M%S")
    logs = Path(log_dir) if log_dir else bag.parent / (bag.name + "_logs")
    physics = setup.node_params()
    cache = {"cache_dir": str(setup.cache_dir.resolve())} if setup.cache_dir else {}
    try:
        res = run_closed_loop(bag, logs, start=start, duration=duration or 0.0, soc_initial=soc_initial,
                              soc_target=soc_final, mode=o.mode, drive_file=str(drive_path), timeout=o.timeout,
                              planner_params={**physics, **cache, **o.planner},
                              sim_params={"max_rate": o.max_rate, "speed_factor": o.speed_factor, **physics},
                              route_params={"horizon": o.horizon, "noise_std": o.noise_std, **o.route, **physics},
                              progress=setup.log)
    except (FileNotFoundError, FileExistsError, TimeoutError, RuntimeError) as exc:
        raise EmsDpError(str(exc).splitlines()[0]) from None
    res = res.with_recording(summarize(load_recording(bag)))
    ref = None
    if offline:
        plan = plan_drive(setup, drive, soc_initial, soc_final).plan
        ref = simulate_plan(setup, drive, plan, soc_initial).metrics
    info = {"name": drive.name, "start_s": start, "duration_s": drive.duration, "distance_km": drive.distance / 1e3}
    return LoopResult(closed_loop=res, drive=info, offline=ref, bag=bag, log_dir=logs)
