"""Lookup tables against direct model evaluation, and the table cache's integrity checks."""
import numpy as np
import pytest
import yaml
from numba import njit

from ems_dp import model as M
from ems_dp.config import load_solver_config
from ems_dp.errors import CacheError
from ems_dp.tables import (build_tables, cache_path, load_or_build, load_tables_file, save_tables,
                           table_key)

from conftest import CONFIG


def _random_cells(tables, n, rng, hybrid):
    fin = np.isfinite(tables.fuel)
    fin[:, 0, :] = False
    sel = fin & ((tables.fuel > 0) if hybrid else (tables.fuel == 0))
    idx = np.argwhere(sel)
    return idx[rng.choice(len(idx), size=n, replace=False)]


@pytest.mark.parametrize("hybrid", [True, False])
def test_table_entries_match_the_model(tables, params, hybrid):
    rng = np.random.default_rng(7 if hybrid else 8)
    p = params
    for ip, iv, im in _random_cells(tables, 400, rng, hybrid):
        P, v = tables.power[ip], tables.speed[iv]
        g = int(tables.gear[ip, iv, im])
        ratio = p.ratios[g - 1]
        w = M.shaft_speed(v, ratio, p.r_wheel)
        t_req = M.request_torque(P / v * p.r_wheel, ratio, p.eta_trans)
        t_ice, t_em = float(tables.t_ice[ip, iv, im]), float(tables.t_em[ip, iv, im])
        de = (tables.m_min + im) * tables.energy_step + tables.e_shift[ip, iv]
        tmax = M.motor_torque_max(w, p)
        de_model = M.motor_battery_power(min(max(t_em, -tmax), tmax), w, p) * tables.dt  # float32 rounding
        assert de_model == pytest.approx(de, abs=2.0)   # J; torques are stored as float32
        if hybrid:
            assert t_ice + t_em == pytest.approx(t_req, abs=2e-3)
            assert 0.0 <= t_ice <= M.engine_torque_max(w, p) + 1e-3
            assert tables.fuel[ip, iv, im] == pytest.approx(M.engine_fuel_rate(t_ice, w, p) * tables.dt,
                                                            rel=1e-5)
        else:
            assert t_ice == 0.0
            if t_req >= 0:
                assert t_em == pytest.approx(t_req, abs=2e-3)
            else:
                assert t_req - 2e-3 <= t_em <= 0.0    # friction brakes take the rest


@njit(cache=True)
def _brute_force_fuel(P, v, de_target, dt, p, t_step, tol):
    """Least fuel over gears and a fine motor-torque scan with |dE - target| <= tol (J)."""
    best = np.inf
    for g in range(p.ratios.shape[0]):
        ratio = p.ratios[g]
        w = v / p.r_wheel * ratio
        tmax_m = M.motor_torque_max(w, p)
        if tmax_m < 0:
            continue
        t_req = M.request_torque(P / v * p.r_wheel, ratio, p.eta_trans)
        n = int(2 * tmax_m / t_step)
        tmax_e = M.engine_torque_max(w, p)
        for i in range(n + 1):
            tm = -tmax_m + i * t_step
            de = M.motor_battery_power(tm, w, p) * dt
            if not abs(de - de_target) <= tol:
                continue
            te = t_req - tm
            if t_req < 0 and t_req <= tm <= 0:
                f = 0.0                      # electric braking, friction takes the rest
            elif abs(te) < 1e-9:
                f = 0.0
            elif tmax_e >= 0 and 0 <= te <= tmax_e:
                f = M.engine_fuel_rate(te, w, p) * dt
            else:
                continue
            if f < best:
                best = f
    return best


