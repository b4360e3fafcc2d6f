"""The shipped sample bag: readable, summarised, and replayed to identical set-points."""

import pytest
from conftest import ROOT

from ems_dp.cli import main
from ems_dp.recording.replay import load_recording, replay, summarize
from ems_dp.solvers.ltdp.solver import LookupDP

SAMPLE = ROOT / "bags" / "vail_to_golden_1903s"


def test_sample_bag_is_small_and_complete():
    size = sum(p.stat().st_size for p in SAMPLE.iterdir())
    assert size < 5e6
    s = summarize(load_recording(SAMPLE))
    assert s["steps"] == 1903 and s["finished"]
    assert s["fallback_steps"] == 0
    assert s["messages"]["/ems/plan"] == s["replans"] >= 2


def test_replay_reproduces_the_recorded_setpoints(tables, params, solver_cfg):
    out = replay(load_recording(SAMPLE), LookupDP.from_config(tables, params, solver_cfg))
    assert out.setpoints_compared >= 1903
    assert out.identical, out


def test_replay_cli(capsys):
    assert main(["replay", str(SAMPLE), "--quiet"]) == 0
    assert "identical to the recording" in capsys.readouterr().out
    assert main(["replay", str(SAMPLE), "--resimulate", "--soc-final", "0.35", "--quiet", "--json"]) == 0
    import json
    d = json.loads(capsys.readouterr().out)
    assert d["resimulated"]["soc_final"] == pytest.approx(0.35, abs=0.01)
    assert d["recorded"]["soc_final"] == pytest.approx(0.30, abs=0.01)


def test_replay_bad_bag(tmp_path, capsys):
    assert main(["replay", str(tmp_path), "--quiet"]) == 2
    assert "cannot read bag" in capsys.readouterr().err
