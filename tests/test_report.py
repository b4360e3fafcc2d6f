"""`ems-dp report`: the figures are drawn from the real data (files, sizes, the ranges on the axes)."""
import json

import pytest
import yaml
from conftest import CONFIG, ROOT, VAIL

from ems_dp.cli import main
from ems_dp.recording.replay import load_recording

SAMPLE = ROOT / "bags" / "vail_to_golden_1903s"


pytestmark = pytest.mark.long     # a report runs the standard DP and draws every figure


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    # the reference DP on the paper's 1 kJ grid: these tests check the figures, not its accuracy (the
    # tables do not depend on this section, so they come from the shared cache)
    solver = yaml.safe_load((CONFIG / "solver.yaml").read_text())
    solver["dp"]["energy_step"] = 1000.0
    (out / "solver.yaml").write_text(yaml.safe_dump(solver))
    assert main(["report", "--cycle", str(VAIL), "--duration", "1903", "--bag", str(SAMPLE), "--compare",
                 "--solver-config", str(out / "solver.yaml"), "--out", str(out / "report"), "--json"]) == 0
    out = out / "report"
    return out, json.loads((out / "figures.json").read_text())


def test_files_exist_and_are_not_empty(report):
    out, figs = report
    assert set(figs) == {"drive", "soc", "torques", "operating_points", "closed_loop"}
    for f in figs.values():
        p = out / f["path"].split("/")[-1]
        assert p.stat().st_size > 10_000
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "index.html").read_text()
    assert page.count("data:image/png;base64,") == 5          # self-contained
    assert "Table III" in page and "Table IV" in page and "improvement factor" in page


def test_axes_carry_the_data_ranges(report, vail):
    out, figs = report
    seg = vail.segment(0, 1903)
    d = figs["drive"]
    assert d["speed_time"]["xlim"][0] <= 0 and d["speed_time"]["xlim"][1] >= 1903
    assert d["speed_time"]["ylim"][1] >= seg.speed.max() * 3.6
    lo, hi = d["elevation_time"]["ylim"]
    assert lo <= seg.elevation.min() and hi >= seg.elevation.max()
    assert d["speed_distance"]["xlim"][1] >= seg.distance / 1e3
    # what is drawn: the trace itself, and each strategy's SOC from 0.9 to the recorded / planned end
    spd = d["speed_time"]["data"][0]
    assert spd["n"] == seg.speed.size and spd["y"][3] == pytest.approx(seg.speed.max() * 3.6)
    assert spd["x"] == pytest.approx([0.0, 1903.0])
    s = figs["soc"]
    assert s["lines"] == 4                                      # standard, LT-DP, closed loop, target
    assert s["ylim"][0] <= 0.3 and s["ylim"][1] >= 0.9
    soc = {ln["label"]: ln for ln in s["data"]}
    assert set(soc) == {"standard DP", "LT-DP", "closed loop", "target 0.3"}
    for name in ("standard DP", "LT-DP"):
        assert soc[name]["y"][0] == pytest.approx(0.9) and soc[name]["y"][1] == pytest.approx(0.3, abs=2e-3)
        assert soc[name]["n"] == seg.speed.size
    assert soc["target 0.3"]["y"][2] == soc["target 0.3"]["y"][3] == 0.3
    t = figs["torques"]
    assert t["t_em"]["ylim"][0] < -50 and t["t_ice"]["ylim"][1] > 60
    assert t["gear"]["ylim"][1] >= 7
    e = figs["operating_points"]["engine"]
    assert e["xlim"][0] <= 1000 and e["xlim"][1] >= 5000
    c = figs["closed_loop"]
    rec = load_recording(SAMPLE)
    assert c["fallback_steps"] == 0
    assert c["plans"]["ylim"][1] >= len(rec.plans)
    # the closed-loop table names its figures and their units, with the recording's values
    loop = (out / "index.html").read_text().split("<h2>Closed loop</h2>", 1)[1].split("</table>", 1)[0]
    from ems_dp.recording.replay import summarize
    sm = summarize(rec)
    assert soc["closed loop"]["y"][1] == pytest.approx(sm["soc_final"], abs=1e-6)
    assert f"<td>final SOC</td><td>{sm['soc_final']:.4g}</td><td>-</td>" in loop, loop
    assert f"<td>steps driven</td><td>{sm['steps']}</td>" in loop
    assert "soc_final" not in loop and "_ms" not in loop


def test_bag_only_report_and_mismatch(tmp_path, capsys):
    assert main(["report", "--bag", str(SAMPLE), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    figs = json.loads((tmp_path / "r" / "figures.json").read_text())
    assert "closed_loop" in figs and "soc" in figs
    code = main(["report", "--bag", str(SAMPLE), "--compare", "--duration", "100", "--out", str(tmp_path / "x"),
                 "--quiet"])
    assert code == 2 and "longer than the drive" in capsys.readouterr().err
