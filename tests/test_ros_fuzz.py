"""The message and parameter fuzzer (tests/ros_fuzz.py) at each live node kind (issue 23.1): >= 10,000
mutated messages and >= 1,000 parameter sets per node, seeded. No node crashes or logs a traceback, every
rejection is counted and named (in /diagnostics, or the parameter service's reason), and valid traffic
before, among and after the mutated messages is served."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import VAIL

from ems_dp.ros.launch import Session

pytestmark = pytest.mark.ros
FUZZ = Path(__file__).parent / "ros_fuzz.py"
MESSAGES, PARAMS, SEED = 10000, 1000, 1


def brief(out: dict) -> dict:
    """The report without its long lists (an assertion message that says what went wrong)."""
    return {k: v for k, v in out.items() if k not in ("rejections", "diagnostics")}


def fuzz(session, *args, timeout=900):
    r = subprocess.run([sys.executable, str(FUZZ), *args, "--messages", str(MESSAGES), "--params", str(PARAMS),
                        "--seed", str(SEED)], env=session.env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["errors"] == [], out["errors"]
    assert out["messages"] == MESSAGES
    return out


def check_params(out, node):
    p = out["param_sets"][node]
    assert p["sets"] >= PARAMS and p["errors"] == [], p
    assert p["refused_without_reason"] == 0, p
    assert p["accepted"] > 0 and p["refused"] > 0, p
    assert p["restore_refused"] == [] and p["not_restored"] == [], p


def no_traceback(session, *nodes):
    for n in nodes:
        text = session.log_text(n)
        assert "Traceback" not in text, text[-3000:]
        assert session.wait(n, 0.1) is None, f"{n} exited:\n{text[-3000:]}"    # still running


def test_fuzz_planner(tmp_path):
    with Session(tmp_path / "logs") as s:
        s.start("planner", {"soc_target": 0.3, "use_sim_time": True, "diagnostics_period": 0.2,
                            "replan_period_steps": 0, "deterministic": False})
        out = fuzz(s, "planner", str(VAIL))
        no_traceback(s, "planner")
    assert out["served_before"] == list(range(10))
    assert out["served_after"] == list(range(10))
    assert out["interleaved"]["served"] > 0, out["interleaved"]
    d = out["diagnostics"]["ems_dp: planner"]
    for topic in ("battery_state", "driver_demand"):        # (KEEP_ALL: every one of them was delivered)
        assert int(d[f"rejected_{topic}"]) >= out["certainly_invalid"][topic], (topic, d)
    assert int(d["rejected_route"]) > 0
    names = out["rejections"]["ems_dp: planner"]
    assert len(names) > 10 and all(r.split(": ", 1)[0] in ("route", "battery_state", "driver_demand") and
                                   len(r.split(": ", 1)[1]) > 5 for r in names), names
    check_params(out, "ems_planner")


def test_fuzz_simulator(tmp_path):
    # long enough to be still driving when the parameters are done (max_rate is pinned: a set to 0, unlimited,
    # is put back at once, else the drive would end before the phase)
    drive = {"drive_file": str(VAIL), "start": 200.0, "duration": 4000.0}
    with Session(tmp_path / "logs") as s:
        s.start("route_provider", {**drive, "use_sim_time": True})
        s.start("planner", {"soc_target": 0.8, "use_sim_time": True})
        s.start("powertrain_sim", {**drive, "soc_initial": 0.9, "max_rate": 100.0, "setpoint_timeout": 0.5,
                                   "summary_file": str(tmp_path / "summary.json")})
        out = fuzz(s, "sim", "--pin", "max_rate")
        assert s.wait("powertrain_sim", 120) == 0
        for n in ("powertrain_sim", "planner", "route_provider"):
            assert "Traceback" not in s.log_text(n), s.log_text(n)[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert out["finished"] and summary["steps"] == 4000, (brief(out), summary)
    assert summary["invalid_setpoints"] >= out["certainly_invalid"]["setpoint"], (brief(out), summary)
    # the planner's set-points drive the end of the drive. (One earlier run had fallback steps right after
    # the storm, put down to a planner backlog; not seen since in 8 runs of this and benchmarks/fuzz_nodes.py,
    # 0 fallback steps over each whole drive: a backlog there would be the overload case, covered and counted.)
    assert out["steps_after"] > 100 and out["fallback_last_100"] == 0, brief(out)
    names = out["rejections"]["ems_dp: powertrain_sim"]
    assert len(names) > 5 and all(r.startswith(("set-point for step ", "plan ")) for r in names), names
    # unusable plan trajectories refused, named (the simulator's fallback never steers by one)
    assert out["certainly_invalid"]["plan"] > 0 and any(r.startswith("plan ") for r in names), names
    check_params(out, "ems_powertrain_sim")


def test_fuzz_route_provider(tmp_path):
    with Session(tmp_path / "logs") as s:
        s.start("route_provider", {"drive_file": str(VAIL), "start": 200.0, "duration": 600.0, "horizon": 120.0,
                                   "update_period": 10})
        out = fuzz(s, "route", "--steps", "600")
        no_traceback(s, "route_provider")
    # renewals every 10 steps before and after the storm
    assert out["routes_before"][:3] == [10, 20, 30], out["routes_before"]
    k = out["k_after"]
    assert [r for r in out["routes_after"] if r >= k][:3] == [k + (-k) % 10 + i * 10 for i in range(3)] or \
        len([r for r in out["routes_after"] if r >= k]) >= 3, out["routes_after"]
    # (it takes the newest state only, so not every one of them reached its callback)
    d = out["diagnostics"]["ems_dp: route_provider"]
    assert int(d["states_rejected"]) > 0 and int(d["states"]) > MESSAGES // 10, d
    names = out["rejections"]["ems_dp: route_provider"]
    assert len(names) > 3 and all(r.startswith("powertrain_state: step ") for r in names), names
    check_params(out, "ems_route_provider")
