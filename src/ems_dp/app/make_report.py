"""Job: an HTML + PNG report of a comparison of both solvers and/or a recorded closed loop."""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ems_dp.app.compare import CompareResult, compare
from ems_dp.app.setup import Setup
from ems_dp.config import PACKAGE_ROOT, describe_physics, physics_summary
from ems_dp.errors import EmsDpError
from ems_dp.recording.replay import Recording, load_recording, recorded_drive, summarize, summary_rows
from ems_dp.reporting.figures import ReportData, Series, write_report
from ems_dp.solvers.strategies import DEFAULT_STRATEGIES, LABELS
from ems_dp.vehicle.metrics import METRICS
from ems_dp.vehicle.route import Drive, distance_profile


@dataclass(frozen=True)
class ReportResult:
    """The written report: index.html, and per figure its PNG path and the data ranges it drew."""

    index: Path
    figures: dict
    comparison: CompareResult | None

    def to_dict(self) -> dict:
        """`ems-dp report --json`."""
        return {"index": str(self.index), "figures": self.figures}


def loop_series(rec: Recording, dt: float) -> tuple[Series, dict]:
    """The closed loop of a recording as a report series (one powertrain state per step) and the loop
    extras the report draws (plans, solve times, fallback steps, summary figures)."""
    by_step = {}
    for m in rec.states:
        by_step[int(m.step)] = m
    steps = sorted(by_step)
    st = [by_step[k] for k in steps]
    t = np.array([k * dt for k in steps])
    ser = Series("closed loop", t, np.array([m.soc for m in st]),
                 t_ice=np.array([m.engine_torque for m in st[1:]]), t_em=np.array([m.motor_torque for m in st[1:]]),
                 gear=np.array([m.gear for m in st[1:]]), mode=np.array([m.mode for m in st[1:]]),
                 engine_speed=np.array([m.motor_speed for m in st[1:]]))
    loop = {"plan_time": [p.start_step * dt for p in rec.plans], "plan_id": [p.plan_id for p in rec.plans],
            "plan_trigger": [p.trigger for p in rec.plans], "solve_ms": [p.solve_time * 1e3 for p in rec.plans],
            "state_time": t, "speed": np.array([m.speed for m in st]),
            "fallback": [bool(m.fallback) for m in st]}
    sm = summarize(rec)
    loop["summary"] = summary_rows(sm)
    return ser, loop


def _tables(res: CompareResult) -> tuple[dict, dict]:
    """Paper Tables III and IV of a comparison."""
    t3 = {"dp": res.dp.solve_seconds, "ltdp": res.ltdp.solve_seconds, "speedup": res.speedup}
    err = res.error_pct
    ms, ml = res.dp.metrics, res.ltdp.metrics
    rows = [[m.label, m.format(ms[m.key]), m.format(ml[m.key]), f"{err[m.key]:+.3f}" if m.key in err else "-"]
            for m in METRICS]
    return t3, {"headers": ["", "standard DP", "lookup-table DP", "error / %"], "rows": rows}


def make_report(setup: Setup, drive: Drive | None, soc_initial: float, soc_final: float, bag=None,
                out_dir=None, strategies=DEFAULT_STRATEGIES) -> ReportResult:
    """Write a report into out_dir (default reports/report_<time>).

    drive: compare the strategies on it (default the paper's two; and draw the recorded loop of `bag`
    over it, if given); None: the recorded drive of `bag` alone.
    """
    if drive is None and bag is None:
        raise EmsDpError("a report needs a drive to compare the solvers on, or a bag, or both")
    rec = None
    if bag is not None:
        try:
            rec = load_recording(bag)
            recorded = recorded_drive(rec)
        except (OSError, ValueError) as exc:
            raise EmsDpError(f"{bag}: cannot read bag ({exc})") from None
    series, t3, t4, res, loop, fuel = [], None, None, None, None, None
    compared = drive is not None
    if not compared:
        drive = dataclasses.replace(recorded, name=Path(bag).name)
    if rec is not None:      # checked before the comparison, which takes a while
        loop_ser, loop = loop_series(rec, drive.dt)
        if loop_ser.time.size and loop_ser.time[-1] > drive.time[-1] + 1e-9:
            raise EmsDpError(f"{bag}: the recorded drive ({loop_ser.time[-1]:g} s) is longer than the drive "
                             f"segment ({drive.time[-1]:g} s)")
    if compared:
        res = compare(setup, drive, soc_initial, soc_final, strategies)
        for name, run in res.runs.items():
            sim = run.run.simulation
            if name in ("dp", "ltdp"):      # the torque and operating-point figures compare these two
                plan = run.plan
                series.append(Series(LABELS[name], drive.time, sim.soc, t_ice=plan.t_ice, t_em=plan.t_em,
                                     gear=plan.gear, mode=plan.mode, engine_speed=sim.engine_speed))
            else:
                series.append(Series(LABELS[name], drive.time, sim.soc))
        if res.paper_pair:
            t3, t4 = _tables(res)
        if tuple(strategies) != DEFAULT_STRATEGIES:
            fuel = {drive.name: {LABELS[n]: (r.metrics["fuel_g"], r.fuel_corrected_kg * 1e3)
                                 for n, r in res.runs.items()}}
    if rec is not None:
        series.append(loop_ser)
    data = ReportData(drive_name=drive.name, time=drive.time, speed=drive.speed, elevation=drive.elevation,
                      distance=distance_profile(drive.speed, drive.dt), soc_target=soc_final, series=series,
                      table3=t3, table4=t4, loop=loop, strategies=fuel,
                      vehicle=f"{setup.vehicle.source}, {describe_physics(physics_summary(setup.vehicle))}")
    outdir = Path(out_dir) if out_dir else PACKAGE_ROOT / "reports" / time.strftime("report_%Y%m%d_%H%M%S")
    out = write_report(data, setup.params, outdir)
    return ReportResult(index=Path(out["index"]), figures=out["figures"], comparison=res)
