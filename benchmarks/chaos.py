"""Chaos over the whole drive (issue 23.2): tests/ros_chaos.py undisturbed and with the planner, the route
provider and the recorder each killed (SIGKILL) --kills times at seeded random moments and restarted;
prints both runs and the checks (exit status 1 if one fails).

    python benchmarks/chaos.py [--kills 10] [--rate 20] [--seed 1] [--duration 0] [--soc-target 0.3]

The checks (issue 23's): every step has its record in the bags (its powertrain state: what ran, on a set-point
or on the fallback; the SetPoint messages the bags hold are counted too), every bag readable, the final
SOC within 0.01 of the target, fuel within 1 % of the undisturbed run. Each run takes the drive's steps /
rate wall seconds and more (the 5905 s drive at 20 steps/s: ~5 min each).
"""
from __future__ import annotations

import argparse
import json
import random
import subprocess
import sys
import tempfile
from pathlib import Path

from ems_dp.ros.launch import ros_env

ROOT = Path(__file__).resolve().parents[1]
VAIL = ROOT / "data" / "cycles" / "vail_to_golden_i70.csv"
CHAOS = ROOT / "tests" / "ros_chaos.py"


def run(work: Path, kills: int, a) -> dict:
    env = ros_env(random.randint(1, 101))
    cmd = [sys.executable, str(CHAOS), str(work), a.drive, "--kills", str(kills), "--rate", str(a.rate),
           "--seed", str(a.seed), "--duration", str(a.duration), "--soc-initial", str(a.soc_initial),
           "--soc-target", str(a.soc_target), "--namespace", f"chaos{kills}"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if r.returncode != 0 or not r.stdout.strip():
        sys.exit(f"{CHAOS.name} failed ({r.returncode}): {r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", default=str(VAIL))
    ap.add_argument("--duration", type=float, default=0.0)
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--soc-initial", type=float, default=0.9)
    ap.add_argument("--soc-target", type=float, default=0.3)
    ap.add_argument("--work", type=Path, default=None, help="keep the bags and logs here")
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="ems_chaos_"))
    base = run(work / "undisturbed", 0, a)
    chaos = run(work / "chaos", a.kills, a)
    print(f"{'run':12s} {'fuel g':>8s} {'SOC end':>8s} {'fallback':>8s} {'unmet':>6s} {'v err max':>9s} "
          f"{'kills':>6s} {'bags':>5s} {'no record':>9s} {'wall s':>7s}")
    for name, r in (("undisturbed", base), ("chaos", chaos)):
        s = r["summary"]
        print(f"{name:12s} {s['fuel_g']:8.1f} {s['soc_final']:8.4f} {s['fallback_steps']:8d} "
              f"{s['unmet_traction_steps']:6d} {s['speed_max_error_mps']:9.3f} {len(r['kills']):6d} "
              f"{len(r['bags']):5d} {r['steps_without_record']:9d} {r['wall_s']:7.0f}")
    kinds = {}
    for k in chaos["kills"]:
        kinds[k["kind"]] = kinds.get(k["kind"], 0) + 1
    s, s0 = chaos["summary"], base["summary"]
    d_fuel = (s["fuel_g"] / s0["fuel_g"] - 1.0) * 100.0 if s0["fuel_g"] > 0 else 0.0
    checks = {
        f"kills per kind {kinds} >= {a.kills}": all(v >= a.kills for v in kinds.values()) and len(kinds) == 3,
        f"steps without a record (the state: what ran, on a set-point or the fallback): "
        f"{chaos['steps_without_record']}": chaos["steps_without_record"] == 0,
        f"fallback steps recorded = the simulator's ({s['fallback_steps']})":
            chaos["fallback_steps_recorded"] == s["fallback_steps"],
        "every bag readable": all("error" not in b for b in chaos["bags"]),
        f"final SOC {s['soc_final']:.4f} within 0.01 of {a.soc_target}": abs(s["soc_final"] - a.soc_target) <= 0.01,
        f"fuel {d_fuel:+.2f} % against the undisturbed run, within 1 %": abs(d_fuel) <= 1.0,
        "the simulator and every last node ended cleanly": chaos["sim_exit"] == 0
            and all(rc == 0 for rc in chaos["clean_exits"].values()),
        f"no node ended on its own {[(d['name'], d['rc'], d['t']) for d in chaos['died']]}": not chaos["died"],
    }
    for what, ok in checks.items():
        print(f"{'ok  ' if ok else 'FAIL'} {what}")
    on_sp = chaos["steps"] - chaos["fallback_steps_recorded"]
    print(f"     of the {on_sp} steps on set-points, the bags hold the SetPoint message of "
          f"{chaos['steps_on_setpoints_recorded']} (the rest: sent by a planner killed before a recorder matched "
          f"it; what ran is in the step's state)")
    print(f"bags and logs: {work}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
