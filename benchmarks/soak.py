"""Soak: the full 5906 s recorded drive in closed loop, three times in a row, one planner process.

Prints the planner's RSS at start and end (and its peak), solve time p50/p99 per run (all plans, and the
replans alone: the initial plan of each run is a cold solve), and compares the messages the
simulator published with what the recorder wrote (nothing may be dropped). Nothing is asserted; the
figures go in the closing note. Usage: python benchmarks/soak.py [--runs 3] [--duration 0] [--max-rate 200]
"""
import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ems_dp.recording.bag import read_messages
from ems_dp.recording.replay import load_recording, summarize
from ems_dp.ros.launch import Session
from ems_dp.vehicle.route import shipped_drive


def rss_mb(pid: int, field: str = "VmRSS") -> float:
    """Resident memory of a process (MB); field VmHWM: its peak so far."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=0.0, help="s of the drive (0 = all 5906 s)")
    ap.add_argument("--max-rate", type=float, default=200.0)
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ems_soak_"))
    drive = {"drive_file": str(shipped_drive()), "start": 0.0, "duration": a.duration}
    rows = []
    with Session(work / "logs") as s:
        planner = s.start("planner", {"soc_target": 0.3, "use_sim_time": True, "preallocate_steps": 6000})
        time.sleep(4.0)
        rss0 = rss_mb(planner.proc.pid)
        for run in range(1, a.runs + 1):
            bag = work / f"bag{run}"
            s.start("recorder", {"bag": str(bag)}, name=f"recorder{run}")
            s.start("route_provider", {**drive, "route_id": run, "use_sim_time": True}, name=f"route{run}")
            summary = work / f"summary{run}.json"
            t0 = time.monotonic()
            s.start("powertrain_sim", {**drive, "route_id": run, "soc_initial": 0.9, "max_rate": a.max_rate,
                                       "summary_file": str(summary)}, name=f"sim{run}")
            rc = s.wait(f"sim{run}", 3600)
            wall = time.monotonic() - t0
            time.sleep(0.5)
            s.stop(f"route{run}")
            s.stop(f"recorder{run}")
            res = json.loads(summary.read_text())
            recording = load_recording(bag)
            rec = summarize(recording)
            replan_ms = np.array([p.solve_time for p in recording.plans if p.trigger != "initial"]) * 1e3
            # during the drive each step publishes once on each topic (stamps > 0); copies of the initial
            # state sent before discovery matched the recorder are not counted
            driving = {}
            for topic, m, _t in read_messages(bag, topics=list(res["published"])):
                st = m.clock if topic == "/clock" else m.header.stamp
                if st.sec + st.nanosec * 1e-9 > 0:
                    driving[topic] = driving.get(topic, 0) + 1
            lost = {t: res["steps"] - driving.get(t, 0) for t in res["published"]}
            rows.append({"run": run, "rc": rc, "wall_s": round(wall, 1), "steps": res["steps"],
                         "fallback_steps": res["fallback_steps"], "fuel_l_per_100km": round(res["fuel_l_per_100km"], 4),
                         "fuel_g": round(res["fuel_g"], 2),
                         "soc_final": round(res["soc_final"], 4), "replans": rec["replans"],
                         "solve_p50_ms": round(rec["solve_p50_ms"], 1), "solve_p99_ms": round(rec["solve_p99_ms"], 1),
                         "replan_p50_ms": round(float(np.percentile(replan_ms, 50)), 1),
                         "replan_p99_ms": round(float(np.percentile(replan_ms, 99)), 1),
                         "setpoint_latency_max_ms": round(rec.get("setpoint_latency_max_ms", float("nan")), 1),
                         "steps_minus_recorded_while_driving": lost,
                         "planner_rss_mb": round(rss_mb(planner.proc.pid), 1),
                         "planner_peak_rss_mb": round(rss_mb(planner.proc.pid, "VmHWM"), 1)})
            print(json.dumps(rows[-1]), flush=True)
        rss1 = rss_mb(planner.proc.pid)
    print(f"planner RSS: start {rss0:.1f} MB, end {rss1:.1f} MB")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
