"""Overload (issue 23.3): the closed loop in real time at `rate` steps per wall second while busy loops (one per
core, at normal priority) saturate the machine. A set-point must arrive within its step's slot
(1 / rate s): a miss is counted by the simulator (`missing_setpoints`, in /diagnostics and the summary) and
the step runs on its fallback rule; one that arrives after its step is counted late. The bag must hold
every message published (the simulator's counts, every set-point the simulator received) and every step's
record. No rclpy here: the loop runs in node processes (ems_dp.ros.launch).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

from ems_dp.recording.replay import load_recording
from ems_dp.ros.launch import run_closed_loop

BUSY = "while True:\n    pass\n"


def busy_loops(n: int) -> list[subprocess.Popen]:
    """n processes that each keep one core busy (until killed)."""
    return [subprocess.Popen([sys.executable, "-c", BUSY], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True) for _ in range(n)]


def run_overload(work: Path, drive_file: str, rate: float = 200.0, start: float = 0.0, duration: float = 2000.0,
                 busy: int | None = None, soc_initial: float = 0.9, soc_target: float = 0.3, nice: int = 0,
                 timeout: float = 900.0) -> dict:
    """One loop in real time at `rate` steps/s with `busy` busy loops (default: one per core) at normal
    priority, the loop's nodes at `nice` (< 0: above the load; needs the privilege); the figures."""
    busy = os.cpu_count() if busy is None else busy
    procs = busy_loops(busy)
    try:
        # the simulator at the nodes' priority (the default loop lowers it for lockstep runs): here it keeps
        # the time, and a starved simulator would turn every step into a miss of its own making
        res = run_closed_loop(work / "bag", work / "logs", start=start, duration=duration, soc_initial=soc_initial,
                              soc_target=soc_target, mode="realtime", drive_file=drive_file, timeout=timeout,
                              sim_params={"speed_factor": float(rate)}, sim_nice=nice, node_nice=nice)
    finally:
        for p in procs:
            p.kill()
            p.wait()
    rec = load_recording(work / "bag")
    custom = yaml.safe_load((work / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"][
        "custom_data"]
    records = {int(m.step): bool(m.fallback) for m in rec.states}
    return {
        "rate": rate, "busy": busy, "nice": nice, "steps": res.steps, "wall_s": res.wall_s,
        "deadline_misses": res.missing_setpoints, "late_setpoints": res.late_setpoints,
        "fallback_steps": res.fallback_steps, "invalid_setpoints": res.invalid_setpoints,
        "setpoints_received": res.setpoints_received, "setpoints_in_bag": len(rec.setpoints),
        "published": res.published, "in_bag": {t: rec.counts.get(t, 0) for t in res.published},
        "demands_in_bag": len(rec.demands),
        "steps_without_record": sum(1 for j in range(res.steps) if j + 1 not in records),
        "fallback_recorded": sum(1 for j in range(res.steps) if records.get(j + 1)),
        "overruns": res.overruns,
        "recorder_lost": int(custom["messages_lost"]), "lost_detection": custom["lost_detection"] == "True",
        "fuel_g": res.fuel_g, "soc_final": res.soc_final, "unmet_traction_steps": res.unmet_traction_steps,
        "speed_max_error_mps": res.speed_max_error_mps, "setpoint_wait_p50_s": res.setpoint_wait_p50_s,
        "setpoint_wait_max_s": res.setpoint_wait_max_s,
    }
