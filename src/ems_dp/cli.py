"""`ems-dp` command-line tool: tables, plan, simulate, compare, loop, replay, report, bag, batch.

Every command reads the same drive options (--cycle, --start, --duration) and SOC options; bad input
ends with a one-line `ems-dp: error: ...` on stderr and exit status 2, before any output is written.
This module only parses arguments, calls one job of the application layer (ems_dp.app) and prints.
"""
from __future__ import annotations

import argparse
import json
import sys

from ems_dp import __version__
from ems_dp.app import (
    Setup,
    bag_info,
    build_tables,
    compare,
    load_manifest,
    make_batch_report,
    make_report,
    plan_drive,
    repair_bag,
    replay_bag,
    resimulate_bag,
    run_batch,
    run_loop,
    simulate_plan,
)
from ems_dp.app.loop import LoopOptions
from ems_dp.config import PRESETS, describe_physics
from ems_dp.errors import EmsDpError
from ems_dp.app.plan_drive import SOLVERS
from ems_dp.plan import SOLVER_ALIASES, Plan
from ems_dp.solvers.strategies import DEFAULT_STRATEGIES, LABELS, STRATEGIES, parse_strategies
from ems_dp.vehicle.metrics import METRICS, relative_error_pct
from ems_dp.vehicle.prediction import PROFILES
from ems_dp.vehicle.route import shipped_drive

EXIT_DIFFERENT = 3     # replay: the re-solved set-points differ from the recording


def _setup(args) -> Setup:
    # --json keeps stderr for errors only
    quiet = args.quiet or getattr(args, "json", False)
    log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    return Setup.load(args.config, args.preset, args.solver_config, args.cache_dir, log=log, show_progress=not quiet)


def _drive(setup: Setup, args):
    return setup.drive(args.cycle, args.start, args.duration)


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
        p.add_argument("--cycle", default=str(shipped_drive()), help="drive CSV (time_s, speed_mps, "
                       "elevation_m | grade); default: the shipped Vail-Golden drive")
        p.add_argument("--start", type=float, default=0.0, help="segment start, s (default 0)")
        p.add_argument("--duration", type=float, default=None, help="segment duration, s (default: to the end)")
    if soc:
        p.add_argument("--soc-initial", type=float, default=0.9, help="initial SOC (default 0.9)")
        p.add_argument("--soc-final", type=float, default=0.3, help="final SOC target (default 0.3)")


def _side_by_side(title_a: str, a: dict, title_b: str, b: dict) -> str:
    """The METRICS rows of two runs and a's relative difference against b, percent."""
    lines = [f"  {'':26s}{title_a:>16s}{title_b:>16s}{'diff %':>10s}"]
    for m in METRICS:
        va, vb = a.get(m.key), b.get(m.key)
        if va is None or vb is None:
            continue
        d = f"{relative_error_pct(va, vb):+10.3f}" if m.compared else f"{'-':>10s}"
        lines.append(f"  {m.label:26s}{m.format(va):>16s}{m.format(vb):>16s}{d}")
    return "\n".join(lines)


def cmd_tables(args) -> int:
    res = build_tables(_setup(args), rebuild=args.rebuild, check=args.check)
    info = res.to_dict()
    if args.json:
        print(json.dumps(info))
    else:
        print(res.tables.describe())
        print(f"cache: {info['path']}")
        print(f"engine-on edges: {100 * info['feasible_fraction']:.1f} %, build time {res.tables.build_seconds:.1f} s")
    return 0


def cmd_plan(args) -> int:
    if args.solver in SOLVER_ALIASES:
        print(f"ems-dp plan: --solver {args.solver} is deprecated, use --solver {SOLVER_ALIASES[args.solver]}",
              file=sys.stderr)
        args.solver = SOLVER_ALIASES[args.solver]
    setup = _setup(args)
    res = plan_drive(setup, _drive(setup, args), args.soc_initial, args.soc_final, solver=args.solver)
    plan = res.plan
    if args.out:
        plan.save(args.out)
    if args.json:
        print(json.dumps({**res.summary(), "out": args.out}))
    else:
        print(f"{plan.solver.value} plan: {plan.n_steps} steps in {plan.solve_seconds:.3f} s, predicted fuel "
              f"{plan.fuel_total * 1e3:.1f} g, final SOC {plan.soc_final:.4f}, status {plan.status}"
              + (f" ({plan.message})" if plan.message else "") + (f" -> {args.out}" if args.out else ""))
    return 0


