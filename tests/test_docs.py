"""The README documents every node's parameters: each parameter a node declares has a row in that node's
table, and each row names a declared parameter (the tables cannot drift from the code)."""
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NODES = {"ems_planner": "planner_node.py", "ems_powertrain_sim": "powertrain_sim_node.py",
         "ems_route_provider": "route_provider_node.py", "ems_recorder": "recorder_node.py"}
CONFIG_PARAMS = {"vehicle_config", "physics_preset", "solver_config"}


def declared(module: str) -> set[str]:
    """Names passed to dp("...") (the node's declarer) plus the shared config parameters."""
    tree = ast.parse((ROOT / "src" / "ems_dp" / "ros" / module).read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            if node.func.id == "dp" and node.args and isinstance(node.args[0], ast.Constant):
                names.add(node.args[0].value)
            if node.func.id == "declare_config_params":
                names |= CONFIG_PARAMS
    return names


def documented(node: str) -> set[str]:
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"\*\*`{node}`\*\*(.*?)(?=\n\*\*`ems_|\n### |\n## )", text, re.S)
    assert m, f"README has no section for {node}"
    rows = [line for line in m.group(1).splitlines() if line.startswith("| `")]
    return {name for row in rows for name in re.findall(r"`(\w+)`", row.split("|")[1])}


@pytest.mark.parametrize("node", sorted(NODES))
def test_readme_documents_every_parameter(node):
    code = declared(NODES[node]) | ({"use_sim_time"} if node in ("ems_planner", "ems_route_provider") else set())
    assert len(code) > 3
    assert documented(node) == code
