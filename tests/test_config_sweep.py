"""Configuration values at the edges of their declared ranges work or are refused where they are loaded
(benchmarks/config_sweep.py sweeps every field; this runs the fields where values were found that did
neither, and the grids)."""
import sys

import pytest
from conftest import ROOT

sys.path.insert(0, str(ROOT / "benchmarks"))
import config_sweep  # noqa: E402

FIELDS = [    # (dp.energy_step: test_solvers::test_standard_dp_on_a_coarse_grid...)
    ("solver", "tables.speed_max_kmh"), ("vehicle", "motor.efficiency_placeholder"), ("vehicle", "body.mass"),
]


@pytest.mark.long
@pytest.mark.parametrize("kind, path", FIELDS)
def test_edges_of_the_declared_range_work_or_are_refused_at_load(tmp_path, kind, path):
    lo, hi = next((lo, hi) for p, lo, hi in config_sweep.fields(config_sweep.SCHEMAS[kind]) if p == path)
    for value in (lo, hi):
        out = config_sweep.run_one(kind, path, value, tmp_path)
        assert not out.startswith("FINDING"), (path, value, out)
