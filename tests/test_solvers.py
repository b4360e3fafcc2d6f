"""Both DP solvers against brute-force enumeration on tiny problems, and against each other."""
import itertools

import numpy as np
import pytest

from ems_dp.errors import InfeasibleError
from ems_dp.plan import FLAG_BEYOND_DRIVETRAIN, STATUS_BEST_EFFORT, STATUS_TARGET_ADJUSTED, Band
from ems_dp.solvers.ltdp.lattice import Lattice, edge_span, finite_columns
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.standard_dp import StandardDP, max_controls, step_controls
from ems_dp.vehicle.demand import drive_demand, step_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.params import MODE_HYBRID
from ems_dp.vehicle.model import battery_at


@pytest.mark.parametrize("seed", range(6))
def test_edge_spans_and_finite_columns(seed):
    """The per-step edge spans and finite-column lists against a direct enumeration: one and two layers,
    rows with no edge, extra edges between columns."""
    rng = np.random.default_rng(seed)
    K, n_m, mx = 9, 11, 3
    cost = np.where(rng.uniform(size=(K, n_m)) < 0.6, np.inf, rng.uniform(0, 1, (K, n_m))).astype(np.float32)
    cost[2] = np.inf
    cost_e = np.where(rng.uniform(size=(K, n_m)) < 0.7, np.inf, 0.0).astype(np.float32) if seed % 2 else cost[:0]
    xn = rng.integers(0, mx + 1, K).astype(np.int64)
    xn[2] = 0
    xim = rng.uniform(0, n_m - 1, (K, mx))
    lo, hi = edge_span(cost, cost_e, xn, xim)
    ptr, idx = finite_columns(cost)
    for k in range(K):
        cols = [im for im in range(n_m) if np.isfinite(cost[k, im]) or (cost_e.shape[0] and np.isfinite(cost_e[k, im]))]
        reach = cols + [int(np.floor(x)) + d for x in xim[k, :xn[k]] for d in (0, 1)]
        assert (lo[k], hi[k]) == ((min(reach), max(reach)) if reach else (-1, -1))
        assert list(idx[ptr[k]: ptr[k + 1]]) == [im for im in range(n_m) if np.isfinite(cost[k, im])]


def _sweep(cost, d_off, win_lo, win_hi, j0, target_lo, budget_bytes):
    K, n_m = cost.shape
    c32 = cost.astype(np.float32)
    xn, xim, xcost = np.zeros(K, np.int64), np.zeros((K, 1)), np.zeros((K, 1))
    lat = Lattice(c32, xn, xim, xcost, c32[:0], d_off, win_lo, win_hi, j0, budget_bytes=budget_bytes)
    best, kbad = lat.sweep(float(target_lo), np.inf)
    path_im, path_x, path_y = np.empty(K, np.int64), np.empty(K, np.int64), np.empty(K + 1)
    if np.isfinite(best):
        lat.follow(float(target_lo), np.inf, path_im, path_x, path_y, np.empty(K, np.int64), np.empty(K + 1))
    return best, kbad, path_im, np.rint(path_y).astype(np.int64), lat.stored_rows