def cmd_simulate(args) -> int:
    setup = _setup(args)
    try:
        plan = Plan.load(args.plan)
    except (OSError, ValueError, KeyError) as exc:
        raise EmsDpError(f"{args.plan}: cannot read plan ({exc})") from None
    try:
        m = simulate_plan(setup, _drive(setup, args), plan).metrics
    except EmsDpError as exc:
        raise EmsDpError(f"{args.plan}: {exc}") from None
    if args.json:
        print(json.dumps(m))
    else:
        for k, v in m.items():
            print(f"{k:26s} {v:.4f}")
    return 0


def cmd_compare(args) -> int:
    if args.prediction is not None:
        return _compare_prediction(args)
    strategies = parse_strategies(args.strategies)
    setup = _setup(args)
    res = compare(setup, _drive(setup, args), args.soc_initial, args.soc_final, strategies)
    out = res.to_dict()
    if args.json:
        print(json.dumps(out))
        return 0
    c = out["cycle"]
    print(f"Drive {c['name']}: {c['start_s']:g} s + {c['duration_s']:g} s, {c['distance_km']:.2f} km, "
          f"SOC {res.soc_initial:g} -> {res.soc_final:g}")
    print(f"Physics: {describe_physics(res.physics)}")
    print()
    if res.paper_pair:
        _print_paper_tables(res)
    if strategies != ("dp", "ltdp"):
        _print_strategies(res)
    return 0


def _compare_prediction(args) -> int:
    """`compare --prediction`: the strategies in the closed loop under one prediction (app.prediction_study)."""
    from ems_dp.app.prediction_study import STUDY_STRATEGIES, parse_prediction, run_prediction_case
    names = tuple(dict.fromkeys(x.strip() for x in args.strategies.split(",") if x.strip()))
    if args.strategies == ",".join(DEFAULT_STRATEGIES):
        names = tuple(STUDY_STRATEGIES)
    err = parse_prediction(args.prediction, args.update_period, args.seed)
    setup = _setup(args)
    drive = _drive(setup, args)
    setup.log("standard DP of the true drive (the optimum) ...")
    case = run_prediction_case(setup, drive, args.soc_initial, args.soc_final, err, names)
    if args.json:
        print(json.dumps(case.to_dict()))
        return 0
    print(f"Drive {drive.name}: {drive.duration:g} s, {drive.distance / 1e3:.2f} km, SOC {args.soc_initial:g} -> "
          f"{args.soc_final:g}; prediction {args.prediction} (a new one every {err.update_period} steps)")
    print(f"Closed loop; fuel with a shortfall below the target charged, against the perfect-knowledge "
          f"standard DP ({case.optimum_g:.1f} g)")
    w = max(len(STUDY_STRATEGIES[n]) for n in case.runs) + 2
    print(f"  {'':{w}s}{'fuel / g':>10s}{'vs opt. %':>11s}{'SOC end':>9s}{'starts':>8s}{'shifts':>8s}"
          f"{'unmet':>7s}{'v err':>7s}{'replans':>9s}{'decide p99 ms':>15s}")
    for name, r in case.runs.items():
        mark = "  (fell behind: no result)" if r.fell_behind else ""
        print(f"  {STUDY_STRATEGIES[name]:{w}s}{r.fuel_g:10.1f}{r.vs_optimum_pct:+11.2f}{r.soc_final:9.4f}"
              f"{r.engine_starts:8d}{r.gear_shifts:8d}{r.unmet_traction_steps:7d}{r.speed_max_error_mps:7.2f}"
              f"{r.replans:6d} ({r.replans_failed}){r.decision_p99_ms:12.3f}{mark}")
    return 0


