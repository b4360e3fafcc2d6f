"""Job: the report of a batch (`ems-dp report --batch DIR`): fuel per strategy across the drives, fuel
against battery size per strategy, and the cases where LT-DP is furthest from standard DP.

Fuel is compared with a final SOC short of the target charged (`fuel_g_shortfall_charged`,
strategies.shortfall_charged_fuel), per km so that windows of different length weigh alike; "vs DP" is
against the dp row of the same window, SOC pair and variant (metrics.vs_optimum_pct). Each figure's entry
in the result holds the numbers it drew (the tests check them).
"""
from __future__ import annotations

import html
import math
import statistics
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ems_dp.app.batch import STATUS_OK, read_rows, summarize_rows, vs_dp_pct  # noqa: E402
from ems_dp.errors import EmsDpError  # noqa: E402
from ems_dp.solvers.strategies import LABELS, STRATEGIES  # noqa: E402

DPI = 110
WORST = 10      # cases listed where LT-DP is furthest from DP


@dataclass(frozen=True)
class BatchReportResult:
    index: Path
    figures: dict        # name -> {"path": str, ...the numbers drawn}
    worst: list          # the rows where LT-DP is furthest from DP, with "vs_dp_pct"
    summary: dict

    def to_dict(self) -> dict:
        return {"index": str(self.index), "figures": self.figures, "worst": self.worst, "summary": self.summary}


def _g_per_km(r: dict) -> float:
    return r["fuel_g_shortfall_charged"] / r["distance_km"] if r["distance_km"] > 0 else math.nan


def _order(rows) -> list:
    present = {r["strategy"] for r in rows}
    return [s for s in STRATEGIES if s in present]


def _fuel_by_strategy(rows, rel, path: Path) -> dict:
    ok = [r for r in rows if r["status"] == STATUS_OK]
    names = _order(ok)
    per_km = {s: [_g_per_km(r) for r in ok if r["strategy"] == s] for s in names}
    vs = {s: [rel[r["case_id"]] for r in ok if r["strategy"] == s and r["case_id"] in rel] for s in names}
    two = any(vs[s] for s in names if s != "dp")
    fig, axes = plt.subplots(1, 2 if two else 1, figsize=(11 if two else 6, 4.2), squeeze=False)
    ax = axes[0, 0]
    ax.boxplot([per_km[s] for s in names], tick_labels=[LABELS[s] for s in names])
    ax.set_ylabel("fuel (SOC shortfall charged) / g/km")
    ax.set_title(f"fuel per strategy ({len(ok)} cases)")
    ax.grid(alpha=0.3)
    if two:
        others = [s for s in names if s != "dp" and vs[s]]
        ax = axes[0, 1]
        ax.boxplot([vs[s] for s in others], tick_labels=[LABELS[s] for s in others])
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel("fuel vs standard DP / %")
        ax.set_title("against the optimum, same window / SOCs / variant")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return {"path": str(path),
            "median_g_per_km": {s: statistics.median(v) for s, v in per_km.items() if v},
            "median_vs_dp_pct": {s: statistics.median(v) for s, v in vs.items() if v and s != "dp"},
            "cases": {s: len(v) for s, v in per_km.items()}}


def _fuel_vs_battery(rows, path: Path) -> dict:
    ok = [r for r in rows if r["status"] == STATUS_OK]
    sizes = sorted({r["battery_kwh"] for r in ok})
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    drawn = {}
    for s in _order(ok):
        xs, ys, es = [], [], []
        for b in sizes:
            v = [_g_per_km(r) for r in ok if r["strategy"] == s and r["battery_kwh"] == b]
            if v:
                xs.append(b)
                ys.append(statistics.fmean(v))
                es.append(statistics.stdev(v) / math.sqrt(len(v)) if len(v) > 1 else 0.0)
        if xs:
            ax.errorbar(xs, ys, yerr=es, marker="o", capsize=3, label=LABELS[s])
            drawn[s] = dict(zip((f"{x:g}" for x in xs), ys))
    ax.set_xlabel("battery capacity / kWh")
    ax.set_ylabel("mean fuel (SOC shortfall charged) / g/km, ± s.e.")
    ax.set_title("fuel against battery size")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return {"path": str(path), "mean_g_per_km": drawn}


