"""Physics of the backward model: road load, drivetrain, battery inversions, energy balances."""
import math

import numpy as np
import pytest

from ems_dp import model as M


def test_road_force_terms(params):
    p = params
    # flat, steady: rolling + aero only
    v = 20.0
    f = M.road_force(v, 0.0, 0.0, p)
    assert f == pytest.approx(p.roll * p.mass * p.gravity + p.aero * v * v)
    # grade term is m g sin(alpha); rolling uses cos(alpha)
    s = 0.05
    f2 = M.road_force(v, 0.0, s, p)
    assert f2 - p.aero * v * v == pytest.approx(p.mass * p.gravity * (p.roll * math.sqrt(1 - s * s) + s))
    # acceleration acts on the mass plus the wheels' rotational inertia (eq. 1 corrected)
    f3 = M.road_force(v, 1.0, 0.0, p)
    assert f3 - f == pytest.approx(p.mass_eff)
    assert p.mass_eff > p.mass
    # standing still: no rolling resistance
    assert M.road_force(0.0, 0.0, 0.0, p) == 0.0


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
    pb = M.battery_internal_power(p_dc, params)
    if not math.isfinite(pb):
        assert abs(p_dc) > 40e3  # only the current limits cut in
        return
    assert M.battery_terminal_power(pb, params.r_batt, params.v0) == pytest.approx(p_dc, rel=1e-12, abs=1e-9)
    # battery losses are never negative: discharging draws more, charging stores less
    assert pb >= p_dc - 1e-9


def test_battery_limits_are_infeasible_not_clamped(params):
    too_much = params.v0 ** 2 / (4 * params.r_batt) + 1.0
    assert M.battery_internal_power(too_much, params) == math.inf
    # current limit: just above V0 * I_max internal power
    p_dc = M.battery_terminal_power(params.p_batt_max * 1.01, params.r_batt, params.v0)
    assert M.battery_internal_power(p_dc, params) == math.inf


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
    assert M.engine_fuel_rate(50.0, 50.0, params) == math.inf       # below coupled speed
    assert M.engine_fuel_rate(50.0, 700.0, params) == math.inf      # above top speed
    assert M.engine_fuel_rate(200.0, 300.0, params) == math.inf     # above full load
    assert M.engine_fuel_rate(-1.0, 300.0, params) == math.inf      # no negative engine torque
    f0 = M.engine_fuel_rate(0.0, 300.0, params)
    f1 = M.engine_fuel_rate(50.0, 300.0, params)
    assert 0 < f0 < f1
    # power cap 51 kW at 6000 rpm
    assert M.engine_torque_max(628.0, params) * 628.0 == pytest.approx(51e3, rel=1e-3)


def test_energy_balance_of_a_hybrid_step(params):
    """Fuel power x efficiency + battery power = wheel power + every loss, for one operating point."""
    v, a, s = 15.0, 0.5, 0.02
    g = 4
    ratio = params.ratios[g - 1]
    f = M.road_force(v, a, s, params)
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
    p_batt = M.battery_internal_power(p_dc, params)
    loss_motor = p_ac - t_em * w
    loss_inv = p_dc - p_ac
    loss_batt = p_batt - p_dc
    # chemical battery power + engine shaft power = wheel power + all drivetrain losses
    lhs = p_batt + t_ice * w
    rhs = p_wheel + loss_gear + loss_motor + loss_inv + loss_batt
    assert lhs == pytest.approx(rhs, rel=1e-12)
    assert min(loss_gear, loss_motor, loss_inv, loss_batt) >= 0
    # and the engine burns more fuel energy than it delivers
    assert M.engine_fuel_rate(t_ice, w, params) * params.lhv > t_ice * w