# budget 1 byte: only row 0 is kept, every other row is swept again on the way forward
@pytest.mark.parametrize("budget_bytes", [32e6, 1])
@pytest.mark.parametrize("seed", range(12))
def test_lattice_sweep_equals_brute_force(seed, budget_bytes):
    rng = np.random.default_rng(seed)
    K, n_m, N = 5, 6, 14
    cost = rng.uniform(0, 1, (K, n_m))
    cost[rng.uniform(size=cost.shape) < 0.25] = np.inf
    cost[:, 0] = np.where(np.isfinite(cost[:, 0]), cost[:, 0], 0.5)   # keep at least one edge
    d_off = rng.integers(1, 4, K).astype(np.int64)            # successor = j + d_off - im
    win_lo = rng.integers(0, 3, K + 1).astype(np.int64)
    win_hi = (N - 1 - rng.integers(0, 3, K + 1)).astype(np.int64)
    j0 = 7
    target_lo = int(rng.integers(3, 9))
    best, kbad, path_im, path_j, stored = _sweep(cost, d_off, win_lo, win_hi, j0, target_lo, budget_bytes)
    if np.isfinite(best):
        assert (stored == K) if budget_bytes > 1 else (stored < K)
    bf = np.inf
    for seq in itertools.product(range(n_m), repeat=K):
        j, c, ok = j0, 0.0, True
        for k, im in enumerate(seq):
            c += cost[k, im]
            j = j + d_off[k] - im
            if not (win_lo[k + 1] <= j <= win_hi[k + 1]):
                ok = False
                break
        if ok and j >= target_lo and c < bf:
            bf = c
    if np.isfinite(bf):
        assert best == pytest.approx(bf, rel=1e-6)
        # the recovered path realises that cost and meets every constraint
        assert sum(cost[k, im] for k, im in enumerate(path_im)) == pytest.approx(bf, rel=1e-6)
        assert path_j[-1] >= target_lo
        assert all(win_lo[k] <= path_j[k] <= win_hi[k] for k in range(1, K + 1))
    else:
        assert not np.isfinite(best)


def test_standard_dp_against_brute_force(params):
    # three steps of a hilly start, coarse torque grid so that enumeration stays small
    v = np.array([10.0, 12.0, 13.0, 13.5])
    dem = step_demand(v, np.array([0.03, 0.03, 0.02, 0.02]), 1.0, params)
    sd = StandardDP(params, energy_step=100.0, motor_torque_step=20.0)
    n_ctrl = max_controls(params, 20.0)
    n = 2 * params.mot_t.shape[0] - 1
    tk, pk = np.empty(n), np.empty(n)
    steps = []
    for k in range(dem.n_steps):
        bufs = [np.empty(n_ctrl), np.empty(n_ctrl), np.empty(n_ctrl, np.int64), np.empty(n_ctrl),
                np.empty(n_ctrl)]
        m = step_controls(dem.power[k], dem.speed[k], dem.stopped[k], dem.air_density[k], 1.0, params,
                          battery_at(0.0, params), 20.0, tk, pk,
                          *bufs)
        steps.append((bufs[0][:m].copy(), bufs[1][:m].copy()))
    e0 = 0.5 * params.e_cap
    e_target = e0 - 40e3      # end at or above e0 - 40 kJ
    de = [s[0] for s in steps]
    fu = [s[1] for s in steps]
    tot_de = de[0][:, None, None] + de[1][None, :, None] + de[2][None, None, :]
    tot_f = fu[0][:, None, None] + fu[1][None, :, None] + fu[2][None, None, :]
    ok = e0 - tot_de >= e_target
    bf = tot_f[ok].min()
    plan = sd.solve(dem, e0 / params.e_cap, e_target / params.e_cap)
    assert plan.soc[-1] * params.e_cap >= e_target - 1e-6
    assert plan.fuel_total >= bf - 1e-12          # no plan beats the exhaustive optimum
    assert plan.fuel_total <= bf * 1.02 + 1e-6    # and interpolation costs at most a little


@pytest.fixture(scope="module")
def short(vail, params):
    d = vail.segment(0, 400)
    return d, drive_demand(d, params)


@pytest.mark.long
@pytest.mark.parametrize("cycle, start, duration, soc0, soc1", [("vail_to_golden_i70", 0, 400, 0.9, 0.8),
                                                                 ("udds", 0, 600, 0.6, 0.55)])
