"""Lookup tables against direct model evaluation, and the table cache's integrity checks."""
import numpy as np
import pytest
import yaml
from conftest import CONFIG
from numba import njit

from ems_dp.config import load_solver_config
from ems_dp.errors import CacheError
from ems_dp.solvers.ltdp.table_cache import cache_path, load_or_build, load_tables_file, save_tables, table_key
from ems_dp.solvers.ltdp.tables import build_tables
from ems_dp.vehicle import model as M


def _cell_fuel(tables, params, ir, ip, iv, im, g):
    """Exact engine-on fuel (kg) of gear g at a table cell's air density, P, v and dE."""
    n = 2 * params.mot_t.shape[0] - 1
    tk, pk = np.empty(n), np.empty(n)
    de = (tables.m_min + im) * tables.energy_step
    return M.hybrid_point(tables.power[ip], tables.speed[iv], g - 1, de, tables.dt, tables.air_density[ir], params,
                          M.battery_at(0.0, params), tk, pk)[0]


def test_table_gears_are_the_best_engine_on_gear(tables, params):
    rng = np.random.default_rng(7)
    idx = np.argwhere(tables.gear > 0)
    for ir, ip, iv, im in idx[rng.choice(len(idx), size=300, replace=False)]:
        g = int(tables.gear[ir, ip, iv, im])
        f = _cell_fuel(tables, params, ir, ip, iv, im, g)
        assert np.isfinite(f)
        others = [_cell_fuel(tables, params, ir, ip, iv, im, h) for h in range(1, len(params.ratios) + 1)]
        assert f <= min(others) * (1 + 1e-9)
    # and cells without a gear have no engine-on split in any gear
    empty = np.argwhere((tables.gear == 0) & (np.arange(tables.n_m) > 3)[None, None, None, :])
    empty = empty[empty[:, 2] > 0]
    for ir, ip, iv, im in empty[rng.choice(len(empty), size=200, replace=False)]:
        assert all(not np.isfinite(_cell_fuel(tables, params, ir, ip, iv, im, h))
                   for h in range(1, len(params.ratios) + 1))


def test_tables_have_a_row_per_elevation_where_the_full_load_falls(tables, params):
    """With the engine derated by air density, each elevation row is built at its own density, and thin
    air removes engine-on edges near full load (fewer feasible cells and gears at 5000 m than at 0 m)."""
    rho = tables.air_density
    assert len(rho) == 6 and rho[0] == pytest.approx(params.eng_rho_ref) and np.all(np.diff(rho) < 0)
    assert rho[3] == pytest.approx(M.air_density(3000.0, params))
    on = (tables.gear > 0).sum(axis=(1, 2, 3))
    assert np.all(np.diff(on) < 0)
    assert tables.feasible[-1].sum() < tables.feasible[0].sum()


@njit(cache=True)
def _brute_force_fuel(P, v, rho, de_target, dt, p, t_step, tol):
    """Least engine-on fuel over gears and a fine motor-torque scan with |dE - target| <= tol (J)."""
    best = np.inf
    for g in range(p.ratios.shape[0]):
        ratio = p.ratios[g]
        w = v / p.r_wheel * ratio
        tmax_m = M.motor_torque_max(w, p)
        tmax_e = M.engine_torque_max(w, rho, p)
        if tmax_m < 0 or tmax_e < 0:
            continue
        t_req = M.request_torque(P / v * p.r_wheel, ratio, p.eta_trans)
        n = int(2 * tmax_m / t_step)
        for i in range(n + 1):
            tm = -tmax_m + i * t_step
            de = M.motor_battery_power(tm, w, p, M.battery_at(0.0, p)) * dt
            if not abs(de - de_target) <= tol:
                continue
            te = t_req - tm
            if 0 <= te <= tmax_e:
                f = M.engine_fuel_rate(te, w, rho, p) * dt
                if f < best:
                    best = f
    return best


def test_tables_are_optimal_against_brute_force(tables, params):
    rng = np.random.default_rng(3)
    idx = np.argwhere(tables.gear > 0)
    idx = idx[idx[:, 2] > 0]
    for ir, ip, iv, im in idx[rng.choice(len(idx), size=60, replace=False)]:
        P, v = tables.power[ip], tables.speed[iv]
        de = (tables.m_min + im) * tables.energy_step
        bf = _brute_force_fuel(P, v, tables.air_density[ir], de, tables.dt, params, 0.004, 4.0)
        f = _cell_fuel(tables, params, ir, ip, iv, im, int(tables.gear[ir, ip, iv, im]))
        # a brute-force scan may use up to 4 J more battery energy, worth < 1 mg of fuel
        assert bf >= f - 1e-6, (P, v, de)


def test_paper_grid_coverage(tables, params):
    # the table's power range covers what the drivetrain can do at the wheels, with margin
    top = tables.power[np.flatnonzero(tables.feasible[0].any(axis=1)).max()]
    assert top < tables.power[-1]
    # braking below the lowest row is friction only: the electric edges are computed online anyway,
    # and every moving speed row is feasible at the lowest power
    assert tables.feasible[:, 0, 1:].all()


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
    np.testing.assert_array_equal(t1.gear, t2.gear)
    np.testing.assert_array_equal(t1.feasible, t2.feasible)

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
    np.testing.assert_array_equal(t1.gear, t3.gear)

    # truncated file
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(CacheError, match="corrupt or truncated"):
        load_tables_file(path, t1.key)

    # a valid file built for another configuration is refused
    save_tables(t1, path)
    with pytest.raises(CacheError, match="another configuration"):
        load_tables_file(path, "0" * 64)


def test_key_changes_with_config(tmp_path, vehicle, solver_cfg):
    import shutil

    from ems_dp.config import load_vehicle_config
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
    np.testing.assert_array_equal(a.gear, b.gear)
    np.testing.assert_array_equal(a.feasible, b.feasible)
