"""Physics of the backward model: road load, drivetrain, battery inversions, energy balances."""
import math

import numpy as np
import pytest

from ems_dp.vehicle import model as M
from ems_dp.vehicle import params as P
from ems_dp.vehicle.params import AIR_CONSTANT, Params


def test_road_force_terms(params):
    p = params
    rho = 1.1
    # flat, steady: rolling + aero only
    v = 20.0
    f = M.road_force(v, 0.0, 0.0, rho, p)
    assert f == pytest.approx(p.roll * p.mass * p.gravity + rho * p.drag_area * v * v)
    # grade term is m g sin(alpha); rolling uses cos(alpha)
    s = 0.05
    f2 = M.road_force(v, 0.0, s, rho, p)
    assert f2 - rho * p.drag_area * v * v == pytest.approx(p.mass * p.gravity * (p.roll * math.sqrt(1 - s * s) + s))
    # acceleration acts on the mass plus the wheels' rotational inertia (eq. 1 corrected)
    f3 = M.road_force(v, 1.0, 0.0, rho, p)
    assert f3 - f == pytest.approx(p.mass_eff)
    assert p.mass_eff > p.mass
    # standing still: no rolling resistance
    assert M.road_force(0.0, 0.0, 0.0, rho, p) == 0.0
    # drag scales with the air density
    assert M.road_force(v, 0.0, 0.0, 2 * rho, p) - f == pytest.approx(rho * p.drag_area * v * v)


def test_isa_air_density(params):
    # standard atmosphere: 1.225 kg/m^3 at sea level, 0.909 at 3000 m, 0.736 at 6000 m (ICAO tables)
    assert params.air_model == P.AIR_ISA
    assert M.air_density(0.0, params) == pytest.approx(1.2250, abs=5e-4)
    assert M.air_density(3000.0, params) == pytest.approx(0.9091, abs=5e-4)
    assert M.air_density(6000.0, params) == pytest.approx(0.6601, abs=5e-4)


def test_air_density_configurable(tmp_path):
    import shutil

    import yaml
    from conftest import CONFIG

    from ems_dp.config import load_vehicle_config
    shutil.copytree(CONFIG / "maps", tmp_path / "maps")
    data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
    data["ambient"]["sea_level_temperature"] = 303.15   # a hot day: thinner air
    (tmp_path / "v.yaml").write_text(yaml.safe_dump(data))
    hot = P.build_params(load_vehicle_config(tmp_path / "v.yaml"))
    assert M.air_density(0.0, hot) == pytest.approx(101325.0 / (287.05287 * 303.15), rel=1e-9)
    data["ambient"].update(air_density_model="constant", air_density=1.2)
    (tmp_path / "v.yaml").write_text(yaml.safe_dump(data))
    const = P.build_params(load_vehicle_config(tmp_path / "v.yaml"))
    assert M.air_density(0.0, const) == M.air_density(3500.0, const) == 1.2


def test_paper_preset_keeps_the_papers_assumptions():
    from ems_dp.config import load_vehicle_config
    pp = P.build_params(load_vehicle_config(preset="paper"))
    ph = P.build_params(load_vehicle_config())
    assert M.air_density(3000.0, pp) == 1.2
    assert pp.eta_inv == 0.92 and ph.eta_inv == 1.0     # the motor map already holds the controller
    # placeholders: extrapolated (paper) vs fitted loss model (physical); measured points are the same
    assert not np.array_equal(pp.mot_loss[:, 0], ph.mot_loss[:, 0])
    assert np.array_equal(pp.mot_loss[2:-1, 2:5], ph.mot_loss[2:-1, 2:5])


def test_params_pickle(params):
    import pickle
    q = pickle.loads(pickle.dumps(params))
    assert q.e_cap == params.e_cap and np.array_equal(q.mot_loss, params.mot_loss)
    assert M.motor_loss(100.0, 300.0, q) == M.motor_loss(100.0, 300.0, params)


def test_shaft_speed_eq7_corrected(params):
    # omega = v / r * g_r: 100 km/h in 7th is ~2500 rpm, not v * r * g_r
    w = M.shaft_speed(100 / 3.6, params.ratios[-1], params.r_wheel)
    assert 2000 < w * 60 / (2 * math.pi) < 3000


