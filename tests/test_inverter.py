"""The inverter loss table (`inverter.losses: table`): added exactly to the motor map, energy balance from
shaft to battery, monotone, refused at load when damaged or too small."""
import math

import numpy as np
import pytest
from conftest import ROOT, vehicle_copy

from ems_dp.config import load_vehicle_config
from ems_dp.errors import ConfigError
from ems_dp.maps import load_inverter_loss, load_motor_map
from ems_dp.vehicle import model as M
from ems_dp.vehicle.params import build_params

TABLE = ROOT / "config" / "maps" / "inverter_loss_igbt_spwm.csv"


def _config(tmp_path, table=TABLE, edit=None):
    def change(data):
        data["inverter"].update(included_in_motor_map=False, losses="table", loss_table=str(table))
        if edit:
            edit(data)
    return load_vehicle_config(vehicle_copy(tmp_path, change))


def _bilinear(xs, ys, z, x, y):
    """Reference bilinear interpolation, one point (written apart from the package's)."""
    i = min(max(int(np.searchsorted(xs, x, side="right")) - 1, 0), len(xs) - 2)
    j = min(max(int(np.searchsorted(ys, y, side="right")) - 1, 0), len(ys) - 2)
    f, g = (x - xs[i]) / (xs[i + 1] - xs[i]), (y - ys[j]) / (ys[j + 1] - ys[j])
    return ((1 - f) * (1 - g) * z[i, j] + f * (1 - g) * z[i + 1, j] + (1 - f) * g * z[i, j + 1]
            + f * g * z[i + 1, j + 1])


def _write_table(path, speeds, torques, loss):
    lines = ["# test table", "speed_rad_s," + ",".join(f"loss_w@{float(t)!r}nm" for t in torques)]
    lines += [f"{float(w)!r}," + ",".join(f"{float(x)!r}" for x in row) for w, row in zip(speeds, loss)]
    path.write_text("\n".join(lines) + "\n")


def _offgrid_table(path):
    """A table on its own grid (not the motor map's): a smooth loss, 0 .. 700 rad/s x 0 .. 450 N m."""
    speeds, torques = np.linspace(0.0, 700.0, 23), np.linspace(0.0, 450.0, 11)
    w, t = np.meshgrid(speeds, torques, indexing="ij")
    _write_table(path, speeds, torques, 30.0 + 0.9 * t + 4e-3 * t * t + 0.5 * w)
    return path


@pytest.mark.parametrize("which", ["shipped", "offgrid"])
def test_the_drive_loss_is_motor_plus_inverter_everywhere(tmp_path, which):
    table = TABLE if which == "shipped" else _offgrid_table(tmp_path / "inv.csv")
    cfg = _config(tmp_path, table)
    p, mm = build_params(cfg), load_motor_map(cfg)
    inv = load_inverter_loss(cfg, mm)
    assert p.eta_inv == 1.0                     # the table replaces the constant, never on top of it
    rng = np.random.default_rng(3)
    w = np.concatenate([rng.uniform(0.0, cfg["motor"]["speed_max"], 3000), mm.speed, inv.speed[:5]])
    t = np.concatenate([rng.uniform(-400.0, 400.0, 3000), -mm.torque[:w.size - 3000], inv.torque[:5]])
    for ww, tt in zip(w, t):
        ref = (_bilinear(mm.speed, mm.torque, mm.loss, ww, abs(tt))
               + _bilinear(inv.speed, inv.torque, inv.loss, ww, abs(tt)))
        assert M.motor_loss(tt, ww, p) == pytest.approx(ref, rel=1e-12, abs=1e-9)
    if which == "shipped":                      # on the motor map's own axes: no point added online
        assert p.mot_w.shape == mm.speed.shape and p.mot_t.shape == mm.torque.shape
    else:
        assert p.mot_w.size == np.union1d(mm.speed, inv.speed[inv.speed < mm.speed[-1]]).size


