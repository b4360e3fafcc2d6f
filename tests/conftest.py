"""Shared fixtures: the shipped configuration, its tables (built once per session in a temp cache)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

import ems_dp  # noqa: F401 - first, so that numba's cache is the source-keyed one (ems_dp/__init__.py)

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
CYCLES = ROOT / "data" / "cycles"
VAIL = CYCLES / "vail_to_golden_i70.csv"
# vehicle.yaml fields that name a file, relative to the file's folder
VEHICLE_FILES = (("engine", "map"), ("motor", "map"), ("transmission", "loss_table"), ("inverter", "loss_table"),
                 ("battery", "cell_table"))


def vehicle_copy(tmp_path, edit=None) -> Path:
    """A copy of the shipped vehicle.yaml in tmp_path, its file names made absolute, changed by edit(data)."""
    import yaml
    data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
    for sec, key in VEHICLE_FILES:
        data[sec][key] = str(CONFIG / data[sec][key])
    if edit:
        edit(data)
    path = tmp_path / "vehicle.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def pytest_addoption(parser):
    parser.addoption("--all", action="store_true",
                     help="also run the tests marked long and cluster (make test does; plain pytest skips them)")


def pytest_collection_modifyitems(config, items):
    """Tests marked long or cluster run with --all, or when -m names the marker."""
    expr = config.getoption("-m") or ""
    if config.getoption("--all") or "long" in expr or "cluster" in expr:
        return
    skip = pytest.mark.skip(reason="long / cluster: run with --all (make test does)")
    for item in items:
        if item.get_closest_marker("long") or item.get_closest_marker("cluster"):
            item.add_marker(skip)



@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("table_cache")
    old = os.environ.get("EMS_DP_CACHE_DIR")
    os.environ["EMS_DP_CACHE_DIR"] = str(d)
    yield d
    if old is None:
        os.environ.pop("EMS_DP_CACHE_DIR", None)
    else:
        os.environ["EMS_DP_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def vehicle():
    from ems_dp.config import load_vehicle_config
    return load_vehicle_config(CONFIG / "vehicle.yaml")


@pytest.fixture(scope="session")
def solver_cfg():
    from ems_dp.config import load_solver_config
    return load_solver_config(CONFIG / "solver.yaml")


@pytest.fixture(scope="session")
def params(vehicle):
    from ems_dp.vehicle.params import build_params
    return build_params(vehicle)


@pytest.fixture(scope="session")
def tables(vehicle, solver_cfg, params, _cache_dir):
    from ems_dp.solvers.ltdp.table_cache import load_or_build
    return load_or_build(vehicle, solver_cfg, params, cache_dir=_cache_dir, log=lambda m: None)


@pytest.fixture(scope="session")
def vail():
    from ems_dp.vehicle.route import load_drive
    return load_drive(VAIL)
