"""`ems-dp report`: a self-contained HTML page with PNG figures of a drive, its plans and a closed loop.

Figures (paper figure in brackets): the drive (speed, elevation over time and distance); SOC of standard
DP, LT-DP, the other strategies compared and the closed loop with the target [Fig. 9]; fuel per
strategy; engine and motor torque and gear of both solvers and their differences [Fig. 5-7]; engine
points on the BSFC map and motor points on the efficiency map; for a recorded closed loop, replans over
the drive, solve time per replan and fallback steps. The calculation-time and consumption tables
[Tables III, IV] are HTML tables. Each figure function returns the data ranges it drew, which the tests
check against the data.
"""
from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ems_dp.vehicle.params import MODE_HYBRID, Params  # noqa: E402

DPI = 110


@dataclass
class Series:
    """One solver's or the loop's trajectory over the drive (step boundaries / steps)."""

    label: str
    time: np.ndarray          # s, boundaries (n+1)
    soc: np.ndarray           # -, boundaries
    t_ice: np.ndarray | None = None   # N m per step
    t_em: np.ndarray | None = None
    gear: np.ndarray | None = None
    mode: np.ndarray | None = None
    engine_speed: np.ndarray | None = None   # rad/s per step (forward simulation)


@dataclass
class ReportData:
    drive_name: str
    time: np.ndarray          # s
    speed: np.ndarray         # m/s
    elevation: np.ndarray     # m
    distance: np.ndarray      # m
    soc_target: float
    series: list = field(default_factory=list)
    table3: dict | None = None    # {"dp": s, "ltdp": s, "speedup": x}
    table4: dict | None = None    # {"rows": [(label, std, lt, err)]}
    loop: dict | None = None      # closed-loop extras: plans, solve times, fallback steps, summary rows
    #                               (label, value, unit; replay.summary_rows)
    strategies: dict | None = None    # {drive name: {strategy label: (fuel g, fuel g at the target SOC)}}
    vehicle: str = ""             # the vehicle configuration and physics it shows (config.describe_physics)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _ranges(ax) -> dict:
    """An axes' limits, labels and what each line draws (label, points, first / last / least / largest y,
    first / last x), for figures.json: what a reader or a test can check against the data."""
    def line(ln) -> dict:
        x = np.asarray(ln.get_xdata(), float)
        y = np.asarray(ln.get_ydata(), float)
        ok = np.isfinite(y)
        yy = y[ok] if ok.any() else np.array([np.nan])
        return {"label": str(ln.get_label()), "n": int(y.size), "x": [float(x[0]), float(x[-1])] if x.size else [],
                "y": [float(yy[0]), float(yy[-1]), float(yy.min()), float(yy.max())]}
    return {"xlim": [float(v) for v in ax.get_xlim()], "ylim": [float(v) for v in ax.get_ylim()],
            "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(), "lines": len(ax.lines),
            "data": [line(ln) for ln in ax.lines]}


def fig_drive(d: ReportData, out: Path) -> dict:
    fig, axes = plt.subplots(2, 2, figsize=(11, 5.5))
    (a, b), (c, e) = axes
    a.plot(d.time, d.speed * 3.6, lw=0.8)
    a.set_xlabel("time / s")
    a.set_ylabel("speed / km/h")
    b.plot(d.time, d.elevation, lw=0.8, color="tab:brown")
    b.set_xlabel("time / s")
    b.set_ylabel("elevation / m")
    c.plot(d.distance / 1e3, d.speed * 3.6, lw=0.8)
    c.set_xlabel("distance / km")
    c.set_ylabel("speed / km/h")
    e.plot(d.distance / 1e3, d.elevation, lw=0.8, color="tab:brown")
    e.set_xlabel("distance / km")
    e.set_ylabel("elevation / m")
    fig.suptitle(f"Drive {d.drive_name}: {d.time[-1]:.0f} s, {d.distance[-1] / 1e3:.1f} km")
    info = {"speed_time": _ranges(a), "elevation_time": _ranges(b), "speed_distance": _ranges(c),
            "elevation_distance": _ranges(e)}
    info["path"] = str(_save(fig, out / "drive.png"))
    return info