def _print_strategies(res) -> None:
    runs = res.runs
    factor = next(iter(runs.values())).soc_correction_factor
    print(f"Strategies (forward model; planners with perfect knowledge, controllers in the loop; "
          f"fuel at the target SOC with equivalence factor {factor:g})")
    print(f"  {'':26s}" + "".join(f"{LABELS[n]:>13s}" for n in runs))
    rows = [(m.label, m.key, m.fmt) for m in METRICS]
    for label, key, fmt in rows:
        print(f"  {label:26s}" + "".join(f"{fmt.format(r.metrics[key]):>13s}" for r in runs.values()))
    print(f"  {'fuel at target SOC / g':26s}" + "".join(f"{r.fuel_corrected_kg * 1e3:13.1f}" for r in runs.values()))
    if res.dp is not None:
        print(f"  {'  vs standard DP / %':26s}" + "".join(f"{res.vs_optimum_pct(n):+13.2f}" for n in runs))
    print(f"  {'compute / s':26s}" + "".join(f"{r.solve_seconds:13.3f}" for r in runs.values()))
    print(f"  {'compute per step / ms':26s}" + "".join(f"{r.solve_seconds / r.steps * 1e3:13.4f}"
                                                      for r in runs.values()))
    print()


def _print_paper_tables(res) -> None:
    print("Table III: calculation time (tables not included)")
    print(f"  standard DP          {res.dp.solve_seconds:10.3f} s")
    print(f"  lookup-table DP      {res.ltdp.solve_seconds:10.3f} s")
    print(f"  improvement factor   {res.speedup:10.1f}")
    print(f"  (tables: {res.tables.describe()}; obtained in {res.tables_seconds:.2f} s)")
    print()
    print("Table IV: consumption (forward simulation of each plan)")
    print(f"  {'':24s}{'standard DP':>14s}{'lookup DP':>14s}{'error %':>10s}")
    ms, ml, err = res.dp.metrics, res.ltdp.metrics, res.error_pct
    for m in METRICS:
        e = f"{err[m.key]:+10.3f}" if m.key in err else f"{'-':>10s}"
        print(f"  {m.label:24s}{m.format(ms[m.key]):>14s}{m.format(ml[m.key]):>14s}{e}")
    print(f"  speed tracking RMS error: standard {ms['speed_rms_error_mps']:.3f} m/s, "
          f"lookup {ml['speed_rms_error_mps']:.3f} m/s")
    print()


def cmd_loop(args) -> int:
    setup = _setup(args)
    route = {k: v for k, v in (("profile", args.profile), ("segment_length", args.segment_length),
                               ("speed_bias", args.speed_bias), ("grade_bias", args.grade_bias),
                               ("update_period", args.update_period)) if v is not None}
    opts = LoopOptions(mode=args.mode, max_rate=args.max_rate, speed_factor=args.speed_factor,
                       horizon=args.horizon, noise_std=args.noise_std, timeout=args.timeout,
                       planner={"execution": args.execution}, route=route)
    res = run_loop(setup, args.cycle, args.start, args.duration, args.soc_initial, args.soc_final, opts,
                   bag=args.bag, log_dir=args.log_dir, offline=not args.no_offline)
    if args.json:
        print(json.dumps(res.to_dict()))
        return 0
    r = res.closed_loop
    d = res.drive
    print(f"Closed loop over DDS: {d['name']} {d['start_s']:g} s + {d['duration_s']:g} s, {d['distance_km']:.2f} km, "
          f"{args.mode}, ROS_DOMAIN_ID={res.domain_id}")
    if res.offline:
        print(_side_by_side("closed loop", r.to_dict(), "offline LT-DP", res.offline))
    print(f"  the car followed its driver: {r.unmet_traction_steps} steps of unmet traction, largest "
          f"speed error {r.speed_max_error_mps:.2f} m/s; {r.engine_starts} engine starts, {r.gear_shifts} gear shifts")
    print(f"  fallback steps {r.fallback_steps}, replans {r.replans} {r.triggers}, "
          f"solve time p50 {r.solve_p50_ms:.0f} ms, p99 {r.solve_p99_ms:.0f} ms, max {r.solve_max_ms:.0f} ms")
    print(f"  set-point latency (battery state -> set-point, in the bag) p50 "
          f"{r.setpoint_latency_p50_ms:.1f} ms, max {r.setpoint_latency_max_ms:.1f} ms;"
          f" while a replan was solving: max {r.setpoint_latency_during_replans_max_ms:.1f} ms "
          f"over {r.steps_during_replans} steps")
    print(f"  simulator wait per step p50 {r.setpoint_wait_p50_s * 1e3:.1f} ms, "
          f"max {r.setpoint_wait_max_s * 1e3:.1f} ms; drive loop {r.wall_s:.1f} s wall, "
          f"processes {r.loop_wall_s:.1f} s")
    print(f"  bag: {res.bag}")
    print(f"  figures: ems-dp report --bag {res.bag} --compare --start {d['start_s']:g} --duration {d['duration_s']:g}")
    return 0


