"""Overload (issue 23.3): the closed loop in real time at --rate steps/s, unloaded, with a busy loop per core
beside it, and with the loop's nodes above that load (nice -10, where the privilege allows); prints each
run's figures and the checks (exit status 1 if one fails).

    python benchmarks/overload.py [--rate 200] [--duration 2000] [--start 0]

A set-point that misses its step's slot (1 / rate s) is counted (`missing_setpoints`; `overruns`: steps the
simulator itself reached late) and the step runs on the fallback; the checks are that every miss is covered
so, and that the bag holds every message the simulator published, every set-point it received and every
step's record, with no message reported lost.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from ros_overload import run_overload  # noqa: E402

VAIL = ROOT / "data" / "cycles" / "vail_to_golden_i70.csv"


def can_raise_priority() -> bool:
    try:
        pid = os.fork()
        if pid == 0:
            try:
                os.nice(-10)
                os._exit(0)
            except OSError:
                os._exit(1)
        return os.waitpid(pid, 0)[1] == 0
    except OSError:
        return False


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--duration", type=float, default=2000.0)
    ap.add_argument("--start", type=float, default=0.0)
    ap.add_argument("--work", type=Path, default=None)
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="ems_overload_"))
    runs = [("unloaded", 0, 0), (f"{os.cpu_count()} busy loops", None, 0)]
    if can_raise_priority():
        runs.append((f"{os.cpu_count()} busy, loop nice -10", None, -10))
    print(f"{'run':26s} {'wall s':>6s} {'misses':>7s} {'overruns':>8s} {'late':>5s} {'fallback':>8s} "
          f"{'in bag / published':>19s} {'set-points bag/recv':>19s} {'lost':>4s} {'fuel g':>7s} {'SOC':>6s} "
          f"{'unmet':>5s}")
    ok = True
    for i, (name, busy, nice) in enumerate(runs):
        r = run_overload(work / f"run{i}", str(VAIL), rate=a.rate, start=a.start, duration=a.duration, busy=busy,
                         nice=nice)
        pub, bag = sum(r["published"].values()), sum(r["in_bag"].values())
        print(f"{name:26s} {r['wall_s']:6.1f} {r['deadline_misses']:7d} {r['overruns']:8d} "
              f"{r['late_setpoints']:5d} {r['fallback_steps']:8d} {f'{bag} / {pub}':>19s} "
              f"{str(r['setpoints_in_bag']) + ' / ' + str(r['setpoints_received']):>19s} {r['recorder_lost']:4d} "
              f"{r['fuel_g']:7.1f} {r['soc_final']:6.3f} {r['unmet_traction_steps']:5d}", flush=True)
        # (no invalid set-point comes from the planner: each fallback step is a miss, and in the bag)
        good = (r["fallback_steps"] == r["deadline_misses"] == r["fallback_recorded"] and bag == pub
                and r["invalid_setpoints"] == 0
                and r["setpoints_in_bag"] >= r["setpoints_received"] and r["steps_without_record"] == 0
                and r["recorder_lost"] == 0 and r["lost_detection"])
        if not good:
            print(f"FAIL {name}: {r}")
        ok &= good
    print(f"bags and logs: {work}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