def fig_soc(d: ReportData, out: Path) -> dict:
    fig, ax = plt.subplots(figsize=(11, 4))
    styles = {"standard DP": dict(color="tab:cyan", lw=2.2), "LT-DP": dict(color="black", lw=1.0),
              "closed loop": dict(color="tab:red", lw=1.0, ls="--"), "ECMS": dict(color="tab:blue", lw=1.0, ls="-."),
              "A-ECMS": dict(color="tab:orange", lw=1.0), "CD-CS": dict(color="tab:green", lw=1.0)}
    for s in d.series:
        ax.plot(s.time, s.soc, label=s.label, **styles.get(s.label, {}))
    ax.axhline(d.soc_target, color="grey", lw=0.8, ls=":", label=f"target {d.soc_target:g}")
    ax.set_xlabel("time / s")
    ax.set_ylabel("SOC / -")
    ax.legend(loc="upper right")
    ax.set_title("State of charge (paper Fig. 9)")
    info = _ranges(ax)
    info["path"] = str(_save(fig, out / "soc.png"))
    return info


def fig_torques(d: ReportData, out: Path) -> dict | None:
    solv = {s.label: s for s in d.series if s.t_ice is not None}
    if not solv:
        return None
    std, lt = solv.get("standard DP"), solv.get("LT-DP")
    rows = 4 if (std is not None and lt is not None) else 3
    fig, axes = plt.subplots(rows, 1, figsize=(11, 2.3 * rows), sharex=True)
    t = next(iter(solv.values())).time[:-1]
    for s in solv.values():
        axes[0].plot(t, s.t_ice, lw=0.7, label=s.label)
        axes[1].plot(t, s.t_em, lw=0.7, label=s.label)
        axes[2].step(t, s.gear, lw=0.7, where="post", label=s.label)
    axes[0].set_ylabel("T_ice / N m")
    axes[1].set_ylabel("T_em / N m")
    axes[2].set_ylabel("gear")
    axes[0].legend(loc="upper right")
    axes[0].set_title("Engine and motor torque, gear (paper Fig. 5-7)")
    info = {"t_ice": _ranges(axes[0]), "t_em": _ranges(axes[1]), "gear": _ranges(axes[2])}
    if rows == 4:
        ax = axes[3]
        ax.plot(t, lt.t_ice - std.t_ice, lw=0.7, label="ΔT_ice")
        ax.plot(t, lt.t_em - std.t_em, lw=0.7, label="ΔT_em")
        ax.plot(t, (lt.t_ice + lt.t_em) - (std.t_ice + std.t_em), lw=0.9, color="black", label="ΔT_request")
        ax.set_ylabel("LT-DP − std / N m")
        ax.legend(loc="upper right", ncol=3)
        info["difference"] = _ranges(ax)
    axes[-1].set_xlabel("time / s")
    info["path"] = str(_save(fig, out / "torques.png"))
    return info


