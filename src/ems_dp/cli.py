"""`ems-dp` command-line tool: tables, plan, simulate, compare.

Every command reads the same drive options (--cycle, --start, --duration) and SOC options; bad input
ends with a one-line `ems-dp: error: ...` on stderr and exit status 2, before any output is written.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .config import PACKAGE_ROOT, PRESETS, default_config_dir, load_solver_config, load_vehicle_config
from .errors import EmsDpError
from .forward_model import simulate
from .metrics import consumption, relative_error_pct
from .model import build_params
from .power_demand import drive_demand
from .route import load_drive
from .setpoints import Plan
from .shortest_path import LookupDP
from .standard_dp import StandardDP
from .tables import cache_path, load_or_build, table_key

METRIC_KEYS = ("soc_final", "fuel_g", "fuel_l_per_100km", "battery_kwh_per_100km", "total_energy_mj",
               "co2_g_per_km")
ERROR_KEYS = ("fuel_l_per_100km", "battery_kwh_per_100km", "total_energy_mj", "co2_g_per_km")


def default_cycle() -> Path:
    here = PACKAGE_ROOT / "data" / "cycles" / "vail_to_golden_i70.csv"
    if here.is_file():
        return here
    return default_config_dir().parent / "data" / "cycles" / "vail_to_golden_i70.csv"


class _Ctx:
    """Loaded configuration shared by the subcommands."""

    def __init__(self, args):
        self.args = args
        # --json keeps stderr for errors only
        self.quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
        self.vehicle = load_vehicle_config(args.config, getattr(args, "preset", None))
        self.solver = load_solver_config(args.solver_config)
        self.params = build_params(self.vehicle)
        self.cache_dir = Path(args.cache_dir) if args.cache_dir else None

    def log(self, msg: str) -> None:
        if not self.quiet:
            print(msg, file=sys.stderr, flush=True)

    def progress(self, label: str, total: int):
        """A progress callback for a long step, or None (quiet, --json)."""
        if self.quiet or getattr(self.args, "json", False):
            return None
        from .progress import Progress
        return Progress(label)

    def drive(self):
        a = self.args
        d = load_drive(a.cycle, dt_expected=self.solver["time_step"])
        d = d.segment(a.start, a.duration)
        return d

    def tables(self, rebuild=True):
        return load_or_build(self.vehicle, self.solver, self.params, self.cache_dir, rebuild=rebuild,
                             log=self.log)

    def soc(self):
        return self.args.soc_initial, self.args.soc_final


def _add_common(p: argparse.ArgumentParser, drive=True, soc=True):
    p.add_argument("--config", default=None, help="vehicle YAML (default: shipped config/vehicle.yaml)")
    p.add_argument("--preset", choices=PRESETS, default="physical",
                   help="physics preset applied on top of the vehicle YAML (default physical; paper: the "
                        "paper's assumptions, config/presets/paper.yaml)")
    p.add_argument("--solver-config", default=None, help="solver YAML (default: config/solver.yaml)")
    p.add_argument("--cache-dir", default=None, help="table cache directory "
                   "(default: $EMS_DP_CACHE_DIR or ~/.cache/ems_dp/tables)")
    p.add_argument("--quiet", action="store_true", help="no progress messages on stderr")
    if drive:
        p.add_argument("--cycle", default=str(default_cycle()), help="drive CSV (time_s, speed_mps, "
                       "elevation_m | grade); default: the shipped Vail-Golden drive")
        p.add_argument("--start", type=float, default=0.0, help="segment start, s (default 0)")
        p.add_argument("--duration", type=float, default=None, help="segment duration, s (default: to the end)")
    if soc:
        p.add_argument("--soc-initial", type=float, default=0.9, help="initial SOC (default 0.9)")
        p.add_argument("--soc-final", type=float, default=0.3, help="final SOC target (default 0.3)")


def physics_summary(vehicle) -> dict:
    """The physics assumptions a run used (preset and the fields that differ between presets)."""
    amb = vehicle["ambient"]
    return {"preset": vehicle.preset, "air_density_model": amb["air_density_model"],
            "air_density": amb["air_density"] if amb["air_density_model"] == "constant" else None,
            "sea_level_temperature_k": amb["sea_level_temperature"],
            "inverter_in_motor_map": vehicle["inverter"]["included_in_motor_map"],
            "motor_placeholder_losses": vehicle["motor"]["placeholder_losses"]}


def describe_physics(ph: dict) -> str:
    air = (f"air {ph['air_density']:g} kg/m^3 everywhere" if ph["air_density_model"] == "constant"
           else f"ISA air density at the road elevation ({ph['sea_level_temperature_k']:g} K at sea level)")
    inv = "inverter inside the motor map" if ph["inverter_in_motor_map"] else "inverter 0.92 on top of the motor map"
    loss = ("fitted motor loss model at the map's placeholders" if ph["motor_placeholder_losses"] == "fit"
            else "extrapolated motor losses at the map's placeholders")
    return f"preset {ph['preset']} ({air}; {inv}; {loss})"


def _solve(ctx: _Ctx, solver: str, demand):
    soc0, soc1 = ctx.soc()
    if solver == "lookup":
        lt = LookupDP.from_config(ctx.tables(), ctx.params, ctx.solver)
        return lt.solve(demand, soc0, soc1)
    sd = StandardDP.from_config(ctx.params, ctx.solver)
    return sd.solve(demand, soc0, soc1, progress=ctx.progress("standard DP", demand.n_steps))


def cmd_tables(ctx: _Ctx) -> int:
    a = ctx.args
    if a.rebuild:
        path = cache_path(table_key(ctx.vehicle, ctx.solver), ctx.cache_dir)
        if path.exists():
            path.unlink()
    tab = ctx.tables(rebuild=not a.check)
    info = {"path": str(cache_path(tab.key, ctx.cache_dir)), "key": tab.key, "size_mb": tab.nbytes / 1e6,
            "shape": list(tab.gear.shape), "power_w": [float(tab.power[0]), float(tab.power[-1])],
            "speed_kmh": [0.0, float(tab.speed[-1] * 3.6)],
            "d_energy_j": [tab.m_min * tab.energy_step, (tab.m_min + tab.n_m - 1) * tab.energy_step],
            "feasible_fraction": float((tab.gear > 0).mean()), "build_seconds": tab.build_seconds}
    if a.json:
        print(json.dumps(info))
    else:
        print(tab.describe())
        print(f"cache: {info['path']}")
        print(f"engine-on edges: {100 * info['feasible_fraction']:.1f} %, build time {tab.build_seconds:.1f} s")
    return 0


def cmd_plan(ctx: _Ctx) -> int:
    a = ctx.args
    drive = ctx.drive()
    demand = drive_demand(drive, ctx.params)
    plan = _solve(ctx, a.solver, demand)
    plan.stats["cycle"] = drive.name
    plan.stats["distance_m"] = drive.distance
    if a.out:
        plan.save(a.out)
    summary = {"solver": plan.solver, "steps": plan.n_steps, "solve_s": plan.solve_seconds,
               "fuel_g_predicted": plan.fuel_total * 1e3, "soc_final_predicted": plan.soc_final,
               "status": plan.status, "message": plan.message, "out": a.out}
    if a.json:
        print(json.dumps(summary))
    else:
        print(f"{plan.solver} plan: {plan.n_steps} steps in {plan.solve_seconds:.3f} s, predicted fuel "
              f"{plan.fuel_total * 1e3:.1f} g, final SOC {plan.soc_final:.4f}, status {plan.status}"
              + (f" ({plan.message})" if plan.message else "") + (f" -> {a.out}" if a.out else ""))
    return 0


def _sim_summary(ctx, drive, plan, soc0):
    res = simulate(ctx.params, drive, plan, soc_initial=soc0)
    m = consumption(ctx.params, drive.distance, soc0, res.soc_final, res.fuel_total)
    m["speed_rms_error_mps"] = res.speed_rms_error
    m["speed_max_error_mps"] = res.speed_max_error
    return res, m


def cmd_simulate(ctx: _Ctx) -> int:
    a = ctx.args
    try:
        plan = Plan.load(a.plan)
    except (OSError, ValueError, KeyError) as exc:
        raise EmsDpError(f"{a.plan}: cannot read plan ({exc})") from None
    drive = ctx.drive()
    if plan.n_steps != drive.n_steps:
        raise EmsDpError(f"{a.plan}: plan has {plan.n_steps} steps, the drive segment has {drive.n_steps}")
    _, m = _sim_summary(ctx, drive, plan, float(plan.soc[0]))
    if a.json:
        print(json.dumps(m))
    else:
        for k, v in m.items():
            print(f"{k:26s} {v:.4f}")
    return 0


def run_compare(ctx: _Ctx, drive):
    """Both solvers on one drive, each plan forward-simulated: (summary dict, plans, simulations)."""
    a = ctx.args
    demand = drive_demand(drive, ctx.params)
    soc0, soc1 = ctx.soc()
    t_tab = time.perf_counter()
    tab = ctx.tables()
    t_tab = time.perf_counter() - t_tab
    lt = LookupDP.from_config(tab, ctx.params, ctx.solver)
    sd = StandardDP.from_config(ctx.params, ctx.solver)
    # JIT warm-up so that solve times are the algorithms', not the compiler's
    lt.warm_up()
    sd.solve(demand.slice(0, min(3, demand.n_steps)), soc0, ctx.params.e_min / ctx.params.e_cap)
    ps = sd.solve(demand, soc0, soc1, progress=ctx.progress("standard DP", demand.n_steps))
    runs = [lt.solve(demand, soc0, soc1) for _ in range(3)]
    pl = runs[-1]
    lt_s = statistics.median(r.solve_seconds for r in runs)
    ctx.log("forward simulation ...")
    rs, ms = _sim_summary(ctx, drive, ps, soc0)
    rl, ml = _sim_summary(ctx, drive, pl, soc0)
    out = {
        "cycle": {"name": drive.name, "duration_s": drive.duration, "distance_km": drive.distance / 1e3,
                  "start_s": a.start, "soc_initial": soc0, "soc_final_target": soc1},
        "physics": physics_summary(ctx.vehicle),
        "standard_dp_grid": {"energy_step_j": sd.energy_step, "motor_torque_step_nm": sd.t_step},
        "standard": {"solve_s": ps.solve_seconds, **{k: ms[k] for k in METRIC_KEYS},
                     "fuel_g_predicted": ps.fuel_total * 1e3,
                     "speed_rms_error_mps": ms["speed_rms_error_mps"]},
        "lookup": {"solve_s": lt_s, **{k: ml[k] for k in METRIC_KEYS},
                   "fuel_g_predicted": pl.fuel_total * 1e3, "speed_rms_error_mps": ml["speed_rms_error_mps"],
                   "status": pl.status},
        "error_pct": {k: relative_error_pct(ml[k], ms[k]) for k in ERROR_KEYS},
        "speedup": ps.solve_seconds / lt_s,
        "tables": {"seconds": t_tab, "build_seconds": tab.build_seconds, "size_mb": tab.nbytes / 1e6,
                   "shape": list(tab.gear.shape)},
        "agreement": {"mode": float(np.mean(pl.mode == ps.mode)), "gear": float(np.mean(pl.gear == ps.gear)),
                      "t_ice_rms_nm": float(np.sqrt(np.mean((pl.t_ice - ps.t_ice) ** 2)))},
        "timing": "after JIT warm-up, one core; lookup solve_s is the median of 3 solves",
    }
    out["error_pct"]["fuel_g"] = relative_error_pct(ml["fuel_g"], ms["fuel_g"])
    return out, (ps, pl), (rs, rl), (ms, ml), tab


def cmd_compare(ctx: _Ctx) -> int:
    a = ctx.args
    drive = ctx.drive()
    soc0, soc1 = ctx.soc()
    out, (ps, pl), _, (ms, ml), tab = run_compare(ctx, drive)
    lt_s = out["lookup"]["solve_s"]
    t_tab = out["tables"]["seconds"]
    if a.json:
        print(json.dumps(out))
        return 0
    c = out["cycle"]
    print(f"Drive {c['name']}: {c['start_s']:g} s + {c['duration_s']:g} s, {c['distance_km']:.2f} km, "
          f"SOC {soc0:g} -> {soc1:g}")
    print(f"Physics: {describe_physics(out['physics'])}")
    print()
    print("Table III: calculation time (tables not included)")
    print(f"  standard DP          {ps.solve_seconds:10.3f} s")
    print(f"  lookup-table DP      {lt_s:10.3f} s")
    print(f"  improvement factor   {out['speedup']:10.1f}")
    print(f"  (tables: {tab.describe()}; obtained in {t_tab:.2f} s)")
    print()
    print("Table IV: consumption (forward simulation of each plan)")
    print(f"  {'':24s}{'standard DP':>14s}{'lookup DP':>14s}{'error %':>10s}")
    rows = (("SOC_final", "soc_final", "{:.4f}"), ("fuel / l/100km", "fuel_l_per_100km", "{:.3f}"),
            ("fuel / g", "fuel_g", "{:.1f}"), ("E_battery / kWh/100km", "battery_kwh_per_100km", "{:.3f}"),
            ("E_total / MJ", "total_energy_mj", "{:.3f}"), ("m_CO2 / g/km", "co2_g_per_km", "{:.2f}"))
    for label, k, fmt in rows:
        err = out["error_pct"].get(k)
        e = f"{err:+10.3f}" if err is not None else f"{'-':>10s}"
        print(f"  {label:24s}{fmt.format(ms[k]):>14s}{fmt.format(ml[k]):>14s}{e}")
    print(f"  speed tracking RMS error: standard {ms['speed_rms_error_mps']:.3f} m/s, "
          f"lookup {ml['speed_rms_error_mps']:.3f} m/s")
    return 0


def _offline_lookup(ctx: _Ctx, drive, soc0, soc1):
    """Offline LT-DP plan of the whole drive, forward-simulated: the closed loop's reference."""
    lt = LookupDP.from_config(ctx.tables(), ctx.params, ctx.solver)
    plan = lt.solve(drive_demand(drive, ctx.params), soc0, soc1)
    return _sim_summary(ctx, drive, plan, soc0)[1]


