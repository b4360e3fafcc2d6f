"""Job: fleet-scale evaluation. Every case of a manifest (drive windows x SOC pairs x vehicle variants x
strategies) runs on Dask, one Parquet row per case, and a second run resumes where the first stopped.

    m = load_manifest("fleet.yaml")
    res = run_batch(m, "out/fleet", scheduler="local", workers=4)
    res.summary, res.to_dict();  rows = read_rows("out/fleet")

A case is a pure function of (drive window, SOC pair, vehicle config, solver config, strategy): `run_case`
runs on any worker and returns its row; a failing case returns a row with status "failed" and the error.
The client writes each row to its own file (out/cases/<case_id>.parquet, written to a temporary name and
renamed), so a killed batch loses no finished case and a case is never written twice; the case id
hashes everything the result depends on (the drive file's bytes, the window, the SOCs, the variant's
whole vehicle config and maps, the solver config, the strategy). Tables are built once per variant
(a task each, into the table cache, before that variant's cases) and loaded by the workers from it.
"""
from __future__ import annotations

import dataclasses
import glob
import hashlib
import json
import logging
import math
import os
import socket
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ems_dp.app.compare import compare
from ems_dp.app.setup import Setup
from ems_dp.config import (
    ConfigError,
    SolverConfig,
    VehicleConfig,
    load_solver_config,
    load_vehicle_config,
    read_yaml_mapping,
)
from ems_dp.errors import EmsDpError
from ems_dp.solvers.ltdp.table_cache import table_key
from ems_dp.solvers.strategies import STRATEGIES, shortfall_charged_fuel
from ems_dp.vehicle.metrics import METRICS, vs_optimum_pct
from ems_dp.vehicle.params import build_params
from ems_dp.vehicle.route import load_drive
from ems_dp.vehicle.validation import check_soc_window

MANIFEST_FIELDS = ("drives", "soc_pairs", "variants", "strategies", "vehicle_config", "preset", "solver_config")
DRIVE_FIELDS = ("path", "window_s", "stride_s", "min_window_s")
VARIANT_FIELDS = ("name", "vehicle_config", "overrides")
STATUS_OK, STATUS_FAILED = "ok", "failed"
SCHEDULERS = ("local", "none")     # or a scheduler address tcp://host:port


class ManifestError(ConfigError):
    """A manifest that cannot be run (the message names the file and the field)."""


@dataclass(frozen=True)
class Variant:
    """A vehicle variant: the base vehicle config with `overrides` (vehicle.yaml fields) applied."""

    name: str
    overrides: dict
    vehicle: VehicleConfig
    digest: str          # hash of the variant's vehicle config (with its maps) and the solver config


@dataclass(frozen=True)
class Case:
    """One run: a strategy on a drive window from soc_initial to the soc_final target, for one variant."""

    case_id: str
    drive: str           # drive name (file stem)
    drive_file: str      # absolute path
    window_start: float  # s
    window: float        # s
    soc_initial: float
    soc_final: float
    variant: str
    strategy: str


@dataclass(frozen=True)
class Manifest:
    source: str
    solver: SolverConfig
    variants: dict       # name -> Variant, in manifest order
    cases: tuple         # Case, drives x SOC pairs x variants x strategies


# -- the manifest --------------------------------------------------------------------------------------
def _num(src, path, v, lo, hi=math.inf, allow_none=False):
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= float(v) <= hi or v != v:
        rng = f"[{lo:g}, {hi:g}]" if hi < math.inf else f">= {lo:g}"
        raise ManifestError(f"{src}: '{path}' must be a number {rng}, got {v!r}")
    return float(v)


def _mapping(src, path, v, allowed):
    if not isinstance(v, dict):
        raise ManifestError(f"{src}: '{path}' must be a mapping, got {type(v).__name__}")
    unknown = sorted(set(v) - set(allowed))
    if unknown:
        raise ManifestError(f"{src}: unknown field '{path}.{unknown[0]}' (fields: {', '.join(allowed)})")
    return v


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _config_digest(vehicle: VehicleConfig, solver: SolverConfig) -> str:
    h = hashlib.sha256(json.dumps({"vehicle": vehicle.data, "solver": solver.data}, sort_keys=True).encode())
    for which in ("engine", "motor"):
        h.update(vehicle.map_path(which).read_bytes())
    return h.hexdigest()


