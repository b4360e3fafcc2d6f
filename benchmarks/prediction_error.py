"""LT-DP under prediction error, in the closed loop (in process, deterministic), against the
perfect-knowledge standard DP and the strategies that need no prediction (A-ECMS, CD-CS).

The car drives the true drive; the planner gets a new prediction every --update-period steps (speed with
AR(1) noise that grows with the lead time, a grade bias, or a horizon shorter than the trip) and replans
from the measured SOC (on each new route, SOC drift and periodically, as the planner node does); between
two predictions the car executes the plan's set-points, made for the predicted demand. A-ECMS
and CD-CS decide from the true demand of the step and the measured SOC (what a vehicle knows), so their
figures do not change with the prediction. Prints a table and writes JSON and a figure.

Usage: python benchmarks/prediction_error.py [--duration 1903] [--seeds 3] [--out reports/prediction_error]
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
from ems_dp.closed_loop import run_controller, run_inprocess  # noqa: E402
from ems_dp.config import PACKAGE_ROOT  # noqa: E402
from ems_dp.planner_core import PlannerSettings  # noqa: E402
from ems_dp.power_demand import drive_demand  # noqa: E402
from ems_dp.prediction import PredictionError  # noqa: E402
from ems_dp.strategies import make_controller, soc_corrected_fuel  # noqa: E402

CASES = (  # label, PredictionError fields (update_period from the command line), seeded
    ("perfect", {}, False),
    ("speed noise 1 m/s", {"noise_std": 1.0}, True),
    ("speed noise 2 m/s", {"noise_std": 2.0}, True),
    ("speed noise 4 m/s", {"noise_std": 4.0}, True),
    # the same noise, but a new prediction (and replan) every step: the step driven now is always known
    ("speed noise 2 m/s, every step", {"noise_std": 2.0, "update_period": 1}, False),
    ("grade bias +1 %", {"grade_bias": 0.01}, False),
    ("grade bias -1 %", {"grade_bias": -0.01}, False),
    ("horizon 15 min", {"horizon": 900.0}, False),
    ("horizon 5 min", {"horizon": 300.0}, False),
)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycle", default=None, help="drive CSV (default the shipped Vail drive)")
    ap.add_argument("--duration", type=float, default=1903.0)
    ap.add_argument("--soc-initial", type=float, default=0.9)
    ap.add_argument("--soc-final", type=float, default=0.3)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--update-period", type=int, default=10,
                    help="steps between predictions (default 10, the route provider's)")
    ap.add_argument("--out", default=str(PACKAGE_ROOT / "reports" / "prediction_error"))
    a = ap.parse_args()
    setup = Setup.load()
    p = setup.params
    drive = setup.drive(a.cycle, 0.0, a.duration)
    s0, s1 = a.soc_initial, a.soc_final
    factor = setup.solver["strategies"]["soc_correction_factor"]
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    log(f"{drive.name} {drive.duration:g} s, SOC {s0} -> {s1}: standard DP with perfect knowledge ...")
    sd = setup.standard()
    plan = sd.solve(drive_demand(drive, p), s0, s1)
    from ems_dp.forward_model import simulate
    ref = simulate(p, drive, plan, s0)
    ref_fuel = soc_corrected_fuel(p, ref.fuel_total, ref.soc_final, s1, factor)

    def row(fuel_kg, soc):
        corr = soc_corrected_fuel(p, fuel_kg, soc, s1, factor)
        return {"fuel_g": fuel_kg * 1e3, "soc_final": soc, "fuel_at_target_soc_g": corr * 1e3,
                "vs_dp_pct": (corr - ref_fuel) / ref_fuel * 100.0}

    out = {"drive": drive.name, "duration_s": drive.duration, "soc": [s0, s1], "update_period": a.update_period,
           "soc_correction_factor": factor, "dp": row(ref.fuel_total, ref.soc_final), "ltdp": {}, "baselines": {}}
    for name in ("aecms", "cdcs"):
        sim, _, _ = run_controller(p, drive, make_controller(name, p, setup.solver), s0, s1)
        out["baselines"][name] = row(sim.fuel_total, sim.soc_final)
    lookup = setup.lookup()
    lookup.warm_up()
    settings = PlannerSettings(soc_target=s1)
    for label, fields, seeded in CASES:
        runs = []
        for seed in range(a.seeds if seeded else 1):
            t0 = time.perf_counter()
            err = PredictionError(**{"update_period": a.update_period, "seed": seed, **fields})
            r = run_inprocess(lookup, drive, s0, settings, prediction=err)
            runs.append({**row(r["fuel_g"] / 1e3, r["soc_final"]), "replans": r["replans"],
                         "replans_failed": len(r["replans_failed"]), "fallback_steps": r["fallback_steps"],
                         "speed_rms_error_mps": r.get("speed_rms_error_mps")})
            log(f"  LT-DP, {label}, seed {seed}: {runs[-1]['fuel_g']:.1f} g, SOC {r['soc_final']:.4f}, "
                f"{r['replans']} replans ({len(r['replans_failed'])} failed), {time.perf_counter() - t0:.1f} s")
        out["ltdp"][label] = runs
    path = Path(a.out)
    path.mkdir(parents=True, exist_ok=True)
    (path / "prediction_error.json").write_text(json.dumps(out, indent=1))
    print(f"{drive.name}, {drive.duration:g} s, SOC {s0} -> {s1}; fuel at the target SOC (equivalence factor "
          f"{factor:g}) vs the standard DP with perfect knowledge ({out['dp']['fuel_at_target_soc_g']:.1f} g)\n")
    print("| prediction | LT-DP fuel / g | vs DP / % | final SOC | replans (failed) |")
    print("|---|---|---|---|---|")
    for label, runs in out["ltdp"].items():
        f = [x["fuel_g"] for x in runs]
        v = [x["vs_dp_pct"] for x in runs]
        s = [x["soc_final"] for x in runs]

        def span(xs, fmt):
            return fmt.format(np.mean(xs)) + (f" ({fmt.format(min(xs))}..{fmt.format(max(xs))})" if len(xs) > 1
                                              else "")
        print(f"| {label} | {span(f, '{:.1f}')} | {span(v, '{:+.2f}')} | {span(s, '{:.4f}')} | "
              f"{int(np.mean([x['replans'] for x in runs]))} ({sum(x['replans_failed'] for x in runs)}) |")
    for name, label in (("aecms", "A-ECMS (no prediction)"), ("cdcs", "CD-CS (no prediction)")):
        b = out["baselines"][name]
        print(f"| {label} | {b['fuel_g']:.1f} | {b['vs_dp_pct']:+.2f} | {b['soc_final']:.4f} | - |")
    fig, ax = plt.subplots(figsize=(9, 4.2))
    labels = list(out["ltdp"])
    x = np.arange(len(labels))
    mean = [np.mean([r["vs_dp_pct"] for r in out["ltdp"][k]]) for k in labels]
    lo = [mean[i] - min(r["vs_dp_pct"] for r in out["ltdp"][k]) for i, k in enumerate(labels)]
    hi = [max(r["vs_dp_pct"] for r in out["ltdp"][k]) - mean[i] for i, k in enumerate(labels)]
    ax.bar(x, mean, 0.6, yerr=[lo, hi], capsize=3, color="black", label="LT-DP, replanning")
    for name, color in (("aecms", "tab:orange"), ("cdcs", "tab:green")):
        ax.axhline(out["baselines"][name]["vs_dp_pct"], color=color, ls="--",
                   label=f"{'A-ECMS' if name == 'aecms' else 'CD-CS'} (needs no prediction)")
    ax.set_xticks(x, labels, rotation=20, fontsize=8)
    ax.set_ylabel("fuel at the target SOC vs DP / %")
    ax.set_title(f"Prediction error, closed loop, {drive.name} {drive.duration:g} s", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path / "prediction_error.png", dpi=110)
    print(f"\n{path / 'prediction_error.json'}, {path / 'prediction_error.png'}")


if __name__ == "__main__":
    main()
