"""Chaos (issue 23.2, tests/ros_chaos.py) on a short drive: the planner, the route provider and the recorder
each killed with SIGKILL at a seeded random moment and restarted at once. The car drives the whole trip,
every step's record is in the bags (a set-point the bags hold, or the fallback), every bag reads (the
killed recorder's is repaired), every node ends cleanly, no traceback; the restarted planner plans from
the measured SOC. The whole drive with 10 kills per kind: benchmarks/chaos.py."""
import json
import random
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import VAIL

from ems_dp.ros.launch import ros_env

pytestmark = pytest.mark.ros
CHAOS = Path(__file__).parent / "ros_chaos.py"


def test_kills_lose_no_step(tmp_path, tables):
    r = subprocess.run([sys.executable, str(CHAOS), str(tmp_path), str(VAIL), "--start", "1000", "--duration", "400",
                        "--kills", "1", "--rate", "40", "--seed", "3", "--soc-target", "0.85",
                        "--namespace", f"chaos{random.randint(0, 99999)}"],
                       env=ros_env(random.randint(1, 101)), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    s = out["summary"]
    assert out["sim_exit"] == 0 and s["steps"] == 400, out
    assert sorted(k["kind"] for k in out["kills"]) == ["planner", "recorder", "route_provider"]
    # no node ended on its own (a restarted planner that fails its configure would otherwise go unseen)
    assert not out["died"], "\n".join(f"--- {d['name']} exited {d['rc']} at {d['t']} s\n{d['log']}"
                                       for d in out["died"])
    assert all(k["killed"] for k in out["kills"]), out["kills"]            # each kill hit a live process
    # every step has its record; it ran on a set-point the bags hold, or on the fallback
    assert out["steps_without_record"] == 0, out["first_missing"]
    assert out["fallback_steps_recorded"] == s["fallback_steps"] > 0        # the planner's gap is in them
    assert out["steps_on_setpoints_recorded"] + out["fallback_steps_recorded"] == 400
    # two bags (the first killed: readable up to its last closed chunk), each one read without error
    assert len(out["bags"]) == 2 and all("error" not in b for b in out["bags"]), out["bags"]
    assert not out["bags"][0]["closed"] and out["bags"][1]["closed"]
    # the last planner, route provider and recorder ended cleanly; the drive ended on planner set-points
    assert out["clean_exits"] and all(rc == 0 for rc in out["clean_exits"].values()), out["clean_exits"]
    logs = {p.stem: p.read_text(errors="replace") for p in (tmp_path / "logs").glob("*.log")}
    assert not [n for n, t in logs.items() if "Traceback" in t]
    # the restarted planner got the latched route and planned from the SOC measured at the step it took over
    from ems_dp.recording.replay import load_recording
    recs = [load_recording(tmp_path / b["bag"]) for b in out["bags"]]
    killed_at = next(k["t"] for k in out["kills"] if k["kind"] == "planner")
    # (the SOC each step started from: the powertrain states, which the bags hold for every step)
    soc_at = {int(m.step): float(m.soc) for r in recs for m in r.states}
    after = sorted((p for r in recs for p in r.plans if p.start_step > killed_at), key=lambda p: p.start_step)
    restarted = "\n".join(f"--- {n}\n{t[-2500:]}" for n, t in logs.items() if n.startswith("planner"))
    assert after, f"no plan after the planner's restart: {json.dumps(s)}\n{restarted}"
    # the drive ended on the restarted planner's set-points, at its target
    assert abs(s["soc_final"] - 0.85) < 0.01, f"{json.dumps(s)}\nfirst plan after the kill: {after[0].start_step}"
    assert s["unmet_traction_steps"] == 0
    # (to the float32 of BatteryState.percentage, which the planner measures the SOC by)
    assert after[0].soc_initial == pytest.approx(soc_at[after[0].start_step], abs=1e-6)
    # the killed recorder's bag (no footer, no metadata.yaml) is repaired into an indexed one
    from ems_dp.cli import main
    first = tmp_path / out["bags"][0]["bag"]
    assert main(["bag", "repair", str(first), "--json"]) == 0
    assert (first / "metadata.yaml").exists()