def test_request_torque_losses_against_flow(params):
    r, eta = params.ratios[2], params.eta_trans
    assert M.request_torque(100.0, r, eta) == pytest.approx(100.0 / (r * eta))
    assert M.request_torque(-100.0, r, eta) == pytest.approx(-100.0 * eta / r)


@pytest.mark.parametrize("p_dc", np.linspace(-55e3, 55e3, 23))
def test_battery_eq12_eq13_round_trip(params, p_dc):
    pb = M.battery_internal_power(p_dc, params, M.battery_at(0.0, params))
    if not math.isfinite(pb):
        assert abs(p_dc) > 40e3  # only the current limits cut in
        return
    assert M.battery_terminal_power(pb, M.battery_at(0.0, params)) == pytest.approx(p_dc, rel=1e-12, abs=1e-9)
    # battery losses are never negative: discharging draws more, charging stores less
    assert pb >= p_dc - 1e-9


def test_battery_limits_are_infeasible_not_clamped(params):
    too_much = params.v0 ** 2 / (4 * params.r_batt) + 1.0
    assert M.battery_internal_power(too_much, params, M.battery_at(0.0, params)) == math.inf
    # current limit: just above V0 * I_max internal power
    p_dc = M.battery_terminal_power(params.p_batt_max * 1.01, M.battery_at(0.0, params))
    assert M.battery_internal_power(p_dc, params, M.battery_at(0.0, params)) == math.inf


def test_inverter_eq11(params):
    assert M.inverter_dc_power(1000.0, 0.92) == pytest.approx(1000 / 0.92)
    assert M.inverter_dc_power(-1000.0, 0.92) == pytest.approx(-920.0)
    for x in (-5e3, -1.0, 1.0, 5e3):
        assert M.inverter_ac_power(M.inverter_dc_power(x, 0.92), 0.92) == pytest.approx(x)


def test_motor_inversion_round_trip(params):
    rng = np.random.default_rng(1)
    n = 2 * params.mot_t.shape[0] - 1
    tk, pk = np.empty(n), np.empty(n)
    checked = 0
    for _ in range(300):
        w = rng.uniform(20, 620)
        tmax = M.motor_nodes(w, params, tk, pk)
        t = rng.uniform(-tmax, tmax)
        p_ac = M.nodes_eval(t, tk, pk)
        # node representation equals the bilinear loss map exactly
        assert p_ac == pytest.approx(t * w + M.motor_loss(t, w, params), rel=1e-12, abs=1e-9)
        t_inv = M.invert_p_ac(p_ac, -tmax, tmax, tk, pk)
        # the largest torque with that power is t itself unless t lies on a falling branch
        assert t_inv >= t - 1e-6
        assert M.nodes_eval(t_inv, tk, pk) == pytest.approx(p_ac, abs=1e-6)
        checked += 1
    assert checked == 300


def test_motor_losses_always_cost(params):
    # eq. 10 corrected: electric power exceeds shaft power when motoring, falls short when generating
    for w in (50.0, 200.0, 500.0):
        for t in (-300.0, -50.0, 50.0, 300.0):
            tmax = M.motor_torque_max(w, params)
            if abs(t) > tmax:
                continue
            p_el = t * w + M.motor_loss(t, w, params)
            assert p_el > t * w


def test_engine_map_infeasible_outside(params):
    rho = params.eng_rho_ref
    assert M.engine_fuel_rate(50.0, 50.0, rho, params) == math.inf       # below coupled speed
    assert M.engine_fuel_rate(50.0, 700.0, rho, params) == math.inf      # above top speed
    assert M.engine_fuel_rate(200.0, 300.0, rho, params) == math.inf     # above full load
    assert M.engine_fuel_rate(-1.0, 300.0, rho, params) == math.inf      # no negative engine torque
    f0 = M.engine_fuel_rate(0.0, 300.0, rho, params)
    f1 = M.engine_fuel_rate(50.0, 300.0, rho, params)
    assert 0 < f0 < f1
    # power cap 51 kW at 6000 rpm
    assert M.engine_torque_max(628.0, rho, params) * 628.0 == pytest.approx(51e3, rel=1e-3)


