"""Mutated input files (issue 23.1): vehicle and solver YAML, the maps they name, drive CSVs and batch
manifests, mutated by hypothesis (values swapped for NaN / inf / huge / negative / wrong types, lines
dropped, duplicated or cut, bytes flipped). Each load either works or raises the package's EmsDpError
(the CLI's one-line `ems-dp: error:`), never another exception. Reproducible: hypothesis's seed is
derandomised per test, or EMS_DP_FUZZ_SEED=n (with EMS_DP_FUZZ_EXAMPLES=N for a longer run); a failure
prints the mutated text."""
from __future__ import annotations

import os
import re
import shutil

import pytest
from conftest import CONFIG, CYCLES, ROOT
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from ems_dp.errors import EmsDpError

pytestmark = pytest.mark.long       # ~20 s of loads; make test runs it

# EMS_DP_FUZZ_EXAMPLES=5000 EMS_DP_FUZZ_SEED=n: a longer, differently seeded run
_SEED = os.environ.get("EMS_DP_FUZZ_SEED")
SETTINGS = settings(max_examples=int(os.environ.get("EMS_DP_FUZZ_EXAMPLES", 150)), deadline=None, database=None,
                    derandomize=_SEED is None,
                    phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))


def FUZZ(test):
    test = SETTINGS(test)
    return seed(int(_SEED))(test) if _SEED is not None else test

# values a hostile or careless file may hold where a number, name or path belongs
TOKENS = ["nan", ".nan", "inf", "-.inf", "1e400", "-1", "0", "-0.0", "1e-300", "99999999999999999999", "true",
          "null", "~", "''", "'x'", "[]", "{}", "[1, 2]", "{a: 1}", "/nonexistent/file.csv", "0x10", "1_000",
          "'1.5'", "\"\\u0000\"", "&a 1", "*a", "!!binary aGVsbG8=", "!!python/object:os.system x"]


@st.composite
def mutated(draw, text: str, numeric_only: bool = False):
    """`text` with one to three mutations."""
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["value", "value", "value", "drop", "dup", "cut", "flip", "indent"]))
        if not lines:
            break
        i = draw(st.integers(0, len(lines) - 1))
        line = lines[i]
        if kind == "value":
            m = re.search(r"(:\s*|,\s*|^\s*-\s*)([^\s#,\]]+)", line) if not numeric_only else \
                re.search(r"(^|,)\s*(-?[0-9.eE+-]+)", line)
            tok = draw(st.sampled_from(TOKENS) | st.floats(allow_nan=True, allow_infinity=True).map(repr)
                       | st.text(max_size=8))
            if m:
                lines[i] = line[:m.start(2)] + tok + line[m.end(2):]
        elif kind == "drop":
            del lines[i]
        elif kind == "dup":
            lines.insert(i, line)
        elif kind == "cut":
            lines = lines[:i] + [line[: draw(st.integers(0, len(line)))]]
        elif kind == "flip" and line:
            j = draw(st.integers(0, len(line) - 1))
            lines[i] = line[:j] + chr(ord(line[j]) ^ (1 << draw(st.integers(0, 6)))) + line[j + 1:]
        elif kind == "indent":
            lines[i] = " " * draw(st.integers(1, 5)) + line
    return "\n".join(lines) + "\n"


def _load_ok_or_named(fn, *args):
    try:
        fn(*args)
    except EmsDpError as exc:
        assert str(exc).strip(), "an error without a message"


@pytest.fixture(scope="module")
def config_copy(tmp_path_factory):
    d = tmp_path_factory.mktemp("cfg")
    shutil.copytree(CONFIG, d / "config")
    return d / "config"


def _vehicle_pipeline(path):
    from ems_dp.config import load_vehicle_config
    from ems_dp.vehicle.params import build_params
    build_params(load_vehicle_config(path))