def fig_operating_points(d: ReportData, p: Params, out: Path) -> dict | None:
    solv = [s for s in d.series if s.engine_speed is not None and s.t_ice is not None]
    if not solv:
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.8))
    # engine BSFC map (g/kWh) on the map grid, up to full load
    W, T = np.meshgrid(p.eng_w, p.eng_t, indexing="ij")
    power = W * T
    with np.errstate(divide="ignore", invalid="ignore"):
        bsfc = np.where(power > 1e3, p.eng_f / power * 3.6e9, np.nan)
    tmax = np.minimum.reduce([p.eng_curve, np.full_like(p.eng_curve, p.eng_tmax), p.eng_pmax / p.eng_w])
    bsfc = np.where(T <= tmax[:, None] + 1e-9, bsfc, np.nan)
    levels = [225, 230, 235, 240, 250, 260, 280, 300, 350, 400, 500, 700]
    cf = a.contourf(W * 30 / np.pi, T, bsfc, levels=levels, cmap="viridis_r", alpha=0.35, extend="both")
    cs = a.contour(W * 30 / np.pi, T, bsfc, levels=levels, colors="k", linewidths=0.4)
    a.clabel(cs, fontsize=7, fmt="%d")
    fig.colorbar(cf, ax=a, label="BSFC / g/kWh")
    a.plot(p.eng_w * 30 / np.pi, tmax, color="black", lw=1.2, label="full load")
    for s, mk in zip(solv, ("o", "x", "+")):
        on = (s.mode == MODE_HYBRID) & (s.t_ice > 0)
        a.scatter(s.engine_speed[on] * 30 / np.pi, s.t_ice[on], s=6, marker=mk, alpha=0.5, label=s.label)
    a.set_xlabel("engine speed / rpm")
    a.set_ylabel("engine torque / N m")
    a.set_title("Engine points on BSFC / g/kWh")
    a.legend(loc="lower right", fontsize=8)
    # motor efficiency from the loss map (motoring)
    Wm, Tm = np.meshgrid(p.mot_w, p.mot_t, indexing="ij")
    pm = Wm * Tm
    with np.errstate(divide="ignore", invalid="ignore"):
        eff = np.where(pm > 500, pm / (pm + p.mot_loss), np.nan)
    cs2 = b.contour(Wm * 30 / np.pi, Tm, eff, levels=[0.6, 0.7, 0.75, 0.8, 0.85, 0.88, 0.9], cmap="plasma",
                    linewidths=0.8)
    b.clabel(cs2, fontsize=7, fmt="%.2f")
    tm = np.minimum.reduce([p.mot_curve, np.full_like(p.mot_curve, p.mot_tmax),
                            np.where(p.mot_w > 0, p.mot_pmax / np.maximum(p.mot_w, 1e-9), np.inf)])
    b.plot(p.mot_w * 30 / np.pi, tm, color="black", lw=1.2, label="torque limit")
    b.plot(p.mot_w * 30 / np.pi, -tm, color="black", lw=1.2)
    for s, mk in zip(solv, ("o", "x", "+")):
        mv = s.gear > 0
        b.scatter(s.engine_speed[mv] * 30 / np.pi, s.t_em[mv], s=6, marker=mk, alpha=0.5, label=s.label)
    b.set_xlabel("motor speed / rpm")
    b.set_ylabel("motor torque / N m")
    b.set_title("Motor points on efficiency (|T|, losses symmetric)")
    b.legend(loc="lower right", fontsize=8)
    info = {"engine": _ranges(a), "motor": _ranges(b)}
    info["path"] = str(_save(fig, out / "operating_points.png"))
    return info


def fig_loop(d: ReportData, out: Path) -> dict | None:
    L = d.loop
    if not L:
        return None
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(11, 6.5), sharex=True)
    a.step(L["plan_time"], L["plan_id"], where="post", color="tab:blue")
    for t, tr in zip(L["plan_time"], L["plan_trigger"]):
        if tr != "periodic":
            a.annotate(tr, (t, 0), fontsize=7, rotation=90, va="bottom")
    a.set_ylabel("plan id")
    a.set_title("Closed loop: replans, solve time, fallback steps")
    b.plot(L["plan_time"], np.asarray(L["solve_ms"]), "o-", ms=3)
    b.set_ylabel("solve time / ms")
    fb = np.asarray(L["fallback"], bool)
    c.plot(L["state_time"], L["speed"] * 3.6, lw=0.7, color="grey", label="speed")
    c.scatter(np.asarray(L["state_time"])[fb], (L["speed"] * 3.6)[fb], s=8, color="red",
              label=f"fallback rule ({int(fb.sum())} steps)")
    c.set_ylabel("speed / km/h")
    c.set_xlabel("drive time / s")
    c.legend(loc="upper right")
    info = {"plans": _ranges(a), "solve": _ranges(b), "fallback": _ranges(c), "fallback_steps": int(fb.sum())}
    info["path"] = str(_save(fig, out / "closed_loop.png"))
    return info