def _windows(src, path, spec, dt) -> list:
    """(name, file, start, duration) of one `drives` entry: each file its glob names, cut into windows."""
    base = Path(src).resolve().parent
    pattern = spec["path"]
    if not isinstance(pattern, str) or not pattern:
        raise ManifestError(f"{src}: '{path}.path' must be a file path or glob, got {pattern!r}")
    full = pattern if os.path.isabs(pattern) else str(base / pattern)
    files = sorted(glob.glob(full)) if glob.has_magic(full) else ([full] if Path(full).is_file() else [])
    if not files:
        raise ManifestError(f"{src}: '{path}.path' = {pattern!r} matches no file (relative to {base})")
    window = _num(src, f"{path}.window_s", spec.get("window_s"), 10 * dt, allow_none=True)
    stride = _num(src, f"{path}.stride_s", spec.get("stride_s", window), dt, allow_none=True)
    min_w = _num(src, f"{path}.min_window_s", spec.get("min_window_s", window), dt, allow_none=True)
    if window is None and ("stride_s" in spec or "min_window_s" in spec):
        raise ManifestError(f"{src}: '{path}.stride_s' and 'min_window_s' need 'window_s'")
    out = []
    for f in files:
        try:
            d = load_drive(f, dt_expected=dt)
        except EmsDpError as exc:
            raise ManifestError(f"{src}: '{path}': {exc}") from None
        name = Path(f).stem
        fpath = str(Path(f).resolve())
        if window is None:
            out.append((name, fpath, 0.0, d.duration))
            continue
        starts = []
        s = 0.0
        while s + min(window, min_w) <= d.duration + 1e-9:
            starts.append(s)
            s += stride
        if not starts:
            raise ManifestError(f"{src}: '{path}': {name} ({d.duration:g} s) is shorter than a window "
                                f"({min(window, min_w):g} s)")
        out += [(name, fpath, s, min(window, d.duration - s)) for s in starts]
    return out


