"""Drives: loading, validation of bad input, slope derivation over distance, segments."""
import numpy as np
import pytest
from conftest import CYCLES

from ems_dp.errors import DriveError
from ems_dp.vehicle.route import cut_segment, load_drive, make_drive


def _csv(tmp_path, text, name="d.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_drives_load(vail):
    assert vail.n_steps == 5905  # 5906 samples
    assert vail.distance == pytest.approx(139e3, rel=0.01)
    seg = vail.segment(0, 1903)
    assert seg.n_steps == 1903
    assert seg.distance == pytest.approx(33.0e3, rel=0.01)
    for name in ("udds", "hwfet", "wltc_class3b"):
        d = load_drive(CYCLES / f"{name}.csv")
        assert np.all(d.sin_slope == 0)


def test_slope_recovered_from_noisy_quantised_elevation():
    rng = np.random.default_rng(0)
    n = 2000
    t = np.arange(n, dtype=float)
    v = np.full(n, 20.0)
    v[:50] = np.linspace(0, 20, 50)
    dist = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]))])
    true_grade = np.where(dist < 15000, 0.04, -0.02)
    h_true = np.concatenate([[0], np.cumsum(true_grade[1:] * np.diff(dist))])
    h_meas = np.round((h_true + rng.normal(0, 0.6, n)) / 0.19) * 0.19  # noise + 0.19 m quantisation
    d = make_drive(t, v, elevation=2500 + h_meas)
    far = np.abs(dist - 15000) > 500
    err = np.abs(d.sin_slope - true_grade)[far & (dist > 500) & (dist < dist[-1] - 500)]
    assert err.max() < 0.0075   # ~4 sigma of a 300 m least-squares slope with 0.6 m noise
    # raw 1 s differences would be useless: noise of ~0.9 m per 20 m
    raw = np.diff(h_meas) / np.maximum(np.diff(dist), 1e-9)
    assert np.std(raw - true_grade[1:]) > 0.02


def test_slope_integral_matches_elevation_change(vail):
    seg = vail.segment(0, 1903)
    ds = np.diff(np.concatenate([[0], np.cumsum(0.5 * (seg.speed[1:] + seg.speed[:-1]))]))
    climb = np.sum(0.5 * (seg.sin_slope[1:] + seg.sin_slope[:-1]) * ds)
    assert climb == pytest.approx(seg.elevation[-1] - seg.elevation[0], abs=15.0)
    # I-70 grades are within about +-7 %; the barometric record has short steeper bumps
    assert np.abs(seg.sin_slope).max() < 0.10


@pytest.mark.parametrize("text, needle", [
    ("time_s,speed\n0,1\n1,2\n", "missing column 'speed_mps'"),
    ("time_s,speed_mps\n0,1\n1,abc\n", "row 2: speed_mps is not a number"),
    ("time_s,speed_mps\n0,1\n1,nan\n", "row 2: speed_mps is not finite"),
    ("time_s,speed_mps\n0,1\n1,inf\n", "row 2: speed_mps is not finite"),
    ("time_s,speed_mps\n0,1\n1,-2\n", "row 2: speed_mps is negative"),
    ("time_s,speed_mps\n0,1\n2,2\n1,2\n", "row 3: time_s does not increase"),
    ("time_s,speed_mps\n0,1\n1,2\n3,2\n", "row 3: time step 2 s differs"),
    ("time_s,speed_mps\n0,1\n1,2,3\n", "row 2 has 3 fields"),
    ("time_s,speed_mps\n0,1\n", "at least 2 samples"),
    ("", "no header"),
    ("time_s,speed_mps,grade\n0,1,0\n1,1,0.9\n", "grade must be finite and within"),
])
def test_bad_drive_files(tmp_path, text, needle):
    with pytest.raises(DriveError) as ei:
        load_drive(_csv(tmp_path, text))
    assert needle in str(ei.value)
    assert "\n" not in str(ei.value)


def test_missing_file(tmp_path):
    with pytest.raises(DriveError, match="cannot read drive file"):
        load_drive(tmp_path / "nope.csv")


def test_segments(vail):
    s = cut_segment(vail, 100, 50)
    assert s.n_steps == 50 and s.time[0] == 0
    assert s.speed[0] == vail.speed[100]
    with pytest.raises(DriveError, match="beyond the drive"):
        cut_segment(vail, 5000, 2000)
    with pytest.raises(DriveError, match="beyond the drive"):
        cut_segment(vail, 6000)
    with pytest.raises(DriveError, match="must be finite and > 0"):
        cut_segment(vail, 0, -5)
    with pytest.raises(DriveError, match="not on the 1 s time grid"):
        cut_segment(vail, 0.5, 10)


def test_timestep_must_match_solver(tmp_path):
    p = _csv(tmp_path, "time_s,speed_mps\n0,1\n2,2\n4,2\n")
    with pytest.raises(DriveError, match="solver grid needs 1 s"):
        load_drive(p, dt_expected=1.0)
