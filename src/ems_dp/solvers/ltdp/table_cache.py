"""The on-disk cache of the LT-DP tables: keyed by the configuration and the table code, written
atomically, verified by a checksum on load; a missing or invalid cache is rebuilt (or refused)."""
from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ems_dp.config import SolverConfig, VehicleConfig, config_hash
from ems_dp.errors import CacheError
from ems_dp.solvers.ltdp.tables import AXES, TABLE_ARRAYS, TABLE_FORMAT, Tables, build_tables
from ems_dp.vehicle.params import Params, build_params


def table_modules(root: str = "ems_dp.solvers.ltdp.tables") -> list[str]:
    """The ems_dp modules whose code shapes the tables: `root` and everything it imports from ems_dp,
    transitively (read from the sources, so a kernel moved to another module stays in the key)."""
    seen, todo = set(), [root]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        try:
            spec = importlib.util.find_spec(name)
        except ModuleNotFoundError:         # `from module import name`: a name, not a module
            continue
        if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
            continue
        seen.add(name)
        pkg = name if spec.submodule_search_locations else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(Path(spec.origin).read_text())):
            if isinstance(node, ast.ImportFrom):
                base = importlib.util.resolve_name("." * node.level + (node.module or ""), pkg) \
                    if node.level else node.module
                todo += [base] + [f"{base}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                todo += [a.name for a in node.names]
        todo = [t for t in todo if t == "ems_dp" or t.startswith("ems_dp.")]
    return sorted(seen - {"ems_dp"})


@functools.lru_cache(maxsize=1)
def _code_hash() -> str:
    """Hash of the sources that define table contents (table_modules): new code never reuses old tables.
    Once per process (the sources are parsed to follow the imports)."""
    h = hashlib.sha256()
    for name in table_modules():
        h.update(name.encode())
        h.update(Path(importlib.util.find_spec(name).origin).read_bytes())
    return h.hexdigest()


def default_cache_dir() -> Path:
    env = os.environ.get("EMS_DP_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ems_dp" / "tables"


def _checksum(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_tables(tab: Tables, path: Path) -> None:
    """Write atomically (temp file + rename) with metadata and a checksum."""
    arrays = {a: getattr(tab, a) for a in (*TABLE_ARRAYS, *AXES)}
    meta = {"format": TABLE_FORMAT, "key": tab.key, "m_min": tab.m_min, "energy_step": tab.energy_step,
            "dt": tab.dt, "build_seconds": tab.build_seconds, "checksum": _checksum(arrays)}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_tables_file(path: Path, expected_key: str | None = None) -> Tables:
    """Load and verify a cache file; raises CacheError if corrupt, truncated or for another config."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            if meta.get("format") != TABLE_FORMAT:      # (an older format may lack arrays)
                raise CacheError(f"{path}: table cache format {meta.get('format')} != {TABLE_FORMAT}")
            arrays = {name: z[name] for name in (*TABLE_ARRAYS, *AXES)}
    except (FileNotFoundError, CacheError):
        raise
    except Exception as exc:  # zip/npy errors of a damaged file
        raise CacheError(f"{path}: table cache is corrupt or truncated ({type(exc).__name__})") from None
    if meta.get("format") != TABLE_FORMAT:
        raise CacheError(f"{path}: table cache format {meta.get('format')} != {TABLE_FORMAT}")
    if expected_key is not None and meta.get("key") != expected_key:
        raise CacheError(f"{path}: table cache was built for another configuration "
                         f"(key {str(meta.get('key'))[:12]}, expected {expected_key[:12]})")
    if _checksum(arrays) != meta.get("checksum"):
        raise CacheError(f"{path}: table cache checksum mismatch (file damaged)")
    return Tables(m_min=int(meta["m_min"]), energy_step=float(meta["energy_step"]), dt=float(meta["dt"]),
                  **{a: arrays[a] for a in (*TABLE_ARRAYS, *AXES)}, key=meta["key"],
                  build_seconds=float(meta.get("build_seconds", 0.0)))


def table_key(vehicle: VehicleConfig, solver: SolverConfig) -> str:
    """Cache key: vehicle config, map files, table grids, table format and table code."""
    return config_hash(vehicle, solver, {"format": TABLE_FORMAT, "code": _code_hash()})


def cache_path(key: str, cache_dir: Path | None = None) -> Path:
    return (cache_dir or default_cache_dir()) / f"ltdp_{key[:24]}.npz"


def load_or_build(vehicle: VehicleConfig, solver: SolverConfig, params: Params | None = None,
                  cache_dir: Path | None = None, rebuild: bool = True, log=None) -> Tables:
    """Tables for this config: from the cache if valid, else built (and cached) or refused.

    rebuild=False refuses (CacheError) instead of rebuilding a missing or invalid cache.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr))
    key = table_key(vehicle, solver)
    path = cache_path(key, cache_dir)
    if path.exists():
        try:
            t0 = time.perf_counter()
            tab = load_tables_file(path, key)
            log(f"loaded {tab.describe()} from {path} in {time.perf_counter() - t0:.2f} s")
            return tab
        except CacheError as exc:
            if not rebuild:
                raise
            log(f"{exc}; rebuilding")
    elif not rebuild:
        raise CacheError(f"{path}: no table cache for this configuration (key {key[:12]})")
    params = params or build_params(vehicle)
    tab = build_tables(params, solver, key=key, progress=log)
    save_tables(tab, path)
    log(f"built {tab.describe()} in {tab.build_seconds:.1f} s -> {path}")
    return tab