def cmd_replay(args) -> int:
    setup = _setup(args)
    if not args.resimulate:
        res = replay_bag(setup, args.bag)
        if args.json:
            print(json.dumps(res.to_dict()))
        else:
            print(f"replayed {res.plans} plans; {res.setpoints_compared} of {res.setpoints_recorded} "
                  f"recorded set-points compared, {res.setpoints_differing} differ "
                  f"(gear mismatches {res.gear_mismatches}, max |dT_ice| {res.engine_torque_max_abs_diff:.3g} N m, "
                  f"max |dT_em| {res.motor_torque_max_abs_diff:.3g} N m)")
            print("identical to the recording" if res.identical else "differs from the recording")
            if res.bag_damage:
                print(f"the bag is damaged: {res.bag_damage}; compared what it holds")
        return 0 if res.identical or args.allow_differences else EXIT_DIFFERENT
    res = resimulate_bag(setup, args.bag, soc_final=args.soc_final, soc_drift=args.soc_drift,
                         replan_period=args.replan_period, soc_initial=args.soc_initial)
    if args.json:
        print(json.dumps(res.to_dict()))
        return 0
    rec, new = res.recorded, res.resimulated
    print(f"re-simulated the recorded drive ({res.drive.n_steps} steps, {res.drive.distance / 1e3:.2f} km) "
          f"from SOC {res.soc_initial:.4f}")
    print(_side_by_side("recorded", rec, "re-simulated", new.to_dict()))
    print(f"  replans: recorded {rec['replans']}, re-simulated {new.replans}; fallback steps: recorded "
          f"{rec.get('fallback_steps')}, re-simulated {new.fallback_steps}")
    return 0


def cmd_bag(args) -> int:
    res = repair_bag(args.bag) if args.action == "repair" else bag_info(args.bag)
    print(json.dumps(res.values) if args.json else "\n".join(f"{k}: {v}" for k, v in res.values.items()))
    return 0


def cmd_batch(args) -> int:
    """Every case of a manifest on Dask, one Parquet row per case; resumes an interrupted batch."""
    quiet = args.quiet or args.json
    manifest = load_manifest(args.manifest)
    last = [0.0]

    def progress(done, total, failed, elapsed):
        if quiet or (elapsed - last[0] < 1.0 and done < total):
            return
        last[0] = elapsed
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("nan")
        print(f"batch: {done}/{total} cases, {failed} failed, {elapsed:.0f} s, {rate:.2f} cases/s, "
              f"ETA {eta:.0f} s", file=sys.stderr, flush=True)

    if not quiet:
        print(f"batch: {len(manifest.cases)} cases from {manifest.source} "
              f"({len(manifest.variants)} variants) -> {args.out}", file=sys.stderr, flush=True)
    res = run_batch(manifest, args.out, args.scheduler, args.workers, args.cache_dir, progress)
    if args.json:
        print(json.dumps(res.to_dict()))
        return 0
    print(f"batch: {res.total} cases ({res.skipped} already done, {res.ran} run, {res.failed} failed) in "
          f"{res.seconds:.1f} s on {res.workers} worker(s) ({res.scheduler}): {res.cases_per_s:.2f} cases/s, "
          f"worker peak RSS {res.worker_peak_rss_mb:.0f} MB")
    print(f"  {'strategy':10s}{'ok':>6s}{'failed':>8s}{'l/100km':>10s}{'vs DP %':>10s}{'max %':>9s}{'solve s':>10s}")
    for s, v in res.summary.items():
        print(f"  {LABELS[s]:10s}{v['ok']:6d}{v['failed']:8d}{v['fuel_l_per_100km_mean']:10.3f}"
              f"{v['vs_dp_pct_mean']:10.3f}{v['vs_dp_pct_max']:9.3f}{v['solve_s_median']:10.4f}")
    print(f"  rows: {res.results}")
    return 0