@FUZZ
@given(data=st.data())
def test_mutated_vehicle_yaml_loads_or_names_the_error(config_copy, data):
    text = data.draw(mutated((CONFIG / "vehicle.yaml").read_text()))
    (config_copy / "vehicle.yaml").write_text(text, errors="surrogateescape")
    _load_ok_or_named(_vehicle_pipeline, config_copy / "vehicle.yaml")


@FUZZ
@given(data=st.data())
def test_mutated_maps_load_or_name_the_error(config_copy, data):
    (config_copy / "vehicle.yaml").write_text((CONFIG / "vehicle.yaml").read_text())
    name = data.draw(st.sampled_from(["engine_honda_insight_1l0_fuel.csv", "motor_pm58_efficiency.csv",
                                      "transmission_loss_vw.csv"]))
    text = data.draw(mutated((CONFIG / "maps" / name).read_text(), numeric_only=True))
    (config_copy / "maps" / name).write_text(text, errors="surrogateescape")
    try:
        # the transmission table is used by the vehicle that selects it
        if name.startswith("transmission"):
            import yaml
            v = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
            v["transmission"]["losses"] = "table"
            (config_copy / "vehicle.yaml").write_text(yaml.safe_dump(v))
        _load_ok_or_named(_vehicle_pipeline, config_copy / "vehicle.yaml")
    finally:
        shutil.copy(CONFIG / "maps" / name, config_copy / "maps" / name)


@FUZZ
@given(data=st.data())
def test_mutated_solver_yaml_loads_or_names_the_error(tmp_path_factory, data):
    from ems_dp.config import load_solver_config
    p = tmp_path_factory.getbasetemp() / "solver_fuzz.yaml"
    p.write_text(data.draw(mutated((CONFIG / "solver.yaml").read_text())), errors="surrogateescape")
    _load_ok_or_named(load_solver_config, p)


@FUZZ
@given(data=st.data())
def test_mutated_drive_csv_loads_or_names_the_error(tmp_path_factory, data):
    from ems_dp.vehicle.route import load_drive
    src = data.draw(st.sampled_from(["udds.csv", "vail_to_golden_i70.csv"]))
    lines = (CYCLES / src).read_text().splitlines()[:150]      # the header and the first samples
    p = tmp_path_factory.getbasetemp() / "drive_fuzz.csv"
    p.write_text(data.draw(mutated("\n".join(lines), numeric_only=data.draw(st.booleans()))),
                 errors="surrogateescape")
    _load_ok_or_named(load_drive, p)


@FUZZ
@given(data=st.data())
def test_mutated_batch_manifest_loads_or_names_the_error(tmp_path_factory, data):
    from ems_dp.app.batch import load_manifest
    d = tmp_path_factory.getbasetemp() / "bench"
    if not d.exists():
        shutil.copytree(ROOT / "benchmarks", d, ignore=shutil.ignore_patterns("*.py", "__pycache__"))
        shutil.copytree(ROOT / "data", d.parent / "data", dirs_exist_ok=True)
        shutil.copytree(CONFIG, d.parent / "config", dirs_exist_ok=True)
    p = d / "manifest_fuzz.yaml"
    p.write_text(data.draw(mutated((ROOT / "benchmarks" / "batch_two_vehicles.yaml").read_text())),
                 errors="surrogateescape")
    _load_ok_or_named(load_manifest, p)


def test_the_unmutated_files_load(tmp_path):
    """The fuzz tests' baseline: the originals load (a mutation that breaks nothing must pass)."""
    from ems_dp.app.batch import load_manifest
    from ems_dp.config import load_solver_config
    from ems_dp.vehicle.route import load_drive
    _vehicle_pipeline(CONFIG / "vehicle.yaml")
    load_solver_config(CONFIG / "solver.yaml")
    load_drive(CYCLES / "udds.csv")
    assert len(load_manifest(ROOT / "benchmarks" / "batch_two_vehicles.yaml").variants) == 2