def test_lookup_vs_standard_on_short_drives(tables, params, solver_cfg, cycle, start, duration, soc0, soc1):
    """LT-DP within 0.03 % of the reference DP (relative to max(reference, 100 g)), both as planned and
    forward-simulated, and both ending at the target."""
    from conftest import CYCLES

    from ems_dp.vehicle.route import load_drive
    d = load_drive(CYCLES / f"{cycle}.csv").segment(start, duration)
    dem = drive_demand(d, params)
    pl = LookupDP.from_config(tables, params, solver_cfg).solve(dem, soc0, soc1)
    ps = StandardDP.from_config(params, solver_cfg).solve(dem, soc0, soc1)
    assert pl.soc_final >= soc1 - 1e-9 and ps.soc_final >= soc1 - 1e-9
    ref = max(ps.fuel_total, 0.1)
    assert abs(pl.fuel_total - ps.fuel_total) / ref < 3e-4
    rl, rs = simulate(params, d, pl, soc_initial=soc0), simulate(params, d, ps, soc_initial=soc0)
    assert abs(rl.fuel_total - rs.fuel_total) / max(rs.fuel_total, 0.1) < 3e-4
    assert rl.soc_final == pytest.approx(soc1, abs=1e-3) and rs.soc_final == pytest.approx(soc1, abs=1e-3)
    assert rl.speed_rms_error < 0.02 and rs.speed_rms_error < 0.02
    # set-points are consistent: engine torque only with the engine on, and a running engine burns fuel
    for p in (pl, ps):
        assert np.all(p.t_ice[p.mode != MODE_HYBRID] == 0) and np.all(p.fuel[p.mode == MODE_HYBRID] > 0)


def test_replan_from_any_step(short, tables, params, solver_cfg):
    d, dem = short
    lt = LookupDP.from_config(tables, params, solver_cfg)
    full = lt.solve(dem, 0.9, 0.8)
    k0 = 150
    soc_meas = full.soc[k0] - 0.003
    re = lt.solve(dem.slice(k0), soc_meas, 0.8, start_step=k0)
    assert re.start_step == k0 and re.n_steps == dem.n_steps - k0
    assert re.soc[0] == pytest.approx(soc_meas, abs=1e-12)      # lattice anchored at the measurement
    assert re.soc_final >= 0.8 - 1e-9
    assert re.setpoint(k0 + 3).step == k0 + 3


def test_unreachable_target(short, tables, params, solver_cfg):
    dem = short[1].slice(0, 100)
    lt = LookupDP.from_config(tables, params, solver_cfg)
    with pytest.raises(InfeasibleError, match=r"unreachable.*reachable final SOC is \[") as ei:
        lt.solve(dem, 0.5, 0.94)
    lo, hi = ei.value.reachable
    assert lo < hi < 0.94
    adj = lt.solve(dem, 0.5, 0.94, on_unreachable="nearest")
    assert adj.status == STATUS_TARGET_ADJUSTED
    assert adj.soc_final == pytest.approx(hi, abs=1e-4)
    with pytest.raises(InfeasibleError, match="unreachable"):
        StandardDP.from_config(params, solver_cfg).solve(dem, 0.5, 0.94)


@pytest.mark.parametrize("soc0, soc1, needle", [(0.99, 0.3, "initial SOC 0.99 is outside"),
                                                (0.9, 0.05, "final SOC target 0.05 is outside"),
                                                (float("nan"), 0.3, "initial SOC must be a finite")])
def test_soc_outside_window(short, tables, params, solver_cfg, soc0, soc1, needle):
    lt = LookupDP.from_config(tables, params, solver_cfg)
    with pytest.raises(InfeasibleError, match=needle):
        lt.solve(short[1], soc0, soc1)


def test_demand_beyond_drivetrain_is_best_effort(tables, params, solver_cfg):
    v = np.array([20.0, 20.0, 26.0, 26.0, 26.0])     # 6 m/s^2 at 80 km/h: ~200 kW
    dem = step_demand(v, np.zeros(5), 1.0, params)
    plan = LookupDP.from_config(tables, params, solver_cfg).solve(dem, 0.8, 0.7)
    assert plan.status == STATUS_BEST_EFFORT
    assert plan.flags[1] & FLAG_BEYOND_DRIVETRAIN
    assert "best effort" in plan.message