def _worst(rows, rel, path: Path):
    lt = [dict(r, vs_dp_pct=rel[r["case_id"]]) for r in rows if r["strategy"] == "ltdp" and r["case_id"] in rel]
    lt.sort(key=lambda r: -abs(r["vs_dp_pct"]))
    worst = lt[:WORST]
    if not worst:
        return None, []
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(worst) + 1.5))
    labels = [f"{r['drive']} @{r['window_start_s']:g} s, SOC {r['soc_initial']:g}->{r['soc_final_target']:g}, "
              f"{r['variant']}" for r in worst]
    ax.barh(range(len(worst)), [r["vs_dp_pct"] for r in worst], color="tab:orange")
    ax.set_yticks(range(len(worst)), labels, fontsize=8)
    ax.invert_yaxis()
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("LT-DP fuel vs standard DP / %")
    ax.set_title(f"the {len(worst)} cases where LT-DP is furthest from DP (of {len(lt)})")
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return {"path": str(path), "vs_dp_pct": [r["vs_dp_pct"] for r in worst], "of": len(lt)}, worst


def make_batch_report(batch_dir, out_dir=None) -> BatchReportResult:
    """Figures and an HTML page of the batch under batch_dir (default out_dir: batch_dir/report)."""
    rows = read_rows(batch_dir)
    if not any(r["status"] == STATUS_OK for r in rows):
        raise EmsDpError(f"{batch_dir}: no successful case to report")
    out = Path(out_dir) if out_dir else Path(batch_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    rel = vs_dp_pct(rows)
    figs = {"fuel_by_strategy": _fuel_by_strategy(rows, rel, out / "fuel_by_strategy.png"),
            "fuel_vs_battery": _fuel_vs_battery(rows, out / "fuel_vs_battery.png")}
    w_fig, worst = _worst(rows, rel, out / "ltdp_vs_dp_worst.png")
    if w_fig:
        figs["ltdp_vs_dp_worst"] = w_fig
    summary = summarize_rows(rows)
    index = out / "index.html"
    index.write_text(_html(batch_dir, rows, summary, figs, worst))
    return BatchReportResult(index=index, figures=figs, worst=worst, summary=summary)


def _html(batch_dir, rows, summary, figs, worst) -> str:
    e = html.escape
    failed = [r for r in rows if r["status"] != STATUS_OK]
    parts = [f"<html><head><meta charset='utf-8'><title>ems_dp batch {e(str(batch_dir))}</title></head><body>",
             f"<h1>Batch {e(str(batch_dir))}</h1><p>{len(rows)} cases, {len(failed)} failed.</p>",
             "<table border=1 cellpadding=3><tr><th>strategy</th><th>ok</th><th>failed</th>"
             "<th>fuel l/100km (mean)</th><th>vs DP % (mean)</th><th>vs DP % (max)</th><th>solve s (median)</th></tr>"]
    for s, v in summary.items():
        parts.append(f"<tr><td>{e(LABELS.get(s, s))}</td><td>{v['ok']}</td><td>{v['failed']}</td>"
                     f"<td>{v['fuel_l_per_100km_mean']:.3f}</td><td>{v['vs_dp_pct_mean']:.3f}</td>"
                     f"<td>{v['vs_dp_pct_max']:.3f}</td><td>{v['solve_s_median']:.4f}</td></tr>")
    parts.append("</table>")
    for name, f in figs.items():
        parts.append(f"<h2>{e(name.replace('_', ' '))}</h2><img src='{e(Path(f['path']).name)}'>")
    if worst:
        parts.append("<h2>LT-DP furthest from DP</h2><table border=1 cellpadding=3><tr><th>drive</th>"
                     "<th>window start s</th><th>window s</th><th>SOC</th><th>variant</th><th>vs DP %</th>"
                     "<th>case</th></tr>")
        for r in worst:
            parts.append(f"<tr><td>{e(r['drive'])}</td><td>{r['window_start_s']:g}</td><td>{r['window_s']:g}</td>"
                         f"<td>{r['soc_initial']:g} -> {r['soc_final_target']:g}</td><td>{e(r['variant'])}</td>"
                         f"<td>{r['vs_dp_pct']:+.4f}</td><td>{e(r['case_id'])}</td></tr>")
        parts.append("</table>")
    if failed:
        parts.append("<h2>Failed cases</h2><ul>")
        parts += [f"<li>{e(r['drive'])} @{r['window_start_s']:g} s {e(r['variant'])} {e(r['strategy'])}: "
                  f"{e(r['error'])}</li>" for r in failed[:50]]
        parts.append("</ul>")
    parts.append("</body></html>")
    return "\n".join(parts)