def _side_by_side(title_a, a, title_b, b, keys):
    lines = [f"  {'':26s}{title_a:>16s}{title_b:>16s}{'diff %':>10s}"]
    for label, k, fmt in keys:
        va, vb = a.get(k), b.get(k)
        if va is None or vb is None:
            continue
        d = relative_error_pct(va, vb) if k != "soc_final" else float("nan")
        ds = f"{d:+10.3f}" if d == d else f"{'-':>10s}"
        lines.append(f"  {label:26s}{fmt.format(va):>16s}{fmt.format(vb):>16s}{ds}")
    return "\n".join(lines)


SUMMARY_ROWS = (("fuel / l/100km", "fuel_l_per_100km", "{:.3f}"), ("fuel / g", "fuel_g", "{:.1f}"),
                ("battery / kWh/100km", "battery_kwh_per_100km", "{:.3f}"), ("SOC final", "soc_final", "{:.4f}"),
                ("E_total / MJ", "total_energy_mj", "{:.3f}"), ("CO2 / g/km", "co2_g_per_km", "{:.2f}"))


def cmd_loop(ctx: _Ctx) -> int:
    """The closed loop over DDS: route provider, planner, simulator and recorder processes."""
    from .replay import load_recording, summarize
    from .ros.launch import run_closed_loop
    a = ctx.args
    drive = ctx.drive()
    soc0, soc1 = ctx.soc()
    from .shortest_path import check_soc as _check
    _check(ctx.params, soc0, soc1)
    ctx.tables()  # build the cache once here, not in the planner process
    bag = Path(a.bag) if a.bag else PACKAGE_ROOT / "bags" / time.strftime("run_%Y%m%d_%H%M%S")
    logs = Path(a.log_dir) if a.log_dir else bag.parent / (bag.name + "_logs")
    route = {"horizon": a.horizon, "noise_std": a.noise_std}
    physics = {"physics_preset": a.preset, "vehicle_config": str(Path(a.config).resolve()) if a.config else ""}
    try:
        res = run_closed_loop(bag, logs, start=a.start, duration=a.duration or 0.0, soc_initial=soc0,
                              soc_target=soc1, mode=a.mode, drive_file=str(Path(a.cycle).resolve()),
                              timeout=a.timeout, planner_params=physics,
                              sim_params={"max_rate": a.max_rate, "speed_factor": a.speed_factor, **physics},
                              route_params=route, progress=ctx.log)
    except (FileNotFoundError, FileExistsError, TimeoutError, RuntimeError) as exc:
        raise EmsDpError(str(exc).splitlines()[0]) from None
    rec = summarize(load_recording(bag))
    res.update({k: rec[k] for k in ("replans", "solve_p50_ms", "solve_p99_ms", "solve_max_ms", "triggers",
                                    "setpoint_latency_p50_ms", "setpoint_latency_max_ms",
                                    "setpoint_latency_during_replans_max_ms", "steps_during_replans") if k in rec})
    res["messages"] = rec["messages"]
    offline = None if a.no_offline else _offline_lookup(ctx, drive, soc0, soc1)
    if a.json:
        print(json.dumps({"closed_loop": res, "offline_lookup": offline}))
        return 0
    print(f"Closed loop over DDS: {drive.name} {a.start:g} s + {drive.duration:g} s, {drive.distance / 1e3:.2f} km, "
          f"{a.mode}, ROS_DOMAIN_ID={res['domain_id']}")
    if offline:
        print(_side_by_side("closed loop", res, "offline LT-DP", offline, SUMMARY_ROWS))
    print(f"  fallback steps {res['fallback_steps']}, replans {res['replans']} {res['triggers']}, "
          f"solve time p50 {res['solve_p50_ms']:.0f} ms, p99 {res['solve_p99_ms']:.0f} ms, "
          f"max {res['solve_max_ms']:.0f} ms")
    print(f"  set-point latency (battery state -> set-point, in the bag) p50 "
          f"{res.get('setpoint_latency_p50_ms', float('nan')):.1f} ms, max {res.get('setpoint_latency_max_ms', float('nan')):.1f} ms;"
          f" while a replan was solving: max {res.get('setpoint_latency_during_replans_max_ms', float('nan')):.1f} ms "
          f"over {res.get('steps_during_replans', 0)} steps")
    print(f"  simulator wait per step p50 {res['setpoint_wait_p50_s'] * 1e3:.1f} ms, max {res['setpoint_wait_max_s'] * 1e3:.1f} ms;"
          f" drive loop {res['wall_s']:.1f} s wall, processes {res['loop_wall_s']:.1f} s")
    print(f"  bag: {bag}")
    print(f"  figures: ems-dp report --bag {bag} --compare --start {a.start:g} --duration {drive.duration:g}")
    return 0