def test_energy_balance_from_the_shaft_to_the_cells(tmp_path):
    """Battery chemical power = shaft power + motor loss + inverter loss + I^2 R, both directions of power."""
    cfg = _config(tmp_path)
    p, mm = build_params(cfg), load_motor_map(cfg)
    inv = load_inverter_loss(cfg, mm)
    v0, r = cfg["battery"]["open_circuit_voltage"], cfg["battery"]["internal_resistance"]
    rng = np.random.default_rng(5)
    checked = 0
    i_dis, i_chg = cfg["battery"]["current_max_discharge"], cfg["battery"]["current_max_charge"]
    for _ in range(2000):
        w = rng.uniform(1.0, 620.0)
        t = rng.uniform(-1.0, 1.0) * M.motor_torque_max(w, p)
        pb = M.motor_battery_power(t, w, p, M.battery_at(0.0, p))
        p_dc = t * w + _bilinear(mm.speed, mm.torque, mm.loss, w, abs(t)) + _bilinear(
            inv.speed, inv.torque, inv.loss, w, abs(t))
        # the cells' current for p_dc at the terminals: V0 I - R I^2 = p_dc (the root of the smaller |I|)
        disc = v0 * v0 - 4.0 * r * p_dc
        i = (v0 - math.sqrt(disc)) / (2.0 * r) if disc >= 0.0 else math.inf
        if not math.isfinite(pb):                   # refused only beyond a current limit
            assert i > i_dis or i < -i_chg
            continue
        assert pb == pytest.approx(v0 * i, rel=1e-9, abs=1e-6)
        assert pb - (pb / v0) ** 2 * r == pytest.approx(p_dc, rel=1e-9, abs=1e-6)
        checked += 1
    assert checked > 1500


def test_the_drive_loss_rises_with_torque_at_every_speed(tmp_path):
    p = build_params(_config(tmp_path))
    assert np.all(np.diff(p.mot_loss, axis=1) >= 0.0)
    base = build_params(load_vehicle_config())
    assert np.all(p.mot_loss > base.mot_loss)       # the inverter never loses nothing (gate drive)


def test_the_shipped_table_is_a_plausible_inverter():
    """Where the motor delivers 10-80 kW: 90-98.6 % efficient, 97-98 % typical (a 300 V IGBT inverter; the
    lowest at low speed and high torque, where the current is high and the voltage low)."""
    cfg = load_vehicle_config()
    inv = load_inverter_loss(cfg, load_motor_map(cfg))
    w, t = np.meshgrid(inv.speed, inv.torque, indexing="ij")
    shaft = w * t
    ok = (shaft > 10e3) & (shaft <= cfg["motor"]["power_max"])
    eff = shaft[ok] / (shaft[ok] + inv.loss[ok])
    assert 0.89 < eff.min() and eff.max() < 0.99 and 0.97 < np.median(eff) < 0.98


@pytest.mark.parametrize("damage, needle", [
    ("falls", "falls as torque rises"),
    ("short_speed", "covers"),
    ("short_torque", "covers"),
    ("negative", "negative"),
    ("nan", "NaN"),
    ("axis", "start at 0"),
    ("header", "speed_rad_s"),
])
def test_a_damaged_table_is_refused_at_load(tmp_path, damage, needle):
    speeds, torques = np.linspace(0.0, 640.0, 9), np.linspace(0.0, 400.0, 5)
    loss = 20.0 + np.outer(np.ones(9), torques) * 3.0
    if damage == "falls":
        loss[4, 3] = loss[4, 2] - 1.0
    elif damage == "short_speed":
        speeds = np.linspace(0.0, 500.0, 9)
    elif damage == "short_torque":
        torques = np.linspace(0.0, 300.0, 5)
    elif damage == "negative":
        loss[2, 0] = -1.0
    elif damage == "nan":
        loss[2, 2] = np.nan
    elif damage == "axis":
        speeds = speeds + 10.0
    path = tmp_path / "inv.csv"
    _write_table(path, speeds, torques, loss)
    if damage == "header":
        path.write_text(path.read_text().replace("speed_rad_s", "rpm"))
    with pytest.raises(ConfigError, match=needle):
        build_params(_config(tmp_path, path))


def test_the_table_is_read_only_when_chosen(tmp_path):
    """In the motor map (the default) or a constant: the table file is not read, nor in the cache key."""
    from ems_dp.config import config_hash, load_solver_config
    missing = tmp_path / "absent.csv"
    for edit in (lambda d: d["inverter"].update(included_in_motor_map=True),
                 lambda d: d["inverter"].update(losses="efficiency")):
        cfg = _config(tmp_path, missing, edit)
        assert build_params(cfg).mot_loss.shape == load_motor_map(cfg).loss.shape
        config_hash(cfg, load_solver_config())
    with pytest.raises(ConfigError, match="absent.csv"):
        build_params(_config(tmp_path, missing))
