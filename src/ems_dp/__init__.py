"""ems_dp: predictive energy management of plug-in hybrids with lookup-table-based dynamic programming.

Layers, each importing only those before it (tests/test_layers.py holds this):

    foundation   errors, contract (messages, enums, topic names), config, maps, plan (Plan), progress
    vehicle/     model, demand, route, prediction, forward_model, metrics, validation
    solvers/     ltdp/ (tables, table_cache, edges, lattice, realise, solver: LookupDP), standard_dp, ecms, rule_based,
                 step_points, strategies, plan_check
    runtime/     planner_core, execution, prediction_trust, simulator_core, closed_loop
    recording/   bag, replay;  reporting/  figures
    app/         one function per job, typed results (no rclpy)
    cli.py, ros/ the command line and the ROS 2 nodes: thin, on top of app / the core

Data flow: route -> demand -> tables -> solver (LT-DP) / standard_dp -> plan -> execution ->
forward_model -> metrics.

The modules' former flat names (`ems_dp.closed_loop`, `ems_dp.shortest_path`, ...) still import, as the
same module objects, with a DeprecationWarning; they go in 0.3.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.abc
import importlib.util
import os
import shutil
import sys
import warnings
from pathlib import Path

__version__ = "0.1.0"

JIT_CACHES_KEPT = 3     # source versions whose compiled kernels are kept


def _source_keyed_jit_cache() -> None:
    """Point numba's cache at a directory keyed by the package's sources.

    numba keys a cached kernel by its own file only, and a kernel inlines the kernels it calls from other
    files (every solver inlines vehicle/model.py): after model.py changes, a solver's cached kernel kept the
    old model (a plan check went on rejecting a limit that model.py no longer had). Keyed by every source
    file, a change compiles everything once. Not where the user chose a cache (NUMBA_CACHE_DIR) or numba is
    loaded already; the oldest directories beyond JIT_CACHES_KEPT are removed.
    """
    if "NUMBA_CACHE_DIR" in os.environ or "numba" in sys.modules:
        return
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ems_dp" / "numba"
    here = base / h.hexdigest()[:16]
    try:
        here.mkdir(parents=True, exist_ok=True)
        os.utime(here)
        old = sorted((d for d in base.iterdir() if d.is_dir() and d != here), key=lambda d: d.stat().st_mtime)
        for d in old[:max(len(old) - (JIT_CACHES_KEPT - 1), 0)]:
            shutil.rmtree(d, ignore_errors=True)
    except OSError:
        return      # (no writable cache: numba's default, beside the sources)
    os.environ["NUMBA_CACHE_DIR"] = str(here)


_source_keyed_jit_cache()

# former name -> module (0.1 layout -> 0.2)
MOVED = {
    "setpoints": "plan",
    "model": "vehicle.model", "power_demand": "vehicle.demand", "route": "vehicle.route",
    "prediction": "vehicle.prediction", "forward_model": "vehicle.forward_model", "metrics": "vehicle.metrics",
    "validation": "vehicle.validation",
    "tables": "solvers.ltdp.tables", "table_cache": "solvers.ltdp.table_cache", "lattice": "solvers.ltdp.lattice",
    "shortest_path": "solvers.ltdp.solver", "standard_dp": "solvers.standard_dp", "ecms": "solvers.ecms",
    "rule_based": "solvers.rule_based", "operating_points": "solvers.step_points",
    "strategies": "solvers.strategies", "plan_check": "solvers.plan_check",
    "planner_core": "runtime.planner_core", "simulator_core": "runtime.simulator_core",
    "closed_loop": "runtime.closed_loop", "execution": "runtime.execution",
    "prediction_trust": "runtime.prediction_trust",
    "bag": "recording.bag", "replay": "recording.replay", "report": "reporting.figures",
    "app.tables": "app.build_tables", "app.report": "app.make_report", "app.plan": "app.plan_drive",
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports a former module name as the module it moved to (the same object, so a patch through
    either name is seen by both)."""

    def find_spec(self, fullname, path=None, target=None):
        if not fullname.startswith(__name__ + "."):
            return None
        new = MOVED.get(fullname[len(__name__) + 1:])
        if new is None:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        new = f"{__name__}.{MOVED[spec.name[len(__name__) + 1:]]}"
        warnings.warn(f"{spec.name} is now {new}", DeprecationWarning, stacklevel=3)
        return importlib.import_module(new)

    def exec_module(self, module):
        pass        # the target module is already executed


sys.meta_path.append(_Alias())
