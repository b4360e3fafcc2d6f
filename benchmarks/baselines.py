"""Baselines on the five drive / SOC cases: fuel of every strategy against the standard DP, forward
simulated (planners with perfect knowledge, controllers in the loop). Prints a Markdown table (the
README's) and writes JSON and a bar chart. Takes a few minutes (the standard DP dominates).

Usage: python benchmarks/baselines.py [--strategies dp,ltdp,ecms,aecms,cdcs] [--out reports/baselines]
"""
import argparse
import json
import sys
import time
from pathlib import Path

from ems_dp.app import Setup, compare
from ems_dp.config import PACKAGE_ROOT
from ems_dp.reporting.figures import fig_strategy_fuel
from ems_dp.solvers.strategies import LABELS, STRATEGIES, parse_strategies

CASES = (  # name, cycle ('' = the shipped Vail drive), duration (None = whole), SOC initial, final
    ("Vail 1903 s", "", 1903.0, 0.9, 0.3),
    ("Vail 5905 s", "", None, 0.9, 0.3),
    ("WLTC 3b", "data/cycles/wltc_class3b.csv", None, 0.9, 0.6),
    ("UDDS", "data/cycles/udds.csv", None, 0.6, 0.5),
    ("HWFET", "data/cycles/hwfet.csv", None, 0.9, 0.5),
)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--strategies", default=",".join(STRATEGIES))
    ap.add_argument("--out", default=str(PACKAGE_ROOT / "reports" / "baselines"))
    a = ap.parse_args()
    names = parse_strategies(a.strategies)
    setup = Setup.load()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, cases = {}, {}
    for title, cycle, duration, s0, s1 in CASES:
        t0 = time.perf_counter()
        print(f"{title}, SOC {s0} -> {s1} ...", file=sys.stderr, flush=True)
        drive = setup.drive(PACKAGE_ROOT / cycle if cycle else None, 0.0, duration)
        res = compare(setup, drive, s0, s1, names)
        rows[title] = {"soc": [s0, s1], **res.to_dict()["strategies"]}
        cases[title] = {LABELS[n]: (r.metrics["fuel_g"], r.fuel_corrected_kg * 1e3) for n, r in res.runs.items()}
        print(f"  {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    factor = setup.solver["strategies"]["soc_correction_factor"]
    print(f"fuel g (final SOC) | fuel at the target SOC vs standard DP, %  (equivalence factor {factor:g})\n")
    print("| drive, SOC | " + " | ".join(LABELS[n] for n in names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for title, r in rows.items():
        cells = []
        for n in names:
            s = r[n]
            vs = s["fuel_at_target_soc_vs_dp_pct"]
            cells.append(f"{s['fuel_g']:.1f} ({s['soc_final']:.3f})" + (f" {vs:+.2f} %" if vs is not None else ""))
        print(f"| {title}, {r['soc'][0]}→{r['soc'][1]} | " + " | ".join(cells) + " |")
    print("\ncompute per step, ms: " + ", ".join(
        f"{LABELS[n]} {max(r[n]['solve_s_per_step'] for r in rows.values()) * 1e3:.3f}" for n in names) + " (max)")
    (out / "baselines.json").write_text(json.dumps(rows, indent=1))
    info = fig_strategy_fuel(cases, out, "baselines.png")
    print(f"\n{out / 'baselines.json'}, {info['path']}")


if __name__ == "__main__":
    main()