def load_manifest(path) -> Manifest:
    """Read and validate a batch manifest (YAML); ManifestError naming the field on bad input.

    Fields: drives (list of file paths / globs relative to the manifest, or mappings {path, window_s,
    stride_s, min_window_s} cutting each drive into windows: window_s long, every stride_s (default
    window_s), the last one kept if at least min_window_s long, default window_s), soc_pairs (list of
    [initial, final target]), variants (list of {name, vehicle_config, overrides}: vehicle_config another
    vehicle file than the manifest's, overrides vehicle.yaml fields on top; default one variant 'base'
    without overrides), strategies (list of names, or comma-separated),
    vehicle_config, preset, solver_config (default the shipped ones; paths relative to the manifest).
    """
    src = str(path)
    raw = read_yaml_mapping(Path(path))
    _mapping(src, "manifest", raw, MANIFEST_FIELDS)
    base = Path(src).resolve().parent

    def rel(p):
        return None if p is None else str(p if os.path.isabs(str(p)) else base / str(p))
    for key in ("drives", "soc_pairs", "strategies"):
        if key not in raw:
            raise ManifestError(f"{src}: missing field '{key}'")
    try:
        solver = load_solver_config(rel(raw.get("solver_config")))
    except ConfigError as exc:
        raise ManifestError(f"{src}: 'solver_config': {exc}") from None
    dt = solver["time_step"]
    # strategies
    strategies = raw["strategies"]
    if isinstance(strategies, str):
        strategies = [s.strip() for s in strategies.split(",") if s.strip()]
    if not isinstance(strategies, list) or not strategies:
        raise ManifestError(f"{src}: 'strategies' must be a non-empty list of {', '.join(STRATEGIES)}")
    for i, s in enumerate(strategies):
        if s not in STRATEGIES:
            raise ManifestError(f"{src}: 'strategies[{i}]' = {s!r} is unknown (choose from {', '.join(STRATEGIES)})")
    strategies = list(dict.fromkeys(strategies))
    # variants
    variants_raw = raw.get("variants") or [{"name": "base"}]
    if not isinstance(variants_raw, list):
        raise ManifestError(f"{src}: 'variants' must be a list of {{name, overrides}}")
    variants = {}
    for i, v in enumerate(variants_raw):
        p = f"variants[{i}]"
        _mapping(src, p, v, VARIANT_FIELDS)
        name = v.get("name")
        if not isinstance(name, str) or not name or name in variants:
            raise ManifestError(f"{src}: '{p}.name' must be a unique non-empty string, got {name!r}")
        over = v.get("overrides") or {}
        if not isinstance(over, dict):
            raise ManifestError(f"{src}: '{p}.overrides' must be a mapping of vehicle.yaml fields")
        try:
            # a variant may be another vehicle (its own vehicle file, relative to the manifest)
            veh = load_vehicle_config(rel(v.get("vehicle_config") or raw.get("vehicle_config")), raw.get("preset"),
                                      overrides=over, overrides_source=f"{src} {p}.overrides")
        except ConfigError as exc:
            raise ManifestError(f"{src}: '{p}': {exc}") from None
        variants[name] = Variant(name=name, overrides=over, vehicle=veh, digest=_config_digest(veh, solver))
    # SOC pairs, valid for every variant's SOC window
    pairs = raw["soc_pairs"]
    if not isinstance(pairs, list) or not pairs:
        raise ManifestError(f"{src}: 'soc_pairs' must be a non-empty list of [initial, final]")
    soc = []
    for i, pr in enumerate(pairs):
        if not (isinstance(pr, list) and len(pr) == 2):
            raise ManifestError(f"{src}: 'soc_pairs[{i}]' must be [initial, final], got {pr!r}")
        s0 = _num(src, f"soc_pairs[{i}][0]", pr[0], 0.0, 1.0)
        s1 = _num(src, f"soc_pairs[{i}][1]", pr[1], 0.0, 1.0)
        for v in variants.values():
            why = check_soc_window(build_params(v.vehicle), s0, s1)
            if why:
                raise ManifestError(f"{src}: 'soc_pairs[{i}]' for variant {v.name!r}: {why}")
        soc.append((s0, s1))
    # drives
    drives = raw["drives"]
    if not isinstance(drives, list) or not drives:
        raise ManifestError(f"{src}: 'drives' must be a non-empty list of paths or {{path, window_s, ...}}")
    windows = []
    for i, d in enumerate(drives):
        spec = {"path": d} if isinstance(d, str) else _mapping(src, f"drives[{i}]", d, DRIVE_FIELDS)
        if "path" not in spec:
            raise ManifestError(f"{src}: missing field 'drives[{i}].path'")
        windows += _windows(src, f"drives[{i}]", spec, dt)
    digests = {f: _file_digest(Path(f)) for f in {w[1] for w in windows}}
    cases = []
    seen = set()
    for name, fpath, start, dur in windows:
        for s0, s1 in soc:
            for v in variants.values():
                for st in strategies:
                    key = json.dumps([digests[fpath], round(start, 6), round(dur, 6), s0, s1, v.digest, st])
                    cid = hashlib.sha256(key.encode()).hexdigest()[:20]
                    if cid in seen:       # the same window listed twice
                        continue
                    seen.add(cid)
                    cases.append(Case(cid, name, fpath, start, dur, s0, s1, v.name, st))
    return Manifest(source=src, solver=solver, variants=variants, cases=tuple(cases))


# -- one case, on a worker -------------------------------------------------------------------------------
_SETUPS: dict = {}       # per worker process: config digest -> Setup (its tables loaded once)
_DRIVES: dict = {}       # (file, dt) -> Drive


def _setup(variant: Variant, solver: SolverConfig, cache_dir) -> Setup:
    s = _SETUPS.get(variant.digest)
    if s is None:
        s = _SETUPS[variant.digest] = Setup(vehicle=variant.vehicle, solver=solver,
                                            params=build_params(variant.vehicle),
                                            cache_dir=Path(cache_dir) if cache_dir else None)
    return s


def prepare_tables(variant: Variant, solver: SolverConfig, cache_dir=None) -> str:
    """Build (or load) a variant's tables into the table cache; returns their key."""
    _setup(variant, solver, cache_dir).tables()
    return table_key(variant.vehicle, solver)


def _metric_names() -> list:
    return [m.key for m in METRICS]