def cmd_replay(ctx: _Ctx) -> int:
    from .closed_loop import run_inprocess
    from .planner_core import PlannerSettings
    from .replay import load_recording, replay, summarize
    a = ctx.args
    try:
        rec = load_recording(a.bag)
    except (OSError, ValueError) as exc:
        raise EmsDpError(f"{a.bag}: cannot read bag ({exc})") from None
    lt = LookupDP.from_config(ctx.tables(), ctx.params, ctx.solver)
    if not a.resimulate:
        try:
            out = replay(rec, lt, progress=ctx.progress("replay", len(rec.plans)))
        except ValueError as exc:
            raise EmsDpError(f"{a.bag}: {exc}") from None
        if a.json:
            print(json.dumps(out))
        else:
            print(f"replayed {out['plans']} plans; {out['setpoints_compared']} of {out['setpoints_recorded']} "
                  f"recorded set-points compared, {out['setpoints_differing']} differ "
                  f"(gear mismatches {out['gear_mismatches']}, max |dT_ice| {out['engine_torque_max_abs_diff']:.3g} N m, "
                  f"max |dT_em| {out['motor_torque_max_abs_diff']:.3g} N m)")
            print("identical to the recording" if out["identical"] else "differs from the recording")
        return 0 if out["identical"] or a.allow_differences else 3
    recorded = summarize(rec)
    if not rec.routes or not rec.states:
        raise EmsDpError(f"{a.bag}: the bag holds no route or powertrain state to re-simulate")
    from .replay import recorded_drive
    try:
        drive = recorded_drive(rec)
    except ValueError as exc:
        raise EmsDpError(f"{a.bag}: {exc}") from None
    soc0 = float(rec.battery[0][1]) if rec.battery else ctx.args.soc_initial
    settings = PlannerSettings(soc_target=a.soc_final if a.soc_final is not None else float(rec.plans[0].soc_target),
                               soc_drift=a.soc_drift, replan_period=a.replan_period)
    new = run_inprocess(lt, drive, soc0, settings)
    recorded.update(consumption(ctx.params, drive.distance, soc0, recorded.get("soc_final", soc0),
                                recorded.get("fuel_g", 0.0) / 1e3))
    if a.json:
        print(json.dumps({"recorded": recorded, "resimulated": new}))
        return 0
    print(f"re-simulated the recorded drive ({drive.n_steps} steps, {drive.distance / 1e3:.2f} km) from SOC {soc0:.4f}")
    print(_side_by_side("recorded", recorded, "re-simulated", new, SUMMARY_ROWS))
    print(f"  replans: recorded {recorded['replans']}, re-simulated {new['replans']}; fallback steps: recorded "
          f"{recorded.get('fallback_steps')}, re-simulated {new['fallback_steps']}")
    return 0


