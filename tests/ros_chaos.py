"""Chaos over a drive (issue 23.2): a closed loop (recorder, route provider, planner, simulator) in which the
planner, the route provider and the recorder are killed with SIGKILL at seeded random moments of the drive
and restarted at once, as a supervisor (or the launch file's respawn) would, with the parameters they
started with (a recorder into a new bag directory). Run in its own process with the ROS environment of the
session's domain; prints a JSON report as its last line.

    ros_chaos.py WORK DRIVE [--duration S] [--kills N] [--rate R] [--seed S] [--kinds planner,route_provider,recorder]

--kills 0 is the undisturbed run to compare with. The report: the simulator's summary (fuel, final SOC,
fallback steps, unmet demand, speed error), the kills, and what the bags hold together: each step's record
(its PowertrainState, which says whether the step ran on the fallback) or its absence.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from pathlib import Path

import rclpy
from rosgraph_msgs.msg import Clock

from ems_dp.recording.replay import load_recording
from ems_dp.ros.interfaces import QOS_STREAM
from ems_dp.ros.launch import LOOP_SUBSCRIBERS, Session

KINDS = ("planner", "route_provider", "recorder")


def kill_schedule(kinds, kills: int, first: float, last: float, seed: int) -> list[tuple[float, str]]:
    """(drive time s, node kind) of every kill, in order: `kills` per kind, uniform in [first, last]."""
    rng = random.Random(seed)
    return sorted((rng.uniform(first, last), kind) for kind in kinds for _ in range(kills))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("work", type=Path)
    ap.add_argument("drive")
    ap.add_argument("--start", type=float, default=0.0)
    ap.add_argument("--duration", type=float, default=0.0, help="s of the drive (0: to its end)")
    ap.add_argument("--soc-initial", type=float, default=0.9)
    ap.add_argument("--soc-target", type=float, default=0.3)
    ap.add_argument("--kills", type=int, default=10, help="kills per node kind")
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--rate", type=float, default=20.0, help="steps per wall second (lockstep max_rate)")
    ap.add_argument("--setpoint-timeout", type=float, default=0.1, help="wall s the simulator waits per step")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--namespace", default="chaos")
    ap.add_argument("--timeout", type=float, default=3600.0)
    ap.add_argument("--schedule", default="", help="kind@drive-s,... instead of the random kills (to reproduce)")
    a = ap.parse_args()
    from ems_dp.vehicle.route import load_drive
    seg = load_drive(a.drive).segment(a.start, a.duration or None)
    drive_steps, duration = seg.n_steps, seg.n_steps * seg.dt     # (kill times in drive seconds)
    kinds = [k for k in a.kinds.split(",") if k]
    # not in the first or last 30 steps: the start is the launch's business, the end the final SOC's
    events = kill_schedule(kinds, a.kills, 30.0, duration - 30.0, a.seed)
    if a.schedule:
        events = sorted((float(t), k) for k, t in (e.split("@") for e in a.schedule.split(",")))
    drive = {"drive_file": a.drive, "start": a.start, "duration": duration}
    params = {
        "recorder": {"flush_period": 1.0},
        "route_provider": {**drive, "use_sim_time": True, "min_subscribers": LOOP_SUBSCRIBERS},
        "planner": {"soc_target": a.soc_target, "use_sim_time": True, "min_subscribers": LOOP_SUBSCRIBERS},
    }
    work = a.work
    work.mkdir(parents=True, exist_ok=True)
    session = Session(work / "logs", domain_id=int(os.environ["ROS_DOMAIN_ID"]), namespace=a.namespace)
    bags: list[Path] = []
    names = {}

    def start(kind: str) -> None:
        n = sum(1 for k in names.values() if k == kind)
        name = f"{kind}_{n}"
        extra = {}
        if kind == "recorder":
            bags.append(work / f"bag_{len(bags):02d}")
            extra = {"bag": str(bags[-1])}
        session.start(kind, {**params[kind], **extra}, name=name)
        names[name] = kind

    rclpy.init()
    node = rclpy.create_node("ems_chaos", namespace=a.namespace)
    clock = [0.0]
    node.create_subscription(Clock, f"/{a.namespace}/clock",
                             lambda m: clock.__setitem__(0, m.clock.sec + m.clock.nanosec * 1e-9), QOS_STREAM)
    kills, died, report = [], [], {}
    stopped = set()      # the processes the harness ended (a kill, or the end of the drive)
    summary_file = work / "summary.json"

    def note_deaths(s: Session) -> None:
        # a node that ends on its own is a finding (a supervisor would respawn it, unseen): its exit code,
        # the drive time and the end of its log
        for n in names:
            rc_n = s.procs[n].proc.poll()
            if rc_n is not None and n not in stopped:
                stopped.add(n)
                died.append({"name": n, "rc": rc_n, "t": round(clock[0], 1), "log": s.log_text(n)[-3000:]})
    try:
        with session as s:
            for kind in ("recorder", "route_provider", "planner"):
                start(kind)
            t0 = time.monotonic()
            s.start("powertrain_sim", {**drive, "soc_initial": a.soc_initial, "mode": "lockstep",
                                       "max_rate": a.rate, "setpoint_timeout": a.setpoint_timeout,
                                       "summary_file": str(summary_file), "min_subscribers": LOOP_SUBSCRIBERS},
                    nice=10)
            sim = s.procs["powertrain_sim"].proc
            i = 0
            while sim.poll() is None and time.monotonic() - t0 < a.timeout:
                rclpy.spin_once(node, timeout_sec=0.02)
                while i < len(events) and clock[0] >= events[i][0]:
                    kind = events[i][1]
                    live = [n for n, k in names.items() if k == kind and s.procs[n].proc.poll() is None]
                    for n in live:
                        stopped.add(n)
                        s.stop(n, sig=9)
                    kills.append({"t": round(clock[0], 1), "planned": round(events[i][0], 1), "kind": kind,
                                  "killed": live})
                    start(kind)
                    i += 1
                note_deaths(s)
            rc = s.wait("powertrain_sim", 60)
            note_deaths(s)
            wall = time.monotonic() - t0
            # as a launch would end them: the recorder last, once what the others sent is in
            rcs = {n: s.stop(n) for n in sorted(names, key=lambda n: names[n] == "recorder")
                   if s.procs[n].proc.poll() is None}
        report["sim_exit"] = rc
        report["wall_s"] = wall
        report["clean_exits"] = rcs
        report["summary"] = json.loads(summary_file.read_text()) if summary_file.exists() else None
        report["kills"] = kills
        report["died"] = died
        # the bags: each readable (a killed recorder's up to its last closed chunk), and together each step's
        # record: the state after step j (its `step` is j + 1) says whether j ran on the fallback
        per_bag, record = [], {}
        setpoint_steps = set()
        for b in bags:
            try:
                rec = load_recording(b)
            except Exception as exc:  # noqa: BLE001 - reported: an unreadable bag is a finding
                per_bag.append({"bag": b.name, "error": f"{type(exc).__name__}: {exc}"})
                continue
            steps = [int(m.step) for m in rec.states]
            per_bag.append({"bag": b.name, "closed": (b / "metadata.yaml").exists(), "states": len(steps),
                            "first": min(steps, default=-1), "last": max(steps, default=-1),
                            "setpoints": len(rec.setpoints), "damage": dict(rec.damage)})
            for m in rec.states:
                record.setdefault(int(m.step), bool(m.fallback))
            setpoint_steps.update(int(m.step) for m in rec.setpoints)
        n = drive_steps
        missing = [j for j in range(n) if j + 1 not in record]
        fallback_recorded = sorted(j for j in range(n) if record.get(j + 1))
        report["bags"] = per_bag
        report["steps"] = n
        report["steps_without_record"] = len(missing)
        report["first_missing"] = missing[:20]
        report["fallback_steps_recorded"] = len(fallback_recorded)
        # a step that ran on a set-point whose set-point the bags hold, or on the fallback
        report["steps_on_setpoints_recorded"] = sum(1 for j in range(n) if record.get(j + 1) is False
                                                    and j in setpoint_steps)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