_NAN = math.nan
# One case's result row: (column, type, value of a case that did not run), in the file's column order;
# the vehicle.metrics.METRICS columns after `steps`. The Parquet schema is made from it (_schema).
_ROW = ([("case_id", str, ""), ("drive", str, ""), ("drive_file", str, ""), ("window_start_s", float, _NAN),
         ("window_s", float, _NAN), ("soc_initial", float, _NAN), ("soc_final_target", float, _NAN),
         ("variant", str, ""), ("battery_kwh", float, _NAN), ("strategy", str, ""), ("status", str, STATUS_FAILED),
         ("error", str, ""), ("plan_status", str, ""), ("distance_km", float, _NAN), ("steps", int, 0)]
        + [(k, float, _NAN) for k in _metric_names()]
        + [("fuel_g_at_target_soc", float, _NAN), ("fuel_g_shortfall_charged", float, _NAN),
           ("speed_rms_error_mps", float, _NAN), ("solve_s", float, _NAN), ("solve_s_per_step", float, _NAN),
           ("case_s", float, _NAN), ("worker", str, "")])
CaseRow = dataclasses.make_dataclass(
    "CaseRow", [(name, kind, dataclasses.field(default=value)) for name, kind, value in _ROW], frozen=True,
    namespace={"to_dict": lambda self: dataclasses.asdict(self),
               "__doc__": "One case's result row (the columns of _ROW; SI units in the names)."})
CaseRow.__module__ = __name__        # (make_dataclass's own `module` argument is Python 3.12+)


def empty_row(case: Case, variant: Variant) -> dict:
    """The row of a case before (or without) its result: the case's own columns, status failed."""
    return CaseRow(case_id=case.case_id, drive=case.drive, drive_file=case.drive_file,
                   window_start_s=case.window_start, window_s=case.window, soc_initial=case.soc_initial,
                   soc_final_target=case.soc_final, variant=case.variant,
                   battery_kwh=float(variant.vehicle["battery"]["capacity_kwh"]), strategy=case.strategy).to_dict()


def run_case(case: Case, variant: Variant, solver: SolverConfig, cache_dir=None, tables_key=None) -> dict:
    """Run one case and return its row (never raises for the case's own failure: status 'failed' and the
    error text). tables_key: only orders the task after its variant's table build."""
    t0 = time.perf_counter()
    row = empty_row(case, variant)
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    try:
        setup = _setup(variant, solver, cache_dir)
        key = (case.drive_file, solver["time_step"])
        if key not in _DRIVES:
            _DRIVES[key] = load_drive(case.drive_file, dt_expected=solver["time_step"])
        drive = _DRIVES[key].segment(case.window_start, case.window)
        res = compare(setup, drive, case.soc_initial, case.soc_final, strategies=(case.strategy,),
                      lookup_repeats=1)
        r = res.runs[case.strategy]
        d = r.strategy_dict()
        row.update({k: float(d[k]) for k in _metric_names()})
        row.update(status=STATUS_OK, plan_status=str(d.get("status", "")), distance_km=drive.distance / 1e3,
                   steps=int(drive.n_steps), fuel_g_at_target_soc=float(d["fuel_g_at_target_soc"]),
                   fuel_g_shortfall_charged=1e3 * shortfall_charged_fuel(
                       setup.params, d["fuel_g"] / 1e3, d["soc_final"], case.soc_final,
                       solver["strategies"]["soc_correction_factor"]),
                   speed_rms_error_mps=float(d["speed_rms_error_mps"]), solve_s=float(d["solve_s"]),
                   solve_s_per_step=float(d["solve_s_per_step"]))
    except Exception as exc:     # a failing case is a result, not the end of the batch
        row.update(status=STATUS_FAILED, error=f"{type(exc).__name__}: {exc}"[:2000])
    row["case_s"] = time.perf_counter() - t0
    return CaseRow(**row).to_dict()          # (an unknown column fails here, not in a Parquet writer)


# -- rows on disk --------------------------------------------------------------------------------------
def _schema():
    """The rows' Parquet schema, from CaseRow."""
    import pyarrow as pa
    kinds = {str: pa.string(), float: pa.float64(), int: pa.int64()}
    return pa.schema([(name, kinds[kind]) for name, kind, _ in _ROW])


def cases_dir(out_dir) -> Path:
    return Path(out_dir) / "cases"


