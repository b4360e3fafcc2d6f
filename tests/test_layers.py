"""The layers hold, over every module of the package: each imports only ems_dp modules of its own layer
or below (foundation < vehicle < solvers < runtime < recording, reporting < app < cli, ros), the
foundation's modules each other only; nothing below the app imports rclpy or the messages; the app
imports no rclpy; the nodes never import the app or the command line."""
import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "ems_dp"
FOUNDATION = {"errors", "contract", "config", "maps", "plan", "progress", "__init__"}
RANK = {"foundation": 0, "vehicle": 1, "solvers": 2, "runtime": 3, "recording": 4, "reporting": 4, "app": 5,
        "cli": 6, "ros": 6}
# the app starts node processes through ros/launch.py, which imports no rclpy (test_launcher_imports_no_rclpy)
APP_MAY_IMPORT = {"ems_dp.ros.launch"}
ROS = ("rclpy", "ems_dp_msgs", "sensor_msgs", "diagnostic_msgs", "rosgraph_msgs", "builtin_interfaces")


def _imports(path: Path, text: str | None = None) -> set[str]:
    """Absolute module names a file imports (relative imports resolved against ems_dp)."""
    rel = path.relative_to(PKG.parent).with_suffix("").parts     # ("ems_dp", "ros", "planner_node")
    if rel[-1] == "__init__":
        rel = rel + ("",)
    out = set()
    for node in ast.walk(ast.parse(text if text is not None else path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(rel[:len(rel) - node.level])
                mod = f"{base}.{node.module}" if node.module else base
                out |= {mod} | {f"{mod}.{a.name}" for a in node.names}
            else:
                out.add(node.module)
    return out


def layer(module: str) -> str | None:
    """The layer of an ems_dp module name ('ems_dp.solvers.ltdp.solver' -> 'solvers'); None outside."""
    parts = module.split(".")
    if parts[0] != "ems_dp":
        return None
    if len(parts) == 1 or parts[1] in FOUNDATION:
        return "foundation"
    if parts[1] in RANK:
        return parts[1]
    raise AssertionError(f"{module}: in no layer (add it to tests/test_layers.py RANK or FOUNDATION)")


def _module(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def violations(path: Path, text: str | None = None) -> list[str]:
    """What a file imports against the layers."""
    me = layer(_module(path))
    bad = []
    for m in sorted(_imports(path, text)):
        other = layer(m) if m.startswith("ems_dp") else None
        if other is not None and RANK[other] > RANK[me] and not (me == "app" and m in APP_MAY_IMPORT):
            bad.append(f"{m} ({other} above {me})")
        if me == "ros" and other in ("app", "cli"):
            bad.append(f"{m} (a node imports {other})")
        if RANK[me] < RANK["app"] and any(m == r or m.startswith(r + ".") for r in ROS):
            bad.append(f"{m} (ROS below the app)")
        if me == "app" and (m == "rclpy" or m.startswith("rclpy.") or m.startswith("ems_dp_msgs")):
            bad.append(f"{m} (rclpy in the app)")
    return bad


FILES = sorted(p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_module_is_in_a_layer():
    assert len(FILES) > 50 and {layer(_module(f)) for f in FILES} == set(RANK) | {"foundation"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.relative_to(PKG).as_posix())
def test_imports_follow_the_layers(path):
    assert violations(path) == []


@pytest.mark.parametrize("where, planted", [
    ("vehicle/model.py", "from ems_dp.app import Setup"),
    ("solvers/ltdp/solver.py", "from ems_dp.runtime.closed_loop import run_inprocess"),
    ("runtime/planner_core.py", "import rclpy"),
    ("plan.py", "from .vehicle.model import MODE_HYBRID"),
    ("recording/replay.py", "from ..ros.interfaces import qos_for"),
    ("ros/planner_node.py", "from ..app import compare"),
    ("app/compare.py", "from rclpy.node import Node"),
])
def test_a_planted_import_is_caught(where, planted):
    path = PKG / where
    assert violations(path) == [] and violations(path, path.read_text() + "\n" + planted + "\n")


def test_launcher_imports_no_rclpy():
    for m in APP_MAY_IMPORT:
        path = PKG / (m.split(".", 1)[1].replace(".", "/") + ".py")
        mods = _imports(path)
        assert not any(x == r or x.startswith(r + ".") for x in mods for r in ROS)
        assert all(layer(x) in ("foundation", "vehicle", "solvers", "runtime", "recording", "ros")
                   for x in mods if x.startswith("ems_dp")), mods


def test_table_cache_key_follows_the_table_code_by_import():
    from ems_dp.solvers.ltdp.table_cache import table_modules
    mods = table_modules()
    assert {"ems_dp.solvers.ltdp.tables", "ems_dp.vehicle.model", "ems_dp.maps"} <= set(mods)
    assert not any(m.startswith(("ems_dp.runtime", "ems_dp.app", "ems_dp.ros")) for m in mods)


def test_jobs_return_typed_results(tmp_path):
    from ems_dp.app import PlanResult, Setup, SimulationResult, plan_drive, simulate_plan
    from ems_dp.vehicle.metrics import METRICS
    setup = Setup.load()
    drive = setup.drive(start=200, duration=60)
    res = plan_drive(setup, drive, 0.9, 0.88)
    assert isinstance(res, PlanResult) and res.plan.n_steps == 60 and res.summary()["status"] == "ok"
    sim = simulate_plan(setup, drive, res.plan)
    assert isinstance(sim, SimulationResult) and {m.key for m in METRICS} <= set(sim.metrics)


def test_former_module_names_are_the_moved_modules():
    import importlib
    import sys
    import warnings

    import ems_dp
    for old, new in ems_dp.MOVED.items():
        first = f"ems_dp.{old}" not in sys.modules     # a second import comes from sys.modules, silently
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mod = importlib.import_module(f"ems_dp.{old}")
        assert mod is importlib.import_module(f"ems_dp.{new}"), old
        assert not first or any(issubclass(w.category, DeprecationWarning) and new in str(w.message)
                                for w in caught), old
    from ems_dp.closed_loop import run_inprocess
    from ems_dp.prediction import PredictedRoute

    from ems_dp.runtime.closed_loop import run_inprocess as new_run
    from ems_dp.vehicle.prediction import PredictedRoute as NewRoute
    assert run_inprocess is new_run and PredictedRoute is NewRoute
