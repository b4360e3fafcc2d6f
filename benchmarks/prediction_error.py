"""The prediction-error study: every strategy in the closed loop under the predictions a vehicle gets,
on the five shipped drive cases, against the perfect-knowledge standard DP.

Strategies (app.prediction_study): LT-DP deciding each step at the driver's demand against its plan
(the product), LT-DP executing its planned torques (the old execution, for the record), ECMS with its
factor bisected on each prediction, A-ECMS and CD-CS (no prediction). Predictions: perfect; AR(1)
speed noise 1 / 2 / 4 m/s (--seeds seeds); navigation-grade road segments of 200 m and 1 km at their
mean speed; a speed-limit-like profile; a speed bias of +-15 %; a grade bias of +-1 %; horizons of 5
and 15 min; a new prediction every --update-period steps. Fuel with only a shortfall below the target
charged. Prints the README's tables and writes JSON and a figure. Takes about two hours on this 2-core
machine (run one drive with --cases).

Usage: python benchmarks/prediction_error.py [--cases vail,vail5905,wltc,udds,hwfet] [--seeds 3]
       [--strategies ltdp,ltdp-plan,ecms,aecms,cdcs] [--out reports/prediction_error]
       python benchmarks/prediction_error.py --merge A/prediction_error.json B/prediction_error.json
"""
import argparse
import json
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ems_dp.app import Setup  # noqa: E402
from ems_dp.app.prediction_study import STUDY_STRATEGIES, optimum, parse_prediction, run_prediction_case  # noqa: E402
from ems_dp.config import PACKAGE_ROOT  # noqa: E402

CASES = {  # name -> (title, cycle ('' = the shipped Vail drive), duration (None = whole), SOC initial, final)
    "vail": ("Vail 1903 s", "", 1903.0, 0.9, 0.3),
    "vail5905": ("Vail 5905 s", "", None, 0.9, 0.3),
    "wltc": ("WLTC 3b", "data/cycles/wltc_class3b.csv", None, 0.9, 0.6),
    "udds": ("UDDS", "data/cycles/udds.csv", None, 0.6, 0.5),
    "hwfet": ("HWFET", "data/cycles/hwfet.csv", None, 0.9, 0.5),
}
ROWS = ("perfect", "noise:1", "noise:2", "noise:4", "nav:200", "nav:1000", "limit:500", "speed-bias:+0.15",
        "speed-bias:-0.15", "grade-bias:+0.01", "grade-bias:-0.01", "horizon:300", "horizon:900")
SEEDED = ("noise:1", "noise:2", "noise:4")
# ECMS re-bisects its factor over the whole remaining trip at every prediction: on the 2 h drive that is
# ~1 h per run, so there it runs on these rows only
ECMS_LONG_ROWS = ("perfect", "nav:200")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--rows", default=",".join(ROWS))
    ap.add_argument("--strategies", default=",".join(STUDY_STRATEGIES))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--update-period", type=int, default=10)
    ap.add_argument("--out", default=str(PACKAGE_ROOT / "reports" / "prediction_error"))
    ap.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                    help="only print the tables and draw the figure of these results (e.g. two runs of --cases "
                         "side by side on two cores), into --out")
    a = ap.parse_args()
    if a.merge:
        parts = [json.loads(Path(f).read_text()) for f in a.merge]
        out = {"update_period": parts[0]["update_period"],
               "cases": {k: v for d in parts for k, v in d["cases"].items()}}
        path = Path(a.out)
        path.mkdir(parents=True, exist_ok=True)
        (path / "prediction_error.json").write_text(json.dumps(out, indent=1))
        print_tables(out, tuple(a.strategies.split(",")))
        figure(out, path / "prediction_error.png")
        return
    setup = Setup.load()
    lookup = setup.lookup()
    lookup.warm_up()
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    strategies = tuple(a.strategies.split(","))
    out = {"update_period": a.update_period, "cases": {}}
    path = Path(a.out)
    path.mkdir(parents=True, exist_ok=True)
    for case in a.cases.split(","):
        title, cycle, duration, s0, s1 = CASES[case]
        drive = setup.drive(PACKAGE_ROOT / cycle if cycle else None, 0.0, duration)
        t0 = time.perf_counter()
        ref = optimum(setup, drive, s0, s1)
        log(f"{title}: standard DP {ref[0] * 1e3:.1f} g in {time.perf_counter() - t0:.0f} s")
        rows = {}
        controllers = None
        for row in a.rows.split(","):
            runs = []
            for seed in range(a.seeds if row in SEEDED else 1):
                names = [s for s in strategies if s not in ("aecms", "cdcs")
                         and not (s == "ecms" and case == "vail5905" and row not in ECMS_LONG_ROWS)
                         and not (s in ("ecms", "ltdp-plan") and seed > 0)]
                if controllers is None:       # they need no prediction: once per case
                    names += [s for s in strategies if s in ("aecms", "cdcs")]
                t1 = time.perf_counter()
                res = run_prediction_case(setup, drive, s0, s1, parse_prediction(row, a.update_period, seed), names,
                                          reference=ref, lookup=lookup)
                if controllers is None:
                    controllers = {k: v.to_dict() for k, v in res.runs.items() if k in ("aecms", "cdcs")}
                runs.append({k: v.to_dict() for k, v in res.runs.items() if k not in ("aecms", "cdcs")})
                log(f"  {row} seed {seed}: " + ", ".join(f"{k} {v.vs_optimum_pct:+.2f} %" for k, v in res.runs.items())
                    + f" ({time.perf_counter() - t1:.0f} s)")
            rows[row] = runs
        out["cases"][case] = {"title": title, "soc": [s0, s1], "optimum_g": ref[0] * 1e3, "rows": rows,
                              "controllers": controllers}
        (path / "prediction_error.json").write_text(json.dumps(out, indent=1))
    print_tables(out, strategies)
    figure(out, path / "prediction_error.png")
    print(f"\n{path / 'prediction_error.json'}, {path / 'prediction_error.png'}")