def cmd_bag(ctx) -> int:
    from .bag import repair
    from .replay import load_recording, summarize
    a = ctx.args
    try:
        if a.action == "repair":
            out = repair(a.bag)
        else:
            out = summarize(load_recording(a.bag))
    except (OSError, ValueError) as exc:
        raise EmsDpError(f"{a.bag}: {exc}") from None
    print(json.dumps(out) if a.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
    return 0


def _bag_series(rec, dt):
    """The closed loop of a recorded bag as a report series + loop extras (one state per step)."""
    from .report import Series
    from .replay import summarize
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
    loop["summary"] = {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in sm.items()
                       if k not in ("messages", "triggers")}
    return ser, loop


def cmd_report(ctx: _Ctx) -> int:
    """HTML + PNG report of a comparison run and/or a recorded closed-loop bag."""
    from .replay import load_recording, recorded_drive
    from .report import ReportData, Series, write_report
    from .route import distance_profile
    a = ctx.args
    rec = None
    if a.bag:
        try:
            rec = load_recording(a.bag)
            recorded = recorded_drive(rec)
        except (OSError, ValueError) as exc:
            raise EmsDpError(f"{a.bag}: cannot read bag ({exc})") from None
    series, t3, t4 = [], None, None
    if a.bag and not a.compare:
        drive = dataclasses.replace(recorded, name=Path(a.bag).name)
    else:
        drive = ctx.drive()
        out, (ps, pl), (rs, rl), (ms, ml), _ = run_compare(ctx, drive)
        for label, plan, res in (("standard DP", ps, rs), ("LT-DP", pl, rl)):
            series.append(Series(label, drive.time, res.soc, t_ice=plan.t_ice, t_em=plan.t_em, gear=plan.gear,
                                 mode=plan.mode, engine_speed=res.engine_speed))
        t3 = {"standard": out["standard"]["solve_s"], "lookup": out["lookup"]["solve_s"], "speedup": out["speedup"]}
        rows = []
        for label, k, fmt in (("SOC_final", "soc_final", "{:.4f}"),) + SUMMARY_ROWS:
            if label == "SOC final":
                continue
            err = out["error_pct"].get(k)
            rows.append([label, fmt.format(ms[k]), fmt.format(ml[k]), f"{err:+.3f}" if err is not None else "-"])
        t4 = {"headers": ["", "standard DP", "lookup-table DP", "error / %"], "rows": rows}
    loop = None
    if rec is not None:
        ser, loop = _bag_series(rec, drive.dt)
        if ser.time.size and ser.time[-1] > drive.time[-1] + 1e-9:
            raise EmsDpError(f"{a.bag}: the recorded drive ({ser.time[-1]:g} s) is longer than the drive "
                             f"segment ({drive.time[-1]:g} s)")
        series.append(ser)
    data = ReportData(drive_name=drive.name, time=drive.time, speed=drive.speed, elevation=drive.elevation,
                      distance=distance_profile(drive.speed, drive.dt),
                      soc_target=a.soc_final, series=series, table3=t3,
                      table4=t4, loop=loop)
    outdir = Path(a.out) if a.out else PACKAGE_ROOT / "reports" / time.strftime("report_%Y%m%d_%H%M%S")
    res = write_report(data, ctx.params, outdir)
    if a.json:
        print(json.dumps(res))
    else:
        print(f"report: {res['index']} ({len(res['figures'])} figures)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="ems-dp", description=__doc__.splitlines()[0])
    ap.add_argument("--version", action="version", version=f"ems-dp {__version__}")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("tables", help="build or inspect the lookup-table cache")
    _add_common(p, drive=False, soc=False)
    p.add_argument("--rebuild", action="store_true", help="discard the cached tables and build anew")
    p.add_argument("--check", action="store_true", help="only load and verify; fail if missing or invalid")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_tables)
    p = sub.add_parser("plan", help="plan a drive with either solver")
    _add_common(p)
    p.add_argument("--solver", choices=("lookup", "standard"), default="lookup")
    p.add_argument("--out", default=None, help="write the plan as JSON")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_plan)
    p = sub.add_parser("simulate", help="forward-simulate a plan (JSON from `plan --out`)")
    _add_common(p, soc=False)
    p.add_argument("--plan", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("compare", help="paper Tables III and IV on one drive: standard DP vs LT-DP")
    _add_common(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("loop", help="closed loop over DDS (planner, simulator, route provider, recorder)")
    _add_common(p)
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--max-rate", type=float, default=200.0,
                   help="lockstep: at most this many steps per wall second (0 = unlimited; default 200)")
    p.add_argument("--speed-factor", type=float, default=1.0, help="realtime: drive seconds per wall second")
    p.add_argument("--horizon", type=float, default=0.0, help="route prediction horizon, s (0 = whole trip)")
    p.add_argument("--noise-std", type=float, default=0.0, help="speed prediction noise, m/s")
    p.add_argument("--bag", default=None, help="bag directory to write (default bags/run_<time>)")
    p.add_argument("--log-dir", default=None, help="node logs (default: beside the bag)")
    p.add_argument("--timeout", type=float, default=900.0, help="wall s before giving up")
    p.add_argument("--no-offline", action="store_true", help="skip the offline LT-DP comparison")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_loop)
    p = sub.add_parser("replay", help="re-solve a recorded drive's plans, or re-simulate it with other settings")
    _add_common(p, drive=False, soc=False)
    p.add_argument("bag", help="bag directory (metadata.yaml + .mcap) or .mcap file")
    p.add_argument("--resimulate", action="store_true", help="re-run the recorded drive in closed loop")
    p.add_argument("--soc-initial", type=float, default=0.9, help=argparse.SUPPRESS)
    p.add_argument("--soc-final", type=float, default=None, help="final SOC target (default: the recorded one)")
    p.add_argument("--soc-drift", type=float, default=0.01, help="replan threshold for --resimulate")
    p.add_argument("--replan-period", type=int, default=60, help="steps between replans for --resimulate")
    p.add_argument("--allow-differences", action="store_true", help="exit 0 even if set-points differ")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_replay)
    p = sub.add_parser("report", help="HTML + PNG report of a comparison and/or a recorded closed loop")
    _add_common(p)
    p.add_argument("--bag", default=None, help="recorded closed-loop bag to include")
    p.add_argument("--compare", action="store_true", help="with --bag: also run both solvers on the drive")
    p.add_argument("--out", default=None, help="output directory (default reports/report_<time>)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_report)
    p = sub.add_parser("bag", help="inspect a bag, or repair one whose recorder was killed")
    p.add_argument("action", choices=("info", "repair"))
    p.add_argument("bag")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bag, needs_config=False)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        ctx = _Ctx(args) if getattr(args, "needs_config", True) else argparse.Namespace(args=args)
        return args.func(ctx)
    except EmsDpError as exc:
        print(f"ems-dp: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # pragma: no cover
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