def fig_strategy_fuel(cases: dict, out: Path, name: str = "strategies.png") -> dict | None:
    """Per drive, each strategy's fuel relative to the first strategy's (the standard DP where it ran), in
    percent: bars at the target SOC (corrected), dots as driven (raw). cases: {drive name: {strategy
    label: (fuel g, fuel g at the target SOC)}}, in the order to draw."""
    if not cases:
        return None
    labels = list(dict.fromkeys(s for c in cases.values() for s in c))
    fig, ax = plt.subplots(figsize=(max(7, 1.9 * len(cases) + 3), 4.2))
    width = 0.8 / len(labels)
    colors = plt.cm.tab10(np.arange(len(labels)))
    for j, lab in enumerate(labels):
        x = np.arange(len(cases)) + (j - (len(labels) - 1) / 2) * width
        corr, raw = [], []
        for c in cases.values():
            ref = next(iter(c.values()))[1]
            f, fc = c.get(lab, (np.nan, np.nan))
            corr.append((fc - ref) / ref * 100.0)
            raw.append((f - ref) / ref * 100.0)
        ax.bar(x, corr, width * 0.92, color=colors[j], label=lab)
        ax.plot(x, raw, "o", ms=4, mfc="white", mec="black", label="as driven (other final SOC)" if j == 0 else None)
    ax.axhline(0.0, color="black", lw=0.6)
    ax.set_xticks(np.arange(len(cases)), list(cases), fontsize=8)
    ref_name = labels[0]
    ax.set_ylabel(f"fuel vs {ref_name} / %")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title(f"Fuel per strategy at the target SOC, relative to {ref_name} (forward model)", fontsize=10)
    fig.tight_layout()
    info = _ranges(ax)
    info["path"] = str(_save(fig, out / name))
    return info


def _table(headers, rows) -> str:
    h = "".join(f"<th>{html.escape(str(x))}</th>" for x in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def write_report(d: ReportData, params: Params, out_dir) -> dict:
    """Write index.html and the PNGs into out_dir; returns what each figure drew (for checks)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {"drive": fig_drive(d, out), "soc": fig_soc(d, out), "torques": fig_torques(d, out),
            "operating_points": fig_operating_points(d, params, out), "closed_loop": fig_loop(d, out),
            "strategies": fig_strategy_fuel(d.strategies, out) if d.strategies else None}
    figs = {k: v for k, v in figs.items() if v}
    parts = [f"<h1>ems_dp report: {html.escape(d.drive_name)}</h1>",
             f"<p>{d.time[-1]:.0f} s, {d.distance[-1] / 1e3:.2f} km, final-SOC target {d.soc_target:g}.</p>"]
    if d.vehicle:
        parts.append(f"<p>Vehicle: {html.escape(d.vehicle)}.</p>")
    if d.table3:
        t = d.table3
        parts.append("<h2>Calculation time (paper Table III)</h2>" + _table(
            ["", "s"], [["standard DP", f"{t['dp']:.3f}"], ["lookup-table DP", f"{t['ltdp']:.3f}"],
                        ["improvement factor", f"{t['speedup']:.1f}"]]))
    if d.table4:
        parts.append("<h2>Consumption (paper Table IV)</h2>" + _table(d.table4["headers"], d.table4["rows"]))
    if d.loop and d.loop.get("summary"):
        parts.append("<h2>Closed loop</h2>" + _table(["", "value", "unit"], [list(r) for r in d.loop["summary"]]))
    if d.strategies:
        rows = [[lab, f"{f:.1f}", f"{c:.1f}"] for case in d.strategies.values() for lab, (f, c) in case.items()]
        parts.append("<h2>Strategies</h2>" + _table(["", "fuel / g", "fuel at the target SOC / g"], rows))
    titles = {"drive": "Drive", "soc": "State of charge", "torques": "Torques and gear",
              "operating_points": "Operating points", "closed_loop": "Closed loop",
              "strategies": "Fuel per strategy"}
    for k, info in figs.items():
        b64 = base64.b64encode(Path(info["path"]).read_bytes()).decode()
        parts.append(f"<h2>{titles[k]}</h2><img alt='{k}' src='data:image/png;base64,{b64}'>"
                     f"<p><a href='{Path(info['path']).name}'>{Path(info['path']).name}</a></p>")
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>ems_dp report</title><style>"
            "body{font-family:sans-serif;max-width:1250px;margin:auto}img{max-width:100%}"
            "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
            "</style></head><body>" + "\n".join(parts) + "</body></html>")
    (out / "index.html").write_text(page)
    (out / "figures.json").write_text(json.dumps(figs, indent=1))
    return {"index": str(out / "index.html"), "figures": figs}