def _mean(runs, strategy, key):
    xs = [r[strategy][key] for r in runs if strategy in r]
    return float(np.mean(xs)) if xs else float("nan")


def print_tables(out, strategies):
    cases = out["cases"]
    print(f"Fuel with a shortfall below the target charged, closed loop, vs the perfect-knowledge standard DP "
          f"(%; a new prediction every {out['update_period']} steps; AR(1) rows: mean of the seeds; "
          f"* = the car fell behind its driver, no result)\n")
    for s in [s for s in strategies if s not in ("aecms", "cdcs")]:
        print(f"{STUDY_STRATEGIES[s]}:\n")
        print("| prediction | " + " | ".join(c["title"] for c in cases.values()) + " |")
        print("|---" * (len(cases) + 1) + "|")
        rows = next(iter(cases.values()))["rows"]
        for row in rows:
            cells = []
            for c in cases.values():
                runs = c["rows"].get(row, [])
                v = _mean(runs, s, "vs_optimum_pct")
                behind = any(r[s]["fell_behind"] for r in runs if s in r)
                cells.append("-" if v != v else f"{v:+.2f}{'*' if behind else ''}")
            print(f"| {row} | " + " | ".join(cells) + " |")
        print()
    print("| no prediction | " + " | ".join(c["title"] for c in cases.values()) + " |")
    print("|---" * (len(cases) + 1) + "|")
    for s in ("aecms", "cdcs"):
        if s in strategies:
            print(f"| {STUDY_STRATEGIES[s]} | " + " | ".join(
                f"{c['controllers'][s]['vs_optimum_pct']:+.2f}" for c in cases.values()) + " |")
    print("\nLT-DP (at the demand): final SOC, engine starts, gear shifts, unmet-traction steps, largest speed "
          "error, failed replans, decision p99 (ms), per case over all predictions:")
    for c in cases.values():
        runs = [r["ltdp"] for rs in c["rows"].values() for r in rs if "ltdp" in r]
        if not runs:
            continue
        socs = [r["soc_final"] for r in runs]
        print(f"  {c['title']}: SOC {min(socs):.4f}..{max(socs):.4f} (target {c['soc'][1]}), starts "
              f"{min(r['engine_starts'] for r in runs)}..{max(r['engine_starts'] for r in runs)}, shifts "
              f"{min(r['gear_shifts'] for r in runs)}..{max(r['gear_shifts'] for r in runs)}, unmet "
              f"{max(r['unmet_traction_steps'] for r in runs)}, speed error max "
              f"{max(r['speed_max_error_mps'] for r in runs):.2f} m/s, failed replans "
              f"{sum(r['replans_failed'] for r in runs)}, decision p99 max "
              f"{max(r['decision_p99_ms'] for r in runs):.3f}")


def figure(out, file):
    cases = out["cases"]
    rows = list(next(iter(cases.values()))["rows"])
    fig, axes = plt.subplots(1, len(cases), figsize=(3.2 * len(cases), 4.4), sharey=False, squeeze=False)
    colors = {"ltdp": "black", "ltdp-plan": "0.7", "ecms": "tab:blue"}
    for ax, c in zip(axes[0], cases.values()):
        y = np.arange(len(rows))
        for j, s in enumerate(colors):
            vals = [_mean(c["rows"][r], s, "vs_optimum_pct") for r in rows]
            ax.barh(y + (j - 1) * 0.27, np.clip(vals, -5, 30), 0.27, color=colors[s], label=STUDY_STRATEGIES[s])
        for s, col in (("aecms", "tab:orange"), ("cdcs", "tab:green")):
            if c["controllers"] and s in c["controllers"]:
                ax.axvline(c["controllers"][s]["vs_optimum_pct"], color=col, ls="--", label=STUDY_STRATEGIES[s])
        ax.set_yticks(y, rows, fontsize=7)
        ax.invert_yaxis()
        ax.set_xlim(-2, 30)
        ax.set_title(c["title"], fontsize=9)
        ax.set_xlabel("fuel vs optimum / % (clipped at 30)", fontsize=7)
    axes[0][0].legend(fontsize=6, loc="lower right")
    fig.tight_layout()
    fig.savefig(file, dpi=110)


if __name__ == "__main__":
    main()