def test_full_load_falls_with_air_density_at_the_drives_highest_point(params, vail):
    """Naturally aspirated: the full load at the shipped drive's highest point (ISA, ~3400 m) is the map's
    times rho(h) / rho(0) at every speed, part load keeps the map's fuel, and the constant air model (or
    `none`) does not derate."""
    from ems_dp.vehicle.demand import drive_elevation
    h = float(drive_elevation(vail, params).max())
    assert 3300.0 < h < 3500.0
    rho = M.air_density(h, params)
    ratio = rho / params.eng_rho_ref
    assert ratio == pytest.approx(0.71, abs=0.01)       # ISA: 1.225 -> ~0.87 kg/m^3
    flat = Params(**params._values._replace(eng_derate=0)._asdict())
    for w in np.linspace(params.eng_wmin, params.eng_wmax, 25):
        full = M.engine_torque_max(w, params.eng_rho_ref, params)
        assert M.engine_torque_max(w, rho, params) == pytest.approx(full * ratio, rel=1e-12)
        assert M.engine_torque_max(w, rho, flat) == full
        assert M.engine_torque_max(w, 1.4, params) == full        # denser air: never above the map
        t = 0.5 * full * ratio
        assert M.engine_fuel_rate(t, w, rho, params) == M.engine_fuel_rate(t, w, params.eng_rho_ref, params)
        assert M.engine_fuel_rate(0.9 * full, w, rho, params) == math.inf
    const = Params(**params._values._replace(air_model=AIR_CONSTANT, air_rho=1.2, eng_rho_ref=1.2)._asdict())
    assert M.full_load_factor(M.air_density(h, const), const) == 1.0


def test_energy_balance_of_a_hybrid_step(params):
    """Fuel power x efficiency + battery power = wheel power + every loss, for one operating point."""
    v, a, s = 15.0, 0.5, 0.02
    g = 4
    ratio = params.ratios[g - 1]
    f = M.road_force(v, a, s, 1.0, params)
    p_wheel = f * v
    t_req = M.request_torque(f * params.r_wheel, ratio, params.eta_trans)
    w = M.shaft_speed(v, ratio, params.r_wheel)
    t_ice = 40.0
    t_em = t_req - t_ice
    p_shaft = (t_ice + t_em) * w
    loss_gear = p_shaft - p_wheel
    assert loss_gear == pytest.approx(p_shaft * (1 - params.eta_trans), rel=1e-9)
    p_ac = t_em * w + M.motor_loss(t_em, w, params)
    p_dc = M.inverter_dc_power(p_ac, params.eta_inv)
    p_batt = M.battery_internal_power(p_dc, params, M.battery_at(0.0, params))
    loss_motor = p_ac - t_em * w
    loss_inv = p_dc - p_ac
    loss_batt = p_batt - p_dc
    # chemical battery power + engine shaft power = wheel power + all drivetrain losses
    lhs = p_batt + t_ice * w
    rhs = p_wheel + loss_gear + loss_motor + loss_inv + loss_batt
    assert lhs == pytest.approx(rhs, rel=1e-12)
    assert min(loss_gear, loss_motor, loss_inv, loss_batt) >= 0
    # and the engine burns more fuel energy than it delivers
    assert M.engine_fuel_rate(t_ice, w, params.eng_rho_ref, params) * params.lhv > t_ice * w


