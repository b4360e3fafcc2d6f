"""Replans as the planner core makes them (one lattice per route, the last solve's cost-to-go followed
again where it holds the new state, else a band search, else the whole lattice) against the exact solve
on the same lattice: the same plan along random trips, SOCs and drifts; the kept cost-to-go refused where
it cannot stand for a new sweep; and a route's first plan on its lattice is the plan through its start."""
import numpy as np
import pytest
from conftest import CYCLES, VAIL
from hypothesis import given, settings
from hypothesis import strategies as st

from ems_dp.contract import RouteUpdate
from ems_dp.runtime.planner_core import PlannerCore, PlannerSettings
from ems_dp.solvers.ltdp.solver import LookupDP, lattice_offsets
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.params import Params
from ems_dp.vehicle.route import load_drive

DRIVES = {"vail": VAIL, "wltc": CYCLES / "wltc_class3b.csv", "udds": CYCLES / "udds.csv"}


@pytest.fixture(scope="module")
def drives():
    return {k: load_drive(p) for k, p in DRIVES.items()}


@pytest.fixture(scope="module")
def solvers(tables, params, solver_cfg):
    """(the planner's solver, an independent one for the exact and fresh solves: buffers of its own)."""
    lt, ref = LookupDP.from_config(tables, params, solver_cfg), LookupDP.from_config(tables, params, solver_cfg)
    lt.warm_up()
    ref.warm_up()
    return lt, ref


def planner_on(lt, drive, soc_target):
    core = PlannerCore(lt, PlannerSettings(soc_target=soc_target))
    elev = drive.elevation if drive.absolute_elevation else np.empty(0)
    assert core.accept_route(RouteUpdate(1, 0, 0.0, drive.dt, drive.speed, elev, drive.sin_slope, True, 0.0)) is None
    return core


def exact(ref, core, dem, req):
    """The whole lattice, edges computed afresh, on the lattice the planner replans on."""
    k = req.step
    return ref.solve(dem.slice(k), req.soc, req.target, start_step=k, on_unreachable="nearest",
                     engine_on=req.engine_on, offsets=core.lattice_offsets(k))


# derandomized: the same cases on every run (bench_replan and the check in the issue note cover more)
@settings(max_examples=25, deadline=None, derandomize=True)
@given(drive=st.sampled_from(sorted(DRIVES)), start=st.floats(0.0, 0.8), length=st.integers(200, 900),
       soc0=st.floats(0.45, 0.9), drop=st.floats(0.0, 0.3),
       steps=st.lists(st.tuples(st.floats(0.02, 0.95), st.floats(-0.015, 0.015)), min_size=2, max_size=6))
def test_replans_along_a_trip_equal_the_exact_solve(solvers, drives, params, drive, start, length, soc0, drop,
                                                      steps):
    lt, ref = solvers
    d = drives[drive]
    d = d.segment(float(round(start * max(d.duration - length, 0.0))), float(length))
    dem = drive_demand(d, params)
    core = planner_on(lt, d, soc0 - drop)
    core.install(core.solve(0, soc0), "initial", 0.0)
    for at, drift in sorted(steps):
        k = max(1, int(at * (dem.n_steps - 2)))
        if k < core.plan.start_step:
            continue
        soc = float(np.clip(core.plan.soc[k - core.plan.start_step] + drift, 0.16, 0.94))
        req = core.request(k, soc)
        fast = core.solve_request(req)
        ex = exact(ref, core, dem, req)
        assert fast.fuel_total == pytest.approx(ex.fuel_total, rel=5e-5, abs=1e-6)     # 0.005 %
        assert fast.soc_final == pytest.approx(ex.soc_final, abs=1e-6) and fast.status == ex.status
        core.install(fast, "periodic", 0.0)


@pytest.mark.parametrize("start_fuel", [0.0, 0.0004])
def test_a_replan_follows_the_kept_cost_to_go_with_the_plan_of_a_sweep(tables, solver_cfg, params, drives,
                                                                        start_fuel):
    """Replans along a trip follow the first replan's cost-to-go (no sweep) and plan what the whole lattice
    does; with a cost per engine start too (two layers)."""
    p = params if not start_fuel else Params(**params._values._replace(eng_start=start_fuel)._asdict())
    lt, ref = LookupDP.from_config(tables, p, solver_cfg), LookupDP.from_config(tables, p, solver_cfg)
    d = drives["vail"].segment(300.0, 1200.0)
    dem = drive_demand(d, p)
    core = planner_on(lt, d, 0.6)
    core.install(core.solve(0, 0.85), "initial", 0.0)
    reused = 0
    for k, drift in ((60, 0.0), (120, 0.002), (300, -0.003), (600, 0.0), (900, 0.001)):
        req = core.request(k, float(core.plan.soc[k - core.plan.start_step] + drift))
        fast = core.solve_request(req)
        ex = exact(ref, core, dem, req)
        reused += fast.stats.reused_cost_to_go
        if fast.stats.reused_cost_to_go:
            assert fast.stats.sweep_s < ex.stats.sweep_s / 10     # no sweep of its own (a tail's at most)
        assert fast.fuel_total == pytest.approx(ex.fuel_total, rel=1e-9, abs=1e-9)
        assert np.array_equal(fast.gear, ex.gear) and np.allclose(fast.soc, ex.soc, atol=1e-9)
        core.install(fast, "periodic", 0.0)
    assert reused >= 3      # all but the first replan, unless a path came near the kept band's edge