def write_row(out_dir, row: dict) -> Path:
    """One case's row as cases/<case_id>.parquet, atomically (a reader never sees half a file)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    d = cases_dir(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    final = d / f"{row['case_id']}.parquet"
    tmp = d / f".{row['case_id']}.{os.getpid()}.tmp"
    pq.write_table(pa.Table.from_pylist([row], schema=_schema()), tmp)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, final)
    return final


def finished_ids(out_dir) -> set:
    d = cases_dir(out_dir)
    return {p.stem for p in d.glob("*.parquet")} if d.is_dir() else set()


def read_rows(out_dir) -> list:
    """Every case row written under out_dir (list of dicts, sorted by case id)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    files = sorted(cases_dir(out_dir).glob("*.parquet"))
    if not files:
        raise EmsDpError(f"{out_dir}: no batch results (no cases/*.parquet)")
    schema = _schema()
    rows = []
    for f in files:
        t = pq.read_table(f)
        for name in schema.names:        # a column an older ems_dp did not write: empty
            if name not in t.column_names:
                t = t.append_column(schema.field(name), pa.nulls(t.num_rows, schema.field(name).type))
        rows += t.select(schema.names).cast(schema).to_pylist()
    for r in rows:
        for k, v in r.items():
            if v is None:
                r[k] = math.nan if schema.field(k).type == pa.float64() else ("" if schema.field(k).type
                                                                              == pa.string() else 0)
    return sorted(rows, key=lambda r: r["case_id"])


def write_results(out_dir, rows: list) -> Path:
    """All rows in one file, results.parquet (rewritten at the end of every run)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    path = Path(out_dir) / "results.parquet"
    tmp = path.with_name(".results.parquet.tmp")
    pq.write_table(pa.Table.from_pylist(rows, schema=_schema()), tmp)
    os.replace(tmp, path)
    return path


# -- summary -------------------------------------------------------------------------------------------
def _group_key(r: dict) -> tuple:
    return (r["drive_file"], r["window_start_s"], r["window_s"], r["soc_initial"], r["soc_final_target"],
            r["variant"])


def vs_dp_pct(rows: list) -> dict:
    """case id -> fuel against the dp row of the same window, SOCs and variant, a final SOC short of the
    target charged (strategies.shortfall_charged_fuel; metrics.vs_optimum_pct, %)."""
    key = "fuel_g_shortfall_charged"
    ref = {_group_key(r): r[key] for r in rows if r["strategy"] == "dp" and r["status"] == STATUS_OK}
    out = {}
    for r in rows:
        f0 = ref.get(_group_key(r))
        if r["status"] == STATUS_OK and f0 is not None:
            out[r["case_id"]] = vs_optimum_pct(r[key] / 1e3, f0 / 1e3)
    return out


def summarize_rows(rows: list) -> dict:
    """Per strategy: cases ok / failed, mean fuel (l/100km), fuel at target SOC vs dp (mean, max %),
    median solve time (s)."""
    rel = vs_dp_pct(rows)
    out = {}
    present = {r["strategy"] for r in rows}
    for st in (s for s in STRATEGIES if s in present):
        mine = [r for r in rows if r["strategy"] == st]
        ok = [r for r in mine if r["status"] == STATUS_OK]
        d = [rel[r["case_id"]] for r in ok if r["case_id"] in rel]
        out[st] = {"ok": len(ok), "failed": len(mine) - len(ok),
                   "fuel_l_per_100km_mean": statistics.fmean(r["fuel_l_per_100km"] for r in ok) if ok else math.nan,
                   "vs_dp_pct_mean": statistics.fmean(d) if d else math.nan,
                   "vs_dp_pct_max": max(d) if d else math.nan,
                   "solve_s_median": statistics.median(r["solve_s"] for r in ok) if ok else math.nan}
    return out


# -- the batch -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BatchResult:
    """A finished (or resumed) batch: the output directory, what ran and the per-strategy summary."""

    out_dir: Path
    results: Path            # results.parquet (every case of the output directory)
    total: int               # cases in the manifest
    skipped: int             # already written by an earlier run
    ran: int                 # run now
    failed: int              # of those run now
    seconds: float           # wall time of this run (cluster start included)
    scheduler: str
    workers: int
    summary: dict = field(default_factory=dict)
    worker_peak_rss_mb: float = math.nan     # the largest peak RSS of a worker process (none: this one)

    @property
    def cases_per_s(self) -> float:
        return self.ran / self.seconds if self.seconds > 0 else math.nan

    def to_dict(self) -> dict:
        """`ems-dp batch --json`."""
        return {"out_dir": str(self.out_dir), "results": str(self.results), "total": self.total,
                "skipped": self.skipped, "ran": self.ran, "failed": self.failed, "seconds": self.seconds,
                "cases_per_s": self.cases_per_s, "scheduler": self.scheduler, "workers": self.workers,
                "worker_peak_rss_mb": self.worker_peak_rss_mb, "summary": self.summary}


def peak_rss_mb() -> float:
    """This process's peak resident memory, MB (Linux: ru_maxrss in kB)."""
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def check_scheduler(scheduler: str) -> str:
    if scheduler in SCHEDULERS or scheduler.startswith(("tcp://", "tls://", "inproc://")):
        return scheduler
    raise EmsDpError(f"scheduler must be one of {', '.join(SCHEDULERS)} or an address tcp://host:port, "
                     f"got {scheduler!r}")