def cmd_report(args) -> int:
    """HTML + PNG report of a comparison run and/or a recorded closed-loop bag, or of a batch."""
    if args.batch:
        res = make_batch_report(args.batch, args.out)
        print(json.dumps(res.to_dict()) if args.json else f"report: {res.index} ({len(res.figures)} figures)")
        return 0
    setup = _setup(args)
    drive = None if (args.bag and not args.compare) else _drive(setup, args)
    strategies = parse_strategies(args.strategies)
    res = make_report(setup, drive, args.soc_initial, args.soc_final, bag=args.bag, out_dir=args.out,
                      strategies=strategies)
    if args.json:
        print(json.dumps(res.to_dict()))
    else:
        print(f"report: {res.index} ({len(res.figures)} figures)")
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
    p.add_argument("--solver", choices=SOLVERS + tuple(SOLVER_ALIASES), default="ltdp",
                   help="ltdp (lookup-table DP) or dp (the standard DP); lookup / standard: deprecated spellings")
    p.add_argument("--out", default=None, help="write the plan as JSON")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_plan)
    p = sub.add_parser("simulate", help="forward-simulate a plan (JSON from `plan --out`)")
    _add_common(p, soc=False)
    p.add_argument("--plan", required=True)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("compare", help="paper Tables III and IV on one drive (standard DP vs LT-DP), and the "
                                       "baselines")
    _add_common(p)
    p.add_argument("--strategies", default=",".join(DEFAULT_STRATEGIES),
                   help=f"comma-separated, of {','.join(STRATEGIES)} (default {','.join(DEFAULT_STRATEGIES)})")
    p.add_argument("--prediction", default=None, metavar="SPEC",
                   help="run the strategies (ltdp, ltdp-plan, ecms, aecms, cdcs) in the closed loop under this "
                        "prediction instead: perfect, noise:M_S, nav:M, limit:M, speed-bias:X, grade-bias:X, "
                        "horizon:S or key=value of PredictionError, comma-separated")
    p.add_argument("--update-period", type=int, default=10, help="with --prediction: steps between predictions")
    p.add_argument("--seed", type=int, default=0, help="with --prediction: noise seed")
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
    p.add_argument("--profile", choices=PROFILES, default=None,
                   help="predicted speed profile: the trace (default) or navigation-grade road segments")
    p.add_argument("--segment-length", type=float, default=None, help="m, road segment of --profile (500)")
    p.add_argument("--speed-bias", type=float, default=None, help="relative speed error of the prediction")
    p.add_argument("--grade-bias", type=float, default=None, help="grade added to the predicted road's")
    p.add_argument("--update-period", type=int, default=None, help="steps between predictions (10)")
    p.add_argument("--execution", choices=("demand", "plan"), default="demand",
                   help="set-points decided at the driver's demand (default) or the planned ones")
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
    p.add_argument("--compare", action="store_true", help="with --bag: also run the strategies on the drive")
    p.add_argument("--strategies", default=",".join(DEFAULT_STRATEGIES),
                   help=f"strategies compared on the drive, of {','.join(STRATEGIES)} (default "
                        f"{','.join(DEFAULT_STRATEGIES)}); others than these add a fuel bar chart")
    p.add_argument("--out", default=None, help="output directory (default reports/report_<time>; with --batch "
                                                "DIR/report)")
    p.add_argument("--batch", default=None, metavar="DIR", help="report the batch written to DIR (ems-dp batch "
                                                                "--out DIR) instead of a drive")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_report)
    p = sub.add_parser("batch", help="many drives x SOC pairs x vehicle variants x strategies on Dask, one Parquet "
                                     "row per case (resumable)")
    p.add_argument("manifest", help="batch manifest YAML (drives, soc_pairs, variants, strategies)")
    p.add_argument("--out", required=True, help="output directory (cases/*.parquet, results.parquet)")
    p.add_argument("--scheduler", default="local",
                   help="local (a LocalCluster, default), none (in this process) or a Dask scheduler address "
                        "tcp://host:port")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (default 2)")
    p.add_argument("--cache-dir", default=None, help="table cache directory the workers share "
                   "(default: $EMS_DP_CACHE_DIR or ~/.cache/ems_dp/tables)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_batch)
    p = sub.add_parser("bag", help="inspect a bag, or repair one whose recorder was killed")
    p.add_argument("action", choices=("info", "repair"))
    p.add_argument("bag")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bag)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except EmsDpError as exc:
        print(f"ems-dp: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # pragma: no cover
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