def test_the_kept_cost_to_go_is_refused_where_it_cannot_stand(solvers, drives, params):
    """Another target, a solve in between that swept into the same buffers, a start far off the kept
    band, a new route: each replan sweeps again (and still plans what the whole lattice does). The replan
    right after a new target searches around a plan that moved from the kept band's centre: it may sweep
    too (expect None: either)."""
    lt, ref = solvers
    d = drives["wltc"].segment(0.0, 1200.0)
    dem = drive_demand(d, params)
    core = planner_on(lt, d, 0.6)
    core.install(core.solve(0, 0.85), "initial", 0.0)

    def replan(k, soc, target=None, expect=False):
        req = core.request(k, soc, target=target)
        fast = core.solve_request(req)
        assert expect is None or fast.stats.reused_cost_to_go is expect, (k, soc, target)
        ex = exact(ref, core, dem, req)
        assert fast.fuel_total == pytest.approx(ex.fuel_total, rel=5e-5, abs=1e-6)
        core.install(fast, "periodic", 0.0)
        return fast

    soc_at = lambda k: float(core.plan.soc[k - core.plan.start_step])  # noqa: E731
    replan(100, soc_at(100))                                # the first replan: a band sweep, kept
    replan(200, soc_at(200), expect=True)
    replan(300, soc_at(300), target=0.62)                   # another target
    replan(400, soc_at(400), target=0.62, expect=None)
    replan(450, soc_at(450), target=0.62, expect=True)
    replan(470, soc_at(470) + 0.012, target=0.62)           # 173 kJ off: inside the kept band, off its centre
    lt.solve(dem.slice(500, 520), 0.7, 0.69)                # someone else swept into the buffers
    replan(500, soc_at(500), target=0.62)
    replan(600, min(soc_at(600) + 0.06, 0.9), target=0.62)  # 0.06 SOC (860 kJ) off the kept band
    other = planner_on(lt, drives["udds"].segment(0.0, 300.0), 0.5)     # a new route on the same solver
    other.install(other.solve(0, 0.7), "initial", 0.0)
    replan(700, soc_at(700), target=0.62)


def test_a_routes_first_plan_on_its_lattice_is_the_plan_through_its_start(solvers, drives, params):
    lt, _ = solvers
    dem = drive_demand(drives["udds"].segment(0.0, 600.0), params)
    edges = lt.edges(dem)
    a = lt.solve(dem, 0.7, 0.6)
    b = lt.solve(dem, 0.7, 0.6, edges=edges, offsets=lattice_offsets(edges.shift, 0.7 * params.e_cap,
                                                                      lt.tables.energy_step))
    for name in ("gear", "mode", "t_ice", "t_em", "fuel", "soc"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_a_replan_within_a_node_of_the_soc_window_plans_on_the_lattice_through_its_start(solvers, drives, params):
    """A start between the window's lower bound and the route lattice's first node above it (no node of
    that lattice below it in the window): that replan is solved on the lattice through the start (not
    kept), as its exact solve is."""
    lt, ref = solvers
    d = drives["udds"].segment(0.0, 500.0)
    dem = drive_demand(d, params)
    core = planner_on(lt, d, params.e_min / params.e_cap)
    core.install(core.solve(0, 0.5), "initial", 0.0)
    q0 = core.lattice_offsets(200)[0]
    de = lt.tables.energy_step
    o = q0 - np.floor(q0)
    first = (np.ceil(params.e_min / de - o) + o) * de       # the route lattice's lowest node in the window
    req = core.request(200, (params.e_min + 0.5 * (first - params.e_min)) / params.e_cap)
    fast = core.solve_request(req)
    ex = exact(ref, core, dem, req)
    through = ref.solve(dem.slice(200), req.soc, req.target, start_step=200, on_unreachable="nearest")
    assert not fast.stats.reused_cost_to_go
    assert fast.fuel_total == pytest.approx(ex.fuel_total, rel=1e-9, abs=1e-9) == through.fuel_total
    assert np.array_equal(fast.gear, through.gear)