def test_fitted_motor_losses(vehicle):
    """The placeholder row/column losses come from a physical loss model fitted to the measured points."""
    from ems_dp.maps import load_motor_map
    m = load_motor_map(vehicle)
    fit = m.loss_fit
    assert fit is not None and fit.n_points > 100
    assert np.all(fit.coef >= 0)
    assert fit.rel_rms < 0.08 and fit.eff_rms < 0.012      # RMS relative loss / efficiency error
    w = m.speed[1:]
    # zero-torque losses: the model's, or, where that lay above the measured loss at the first torque
    # column, that loss less the model's own rise to it; rising with speed
    model0 = fit.loss(np.zeros_like(w), w)
    anchored = m.loss[1:, 1] - (fit.loss(np.full_like(w, m.torque[1]), w) - model0)
    assert np.allclose(m.loss[1:-1, 0], np.minimum(model0, anchored)[:-1])    # (the top row: no data)
    assert np.sum(anchored < model0 - 1.0) >= 8          # where the fit alone broke monotonicity
    assert np.all(np.diff(m.loss[:, 0]) > 0)


@pytest.mark.parametrize("preset", [None, "paper"])
def test_motor_losses_do_not_fall_as_torque_rises(preset):
    """Over the whole map, at every speed, the loss is non-decreasing in |torque|: an extra shaft watt
    never costs less than a watt of electric power (the fitted no-load loss had lain above the measured
    25 N m loss in 10 of 15 speed rows)."""
    from ems_dp.app.setup import Setup
    from ems_dp.maps import load_motor_map
    m = load_motor_map(Setup.load(preset=preset).vehicle)
    assert np.all(np.diff(m.loss, axis=1) >= 0.0)
    # and between the map's points, as the model interpolates them (motoring and generating)
    p = Setup.load(preset=preset).params
    t = np.linspace(0.0, p.mot_t[-1], 321)
    for w in np.linspace(0.0, p.mot_wmax, 41):
        for sign in (1.0, -1.0):
            loss = np.array([M.motor_loss(sign * x, w, p) for x in t])
            assert np.all(np.diff(loss) >= -1e-9), (w, sign)


def test_engine_kinks_are_slope_increases(params):
    f, t = params.eng_f, params.eng_t
    slope = np.diff(f, axis=1) / np.diff(t)
    for c in params.eng_kinks:
        assert np.any(slope[:, c] > slope[:, c - 1])
    # the Willans-linear part at low speed has no kinks at its lowest columns
    assert 1 not in params.eng_kinks


def test_split_walk_equals_exact_inversion(params):
    """The one-pass walk along a row of battery energies gives the exact split of hybrid_split."""
    rng = np.random.default_rng(5)
    n = 2 * params.mot_t.shape[0] - 1
    tk, pk = np.empty(n), np.empty(n)
    frow = np.empty(params.eng_t.shape[0])
    checked = 0
    for _ in range(60):
        g = int(rng.integers(1, len(params.ratios) + 1))
        v = rng.uniform(5, 40)
        P = rng.uniform(-20e3, 60e3)
        ratio = params.ratios[g - 1]
        w = v / params.r_wheel * ratio
        te_max = M.engine_torque_max(w, params.eng_rho_ref, params)
        tm_max = M.motor_nodes(w, params, tk, pk)
        if te_max < 0 or tm_max < 0:
            continue
        t_req = M.request_torque(P / v * params.r_wheel, ratio, params.eta_trans)
        lo, hi = max(t_req - te_max, -tm_max), min(t_req, tm_max)
        if lo > hi:
            continue
        M.engine_fuel_row(w, params, frow)
        jm, t_min, p_min = M.split_start(lo, hi, tk, pk)
        je = frow.shape[0] - 2
        for de in np.arange(-60e3, 60e3, 700.0):
            pb = de
            if not params.p_batt_min <= pb <= params.p_batt_max:
                continue
            fr, te, tm, jm, je = M.split_walk(M.ac_power_for_battery(pb, params, M.battery_at(0.0, params)), t_req, hi,
                                              t_min, p_min, tk,
                                              pk, frow, params.eng_t, jm, je)
            f2, te2, tm2 = M.hybrid_split(t_req, w, de, 1.0, te_max, tm_max, params, M.battery_at(0.0, params), tk, pk)
            assert (fr < math.inf) == (f2 < math.inf)
            if fr < math.inf:
                assert fr == pytest.approx(f2, rel=1e-9, abs=1e-12)
                assert tm == pytest.approx(tm2, abs=1e-6) and te + tm == pytest.approx(t_req, abs=1e-9)
                checked += 1
    assert checked > 500