def test_tables_are_optimal_against_brute_force(tables, params):
    rng = np.random.default_rng(3)
    fin = np.isfinite(tables.fuel)
    fin[:, 0, :] = False
    idx = np.argwhere(fin)
    for ip, iv, im in idx[rng.choice(len(idx), size=60, replace=False)]:
        P, v = tables.power[ip], tables.speed[iv]
        de = (tables.m_min + im) * tables.energy_step + tables.e_shift[ip, iv]
        bf = _brute_force_fuel(P, v, de, tables.dt, params, 0.02, 25.0)
        f = float(tables.fuel[ip, iv, im])
        # a brute-force scan may use up to 25 J more battery energy, worth < 3 mg of fuel
        assert bf >= f - 3e-6, (P, v, de)
        if f == 0.0 and np.isfinite(bf):
            assert bf == 0.0


def test_paper_grid_coverage(tables, params):
    # the table's power range covers what the drivetrain can do at the wheels, with margin
    feasible = np.isfinite(tables.fuel).any(axis=2)
    top = tables.power[np.flatnonzero(feasible.any(axis=1)).max()]
    assert top < tables.power[-1]
    # the lowest braking row is saturated regeneration at every speed (no electric edge is lost)
    assert np.all(tables.dedp[0, 1:] == 0.0)


def _tiny_solver(tmp_path):
    data = yaml.safe_load((CONFIG / "solver.yaml").read_text())
    data["tables"].update(power_min=-20000.0, power_max=20000.0, power_step=5000.0, speed_max_kmh=40.0,
                          speed_step_kmh=10.0)
    p = tmp_path / "solver.yaml"
    p.write_text(yaml.safe_dump(data))
    return load_solver_config(p)


def test_cache_round_trip_and_integrity(tmp_path, vehicle, params):
    solver = _tiny_solver(tmp_path)
    logs = []
    cache = tmp_path / "cache"
    t1 = load_or_build(vehicle, solver, params, cache_dir=cache, log=logs.append)
    assert any("built" in m for m in logs)
    path = cache_path(table_key(vehicle, solver), cache)
    assert path.exists()
    t2 = load_or_build(vehicle, solver, params, cache_dir=cache, log=logs.append)
    assert "loaded" in logs[-1]
    np.testing.assert_array_equal(t1.fuel, t2.fuel)
    np.testing.assert_array_equal(t1.e_shift, t2.e_shift)

    # corrupted bytes: detected, rebuilt (or refused)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2: len(raw) // 2 + 64] = b"\xff" * 64
    path.write_bytes(bytes(raw))
    with pytest.raises(CacheError):
        load_tables_file(path, t1.key)
    with pytest.raises(CacheError):
        load_or_build(vehicle, solver, params, cache_dir=cache, rebuild=False, log=logs.append)
    t3 = load_or_build(vehicle, solver, params, cache_dir=cache, log=logs.append)
    assert any("rebuilding" in m for m in logs)
    np.testing.assert_array_equal(t1.fuel, t3.fuel)

    # truncated file
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CacheError, match="corrupt or truncated"):
        load_tables_file(path, t1.key)

    # a valid file built for another configuration is refused
    save_tables(t1, path)
    with pytest.raises(CacheError, match="another configuration"):
        load_tables_file(path, "0" * 64)


def test_key_changes_with_config(tmp_path, vehicle, solver_cfg):
    from ems_dp.config import load_vehicle_config
    import shutil
    shutil.copytree(CONFIG / "maps", tmp_path / "maps")
    data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
    data["body"]["mass"] = 1500.0
    (tmp_path / "vehicle.yaml").write_text(yaml.safe_dump(data))
    other = load_vehicle_config(tmp_path / "vehicle.yaml")
    assert table_key(other, solver_cfg) != table_key(vehicle, solver_cfg)


def test_build_is_deterministic(tmp_path, params):
    solver = _tiny_solver(tmp_path)
    a = build_tables(params, solver)
    b = build_tables(params, solver)
    np.testing.assert_array_equal(a.fuel, b.fuel)
    np.testing.assert_array_equal(a.t_em, b.t_em)
