"""The longer fuzz run (issue 23.1): tests/ros_fuzz.py at a live planner, simulator and route provider, set up
as tests/test_ros_fuzz.py does, with more messages and parameter sets; prints each node's figures.

    python benchmarks/fuzz_nodes.py --messages 100000 --params 10000 --seed 7 [--targets planner,sim,route]

Each target: no crash, no traceback in any log, every refusal named, valid traffic served (the same
checks as the tests, printed rather than asserted; exit status 1 if any fails).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from ems_dp.ros.launch import Session

ROOT = Path(__file__).resolve().parents[1]
VAIL = ROOT / "data" / "cycles" / "vail_to_golden_i70.csv"
FUZZ = ROOT / "tests" / "ros_fuzz.py"


def start(s: Session, target: str, tmp: Path, messages: int) -> list:
    """Start the target's nodes; the fuzzer's arguments."""
    if target == "planner":
        s.start("planner", {"soc_target": 0.3, "use_sim_time": True, "diagnostics_period": 0.2,
                            "replan_period_steps": 0, "deterministic": False})
        return ["planner", str(VAIL)]
    if target == "sim":
        # driving long enough for the storm (~1 ms per set-point) and the parameters
        dur = min(5700.0, 4000.0 + messages / 10.0)
        drive = {"drive_file": str(VAIL), "start": 200.0, "duration": dur}
        s.start("route_provider", {**drive, "use_sim_time": True})
        s.start("planner", {"soc_target": 0.8, "use_sim_time": True})
        s.start("powertrain_sim", {**drive, "soc_initial": 0.9, "max_rate": 100.0, "setpoint_timeout": 0.5,
                                   "summary_file": str(tmp / "summary.json")})
        return ["sim", "--pin", "max_rate", "--drive-steps", str(int(dur))]  # (the drive outlasts the parameters)
    s.start("route_provider", {"drive_file": str(VAIL), "start": 200.0, "duration": 600.0, "horizon": 120.0,
                               "update_period": 10})
    return ["route", "--steps", "600"]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--messages", type=int, default=100000)
    ap.add_argument("--params", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--targets", default="planner,sim,route")
    a = ap.parse_args()
    ok = True
    for target in a.targets.split(","):
        tmp = Path(tempfile.mkdtemp(prefix=f"fuzz_{target}_"))
        with Session(tmp / "logs") as s:
            args = start(s, target, tmp, a.messages)
            r = subprocess.run([sys.executable, str(FUZZ), *args, "--messages", str(a.messages), "--params",
                                str(a.params), "--seed", str(a.seed)], env=s.env, capture_output=True, text=True)
            logs = {n: s.log_text(n) for n in s.procs}
            alive = {n: s.wait(n, 0.1) is None for n in s.procs}
        try:
            out = json.loads(r.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            print(f"{target}: the fuzzer failed:\n{r.stderr[-3000:]}")
            ok = False
            continue
        tracebacks = [n for n, t in logs.items() if "Traceback" in t]
        params = {n: {k: p[k] for k in ("sets", "accepted", "refused", "refused_without_reason")}
                  for n, p in out["param_sets"].items()}
        good = not out["errors"] and not tracebacks and all(p["refused_without_reason"] == 0 for p in params.values())
        if target != "sim":
            good = good and all(alive.values())
        ok = ok and good
        print(f"{target}: {'ok' if good else 'FAILED'}  messages {out['messages']} in {out['phase_s'][0]} s, "
              f"certainly invalid {out['certainly_invalid']}, distinct refusals {out['distinct_rejections']}, "
              f"parameters {params}, errors {out['errors']}, tracebacks in {tracebacks or 'none'}, logs {tmp}")
        for k in ("served_before", "served_after", "interleaved", "routes_before", "routes_after", "steps",
                  "fallback_after", "steps_after"):
            if k in out:
                print(f"  {k}: {out[k]}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
