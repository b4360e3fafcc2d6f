"""The layers hold: the core imports neither ROS nor the application layer nor the command line; the
application layer imports no rclpy; the nodes import the core only (never cli.py or ems_dp.app)."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "src" / "ems_dp"


def _imports(path: Path) -> set[str]:
    """Absolute module names a file imports (relative imports resolved against ems_dp)."""
    rel = path.relative_to(PKG.parent).with_suffix("").parts     # ("ems_dp", "ros", "planner_node")
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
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


def _bad(files, forbidden):
    return {f.relative_to(PKG).as_posix(): sorted(m for m in _imports(f) if any(m == b or m.startswith(b + ".")
                                                                                  for b in forbidden))
            for f in files if any(m == b or m.startswith(b + ".") for m in _imports(f) for b in forbidden)}


def test_core_imports_no_ros_app_or_cli():
    core = [f for f in PKG.glob("*.py") if f.name != "cli.py"]
    assert _bad(core, ("rclpy", "ems_dp.ros", "ems_dp.app", "ems_dp.cli", "ems_dp_msgs")) == {}


def test_app_imports_no_rclpy_or_cli():
    # the app may start node processes (ros/launch.py imports no rclpy), never import rclpy itself
    app = list((PKG / "app").glob("*.py"))
    assert app and _bad(app, ("rclpy", "ems_dp.cli", "ems_dp_msgs", "ems_dp.ros.planner_node",
                              "ems_dp.ros.runner", "ems_dp.ros.interfaces", "ems_dp.ros.params")) == {}


def test_nodes_import_the_core_only():
    nodes = list((PKG / "ros").glob("*.py"))
    assert nodes and _bad(nodes, ("ems_dp.cli", "ems_dp.app")) == {}


def test_jobs_return_typed_results(tmp_path):
    from ems_dp.app import PlanResult, Setup, SimulationResult, plan_drive, simulate_plan
    from ems_dp.metrics import METRICS
    setup = Setup.load()
    drive = setup.drive(start=200, duration=60)
    res = plan_drive(setup, drive, 0.9, 0.88)
    assert isinstance(res, PlanResult) and res.plan.n_steps == 60 and res.summary()["status"] == "ok"
    sim = simulate_plan(setup, drive, res.plan)
    assert isinstance(sim, SimulationResult) and {m.key for m in METRICS} <= set(sim.metrics)