class _Cluster:
    """The Dask client of a batch: a LocalCluster of single-threaded worker processes, or a running
    scheduler given by address."""

    def __init__(self, scheduler: str, workers: int):
        from distributed import Client, LocalCluster
        self.cluster = None
        if scheduler == "local":
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(scheduler, timeout=30)
            except (OSError, TimeoutError) as exc:
                raise EmsDpError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None

    def workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def run_batch(manifest: Manifest, out_dir, scheduler: str = "local", workers: int = 2, cache_dir=None,
              progress: Callable[[int, int, int, float], None] | None = None) -> BatchResult:
    """Run every case of the manifest not yet written under out_dir; returns the batch's result.

    scheduler: "local" (a LocalCluster of `workers` processes), "none" (in this process, one case after
    another) or a Dask scheduler address. progress(done, to_run, failed, elapsed_s) after each case.
    """
    scheduler = check_scheduler(scheduler)
    if workers < 1:
        raise EmsDpError(f"workers must be >= 1, got {workers}")
    t0 = time.perf_counter()
    out = Path(out_dir)
    cases_dir(out).mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    try:
        return _run(manifest, out, scheduler, workers, cache_dir, progress, t0)
    finally:
        lock.close()


def _lock(out: Path):
    """One batch per output directory (an exclusive lock on out/.lock, released when the process ends, even
    by SIGKILL); then the temporary files a killed run left are removed."""
    import fcntl
    fh = open(out / ".lock", "w")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise EmsDpError(f"{out}: another batch is writing to this directory") from None
    for tmp in cases_dir(out).glob(".*.tmp"):
        tmp.unlink()
    return fh


def _run(manifest, out, scheduler, workers, cache_dir, progress, t0) -> BatchResult:
    done = finished_ids(out)
    todo = [c for c in manifest.cases if c.case_id not in done]
    skipped = len(manifest.cases) - len(todo)
    ran = failed = 0
    n_workers = 1
    peak = math.nan

    def finish(row):
        nonlocal ran, failed
        write_row(out, row)
        ran += 1
        failed += row["status"] != STATUS_OK
        if progress:
            progress(ran, len(todo), failed, time.perf_counter() - t0)

    variants = manifest.variants
    need = [v for v in variants if any(c.variant == v and c.strategy == "ltdp" for c in todo)]
    if scheduler == "none":
        for c in todo:
            finish(run_case(c, variants[c.variant], manifest.solver, cache_dir))
        peak = peak_rss_mb()
    elif todo:
        from distributed import as_completed
        cl = _Cluster(scheduler, workers)
        try:
            n_workers = cl.workers()
            built = {v: cl.client.submit(prepare_tables, variants[v], manifest.solver, cache_dir,
                                         key=f"tables-{variants[v].digest[:16]}", pure=False) for v in need}
            futs = {cl.client.submit(run_case, c, variants[c.variant], manifest.solver, cache_dir,
                                     built.get(c.variant), key=f"case-{c.case_id}", pure=False): c for c in todo}
            for fut in as_completed(futs):
                c = futs[fut]
                try:
                    row = fut.result()
                except Exception as exc:     # the worker died or the table build failed
                    row = empty_row(c, variants[c.variant])
                    row["error"] = f"{type(exc).__name__}: {exc}"[:2000]
                finish(row)
            try:
                peak = max(cl.client.run(peak_rss_mb).values())
            except Exception:     # a worker gone by now: no figure
                pass
        finally:
            cl.close()
    rows = read_rows(out) if finished_ids(out) else []
    results = write_results(out, rows)
    ids = {c.case_id for c in manifest.cases}
    return BatchResult(out_dir=out, results=results, total=len(manifest.cases), skipped=skipped, ran=ran,
                       failed=failed, seconds=time.perf_counter() - t0, scheduler=scheduler, workers=n_workers,
                       summary=summarize_rows([r for r in rows if r["case_id"] in ids]), worker_peak_rss_mb=peak)