@pytest.mark.parametrize("start_fuel", [0.0, 0.0005])
def test_checkpointed_cost_to_go_gives_the_same_plan(tables, params, vail, start_fuel):
    """With a memory budget far below the trip's cost-to-go, the lattice keeps checkpoint rows only and
    sweeps the rows between them again on the way forward: the very same plan (one and two layers, a
    cold plan and a band replan)."""
    from ems_dp.vehicle.params import Params
    p = Params(**params._values._replace(eng_start=start_fuel)._asdict())
    full, small = LookupDP(tables, p, cost_to_go_bytes=1e10), LookupDP(tables, p, cost_to_go_bytes=2e5)
    dem = drive_demand(vail, p).slice(0, 1500)
    plans = []
    for lt in (full, small):
        a = lt.solve(dem, 0.9, 0.5)
        k = 600
        near = (a.soc[k:] + 0.004) * p.e_cap
        b = lt.solve(dem.slice(k), float(a.soc[k]) + 0.004, 0.5, start_step=k, near=near)
        plans.append((a, b))
    for x, y in zip(*plans):
        for f in ("gear", "mode", "t_ice", "t_em", "soc", "fuel"):
            assert np.array_equal(getattr(x, f), getattr(y, f)), f
    assert plans[0][0].stats.stored_rows == 1500
    assert plans[1][0].stats.stored_rows < 150 and plans[1][1].stats.band is Band.USED


@pytest.mark.parametrize("energy_step", [5000.0, 9000.0, 1e5])
def test_standard_dp_on_a_coarse_grid_reaches_a_lower_target(params, vail, energy_step):
    """A grid far coarser than a step's battery-energy change (the declared range goes to 1e5 J) still
    plans to a target below the start: a state between two nodes is valued from both, so the cone of
    needed nodes widens at every step (it was the cumulated change alone, and lost every finite value
    within a few slow steps: "target unreachable")."""
    dem = drive_demand(vail.segment(0.0, 600.0), params)
    plan = StandardDP(params, energy_step=energy_step, motor_torque_step=5.0).solve(dem, 0.9, 0.8)
    assert plan.soc[-1] >= 0.8 - 1e-9 and plan.soc[-1] < 0.8 + energy_step / params.e_cap + 1e-9
    assert np.isfinite(plan.fuel).all()


@pytest.mark.parametrize("soc0,soc1", [(0.2, 0.15), (0.3, 0.3), (0.8, 0.3)])
def test_a_prediction_beyond_the_soc_window_is_planned_as_best_effort(params, tables, vail, soc0, soc1):
    """A route predicted at twice the speed driven (the route provider's speed_bias 1.0): the drivetrain can
    meet it only by draining the battery below its window (it failed every replan: "no feasible edge ...
    within the SOC window"). Planned instead as best effort: the steps that must discharge at the most the
    drivetrain sustains without the battery, flagged; the SOC inside the window, the plan feasible."""
    from ems_dp.solvers.plan_check import V_BALANCE, check_plan
    from ems_dp.vehicle.prediction import PredictionError, predict_route
    d = vail.segment(200.0, 600.0)
    pr = predict_route(d, 0, PredictionError(speed_bias=1.0), np.random.default_rng(0))
    dem = step_demand(pr.speed, pr.sin_slope, d.dt, params, pr.elevation)
    lt = LookupDP(tables, params)
    plan = lt.solve(dem, soc0, soc1, on_unreachable="nearest")
    assert plan.status == STATUS_BEST_EFFORT
    capped = (plan.flags & FLAG_BEYOND_DRIVETRAIN) != 0
    assert capped.sum() > 0
    lo, hi = params.e_min / params.e_cap, params.e_max / params.e_cap
    assert np.all(plan.soc >= lo - 1e-9) and np.all(plan.soc <= hi + 1e-9)
    assert plan.soc_final >= min(soc1, soc0) - 0.03
    chk = check_plan(params, dem, plan)
    assert np.all((chk.violations & ~V_BALANCE) == 0) and np.all(chk.violations[~capped] == 0)
    with pytest.raises(InfeasibleError):        # asked to raise, it still says why
        lt.solve(dem, 0.2, 0.15)
