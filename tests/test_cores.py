"""Planner and simulator logic without ROS: triggers, watchdogs, fallback on bad set-points."""
import numpy as np
import pytest

from ems_dp.contract import RouteUpdate, SetPoint
from ems_dp.errors import EmsDpError
from ems_dp.runtime.closed_loop import run_inprocess
from ems_dp.runtime.planner_core import (
    FRESH,
    STALE_STOP,
    STALE_WARN,
    TRIGGER_INITIAL,
    TRIGGER_PARAMETER,
    TRIGGER_PERIODIC,
    TRIGGER_SOC_DRIFT,
    PlannerCore,
    PlannerSettings,
)
from ems_dp.runtime.simulator_core import SimulatorCore
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.params import MODE_ELECTRIC, MODE_HYBRID


@pytest.fixture
def lookup(tables, params, solver_cfg):
    return LookupDP.from_config(tables, params, solver_cfg)


@pytest.fixture
def seg(vail):
    return vail.segment(200, 200)


def _core(lookup, seg, **kw):
    core = PlannerCore(lookup, PlannerSettings(soc_target=0.85, **kw))
    assert core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed, np.empty(0), seg.sin_slope, True, 0.0)) is None
    return core


def test_triggers(lookup, seg):
    core = _core(lookup, seg, replan_period=50, soc_drift=0.01)
    assert core.replan_trigger(0) is None            # no SOC yet
    core.accept_soc(0.9, 0.0)
    assert core.replan_trigger(0) == TRIGGER_INITIAL
    core.mark_solving(0)
    core.install(core.solve(0, 0.9), TRIGGER_INITIAL, 0.0)
    assert core.replan_trigger(10) is None
    core.accept_soc(float(core.plan.soc[10]) - 0.02, 10.0)
    assert core.replan_trigger(10) == TRIGGER_SOC_DRIFT
    core.accept_soc(float(core.plan.soc[60]), 60.0)
    assert core.replan_trigger(60) == TRIGGER_PERIODIC
    assert core.setpoint(5).plan_id == 1 and core.setpoint(500) is None


def test_new_target_replans_with_trigger_parameter(lookup, seg):
    """A changed final-SOC target (a live parameter) makes the next step replan to it; other setting
    changes apply without a replan of their own."""
    from dataclasses import replace
    core = _core(lookup, seg, replan_period=0, soc_drift=1.0)
    core.update_settings(replace(core.settings, soc_target=0.8))    # before any plan: nothing to redo
    core.accept_soc(0.9, 0.0)
    assert core.replan_trigger(0) == TRIGGER_INITIAL
    req = core.begin_replan(0, TRIGGER_INITIAL)
    core.install(core.solve_request(req), TRIGGER_INITIAL, 0.0)
    assert core.plan.soc_target == pytest.approx(0.8)
    core.update_settings(replace(core.settings, stale_limit=30.0))
    assert core.replan_trigger(5) is None and core.settings.stale_limit == 30.0
    core.update_settings(replace(core.settings, soc_target=0.85))
    assert core.replan_trigger(5) == TRIGGER_PARAMETER
    req = core.begin_replan(5, TRIGGER_PARAMETER)
    assert req.target == pytest.approx(0.85) and core.replan_trigger(5) is None   # cleared once started
    core.install(core.solve_request(req), TRIGGER_PARAMETER, 0.0)
    assert core.plan.start_step == 5 and float(core.plan.soc[-1]) == pytest.approx(0.85, abs=2e-4)


def test_input_rejections(lookup, seg):
    core = _core(lookup, seg)
    assert "goes backwards" in core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed, [], seg.sin_slope, True, -1.0))
    assert "start_time" in core.accept_route(RouteUpdate(1, 0, -5.0, 1.0, seg.speed, [], seg.sin_slope, True, 1.0))
    assert "above the planner" in core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed + 50, [], seg.sin_slope,
                                                                 True, 1.0))
    assert core.accept_soc(0.9, 5.0) is None
    assert "older than the previous" in core.accept_soc(0.9, 4.0)
    assert "outside [0, 1]" in core.accept_soc(-0.1, 6.0)
    # a new trip resets the time base
    assert core.accept_route(RouteUpdate(2, 0, 0.0, 1.0, seg.speed, [], seg.sin_slope, True, 0.0)) is None
    assert core.accept_soc(0.9, 0.0) is None


def test_steps_an_input_may_name(lookup, seg):
    """Found by the fuzzer (tests/ros_fuzz.py): a demand for step 2^32 - 2 made the planner allocate 32 GiB
    and die; one far ahead of the clock made every later demand "go backwards"."""
    from ems_dp.vehicle.validation import DEMAND_AHEAD_MAX, MAX_TRIP_STEPS
    core = _core(lookup, seg)
    assert "beyond the" in core.accept_demand(2**32 - 2, 5e3, 15.0, False)
    assert "ahead of the clock's step 3" in core.accept_demand(3 + DEMAND_AHEAD_MAX + 1, 5e3, 15.0, False,
                                                              clock_step=3)
    assert core.accept_demand(3 + DEMAND_AHEAD_MAX, 5e3, 15.0, False, clock_step=3) is None
    assert core.accept_demand(6, 5e3, 15.0, False, clock_step=5) is None      # later ones still taken
    why = core.accept_route(RouteUpdate(2, MAX_TRIP_STEPS - 10, 0.0, 1.0, seg.speed, [], seg.sin_slope, True, 0.0))
    assert "beyond the" in why


def test_drive_files_bound_speed_and_elevation(tmp_path):
    from ems_dp.errors import DriveError
    from ems_dp.vehicle.route import load_drive
    for text, needle in (("time_s,speed_mps\n0,0\n1,4.9e16\n2,0\n", "above 100 m/s"),
                         ("time_s,speed_mps,elevation_m\n0,0,1\n1,0,1e9\n2,0,1\n", "beyond [+]-10000 m")):
        (tmp_path / "d.csv").write_text(text)
        with pytest.raises(DriveError, match=needle):
            load_drive(tmp_path / "d.csv")


def test_watchdog(lookup, seg):
    core = _core(lookup, seg, battery_timeout=3.0, stale_limit=10.0, route_max_age=30.0)
    core.accept_soc(0.9, 100.0)
    core.route.stamp = 100.0
    assert core.freshness(101.0)[0] == FRESH
    assert core.freshness(104.5) == (STALE_WARN, "battery state late: newest stamp is 4.5 s old")
    lvl, why = core.freshness(111.0)
    assert lvl == STALE_STOP and "battery state stale" in why
    core.accept_soc(0.9, 135.0)
    lvl, why = core.freshness(135.0)
    assert lvl == STALE_WARN and "route prediction aging" in why
    core.accept_soc(0.9, 170.0)
    assert core.freshness(170.0)[0] == STALE_STOP


def test_horizon_target_spreads_the_battery(lookup, seg):
    core = PlannerCore(lookup, PlannerSettings(soc_target=0.3))
    d_h = float(np.sum(0.5 * (seg.speed[1:] + seg.speed[:-1])))
    core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed, [], seg.sin_slope, False, 0.0, trip_distance=4 * d_h))
    assert core.horizon_target(0, 0.9) == pytest.approx(0.9 - 0.6 / 4)
    core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed, [], seg.sin_slope, False, 1.0, trip_distance=0.0))
    assert core.horizon_target(0, 0.9) == 0.3       # unknown trip length: the trip target at the horizon


@pytest.mark.parametrize("sp, reason", [
    (None, "missing"),
    ({"gear": 9, "mode": MODE_HYBRID, "t_ice": 50.0, "t_em": 0.0}, "gear 9 is not in 0..7"),
    ({"gear": 3, "mode": 7, "t_ice": 0.0, "t_em": 0.0}, "mode 7 is unknown"),
    ({"gear": 3, "mode": MODE_HYBRID, "t_ice": float("nan"), "t_em": 0.0}, "engine_torque is not finite"),
    ({"gear": 3, "mode": MODE_ELECTRIC, "t_ice": 0.0, "t_em": 900.0}, "motor_torque 900 N m exceeds"),
    ({"gear": 3, "mode": MODE_ELECTRIC, "t_ice": 30.0, "t_em": 0.0}, "with the engine off"),
])
def test_simulator_falls_back_on_bad_setpoints(params, seg, sp, reason):
    sim = SimulatorCore(params, seg, 0.9)
    for _ in range(30):               # get moving
        sim.run_step(None)
    rep = sim.run_step(None if sp is None else SetPoint(step=sim.step, **sp))
    assert rep.fallback and reason in rep.reason
    assert sim.fallback_steps == 31


def test_fallback_rule_is_the_cdcs_strategy(params, seg):
    """The simulator's fallback is the CD-CS baseline: electric above its target, the engine charging
    below it, neutral at standstill."""
    sim = SimulatorCore(params, seg, 0.9, fallback_soc_target=0.3)
    rule = sim.fallback
    assert rule.name == "cdcs" and rule.soc_target == 0.3
    assert rule.decide(8e3, 15.0, False, 0.8, air_density=1.2)[1] == MODE_ELECTRIC
    g, mode, t_ice, t_em = rule.decide(8e3, 15.0, False, 0.25, air_density=1.2)
    assert mode == MODE_HYBRID and t_ice > 0 and t_em <= 0     # below the target: engine on, charging
    assert rule.decide(0.0, 0.0, True, 0.5, air_density=1.2)[0] == 0


def test_inprocess_loop_tracks_the_target(lookup, seg):
    out = run_inprocess(lookup, seg, 0.9, PlannerSettings(soc_target=0.85))
    assert out.steps == seg.n_steps and out.fallback_steps == 0
    # the replans after the first follow its kept cost-to-go (the measured SOC stays on the plan)
    replans = sum(n for t, n in out.triggers.items() if t != "initial")
    assert replans >= 3 and out.cost_to_go_reused >= replans - 2, out
    assert out.soc_final == pytest.approx(0.85, abs=0.005)


def test_one_slope_limit_for_files_and_routes(tables, params, solver_cfg, seg):
    """check_route and make_drive share one limit (a 50 % grade): a route slope just inside it is planned,
    one just outside is refused by the validator with a message naming the slope sample."""
    from ems_dp.vehicle.route import MAX_GRADE, MAX_SIN_SLOPE, make_drive, sin_from_grade
    assert MAX_SIN_SLOPE == pytest.approx(MAX_GRADE / np.sqrt(1 + MAX_GRADE ** 2))
    core = PlannerCore(LookupDP.from_config(tables, params, solver_cfg))
    slope = np.full(seg.speed.size, 0.0)
    slope[5] = MAX_SIN_SLOPE - 1e-6
    assert core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed, [], slope, True, 0.0)) is None
    slope[5] = MAX_SIN_SLOPE + 1e-6
    why = core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed, [], slope, True, 1.0))
    assert why is not None and why.startswith("slope[5] =")
    t = np.arange(3.0)
    d = make_drive(t, np.ones(3), grade=np.array([0.0, MAX_GRADE, -MAX_GRADE]))
    assert np.allclose(d.sin_slope, sin_from_grade([0.0, MAX_GRADE, -MAX_GRADE]))
    with pytest.raises(EmsDpError, match="row 2: grade must be finite and within"):
        make_drive(t, np.ones(3), grade=np.array([0.0, MAX_GRADE + 1e-6, 0.0]))


def test_unknown_option_strings_are_refused(tables, params, solver_cfg, seg):
    from ems_dp.vehicle.demand import drive_demand
    lt = LookupDP.from_config(tables, params, solver_cfg)
    with pytest.raises(EmsDpError, match="on_unreachable must be one of raise, nearest, got 'naerest'"):
        lt.solve(drive_demand(seg, params), 0.9, 0.85, on_unreachable="naerest")


@pytest.mark.parametrize("strategy", ["ecms", "cdcs"])
def test_other_strategies_need_no_tables(lookup, tables, params, solver_cfg, seg, strategy):
    """ECMS and the controllers run in a PlannerCore without LT-DP tables (RouteLimits from the config:
    the tables' own limits), deciding every step as with them."""
    from ems_dp.runtime.planner_core import RouteLimits
    from ems_dp.solvers.strategies import make_strategy
    limits = RouteLimits.from_config(params, solver_cfg)
    assert (limits.dt, limits.max_speed) == (tables.dt, float(tables.speed[-1]))
    with pytest.raises(EmsDpError):
        PlannerCore(None, PlannerSettings(soc_target=0.85))

    def kw():
        return {"planner": make_strategy("ecms", params, solver_cfg)} if strategy == "ecms" else \
            {"controller": make_strategy(strategy, params, solver_cfg)}
    cores = [PlannerCore(lookup, PlannerSettings(soc_target=0.85), **kw()),
             PlannerCore(None, PlannerSettings(soc_target=0.85), limits=limits, **kw())]
    sims = [SimulatorCore(params, seg, 0.9) for _ in cores]
    for core in cores:
        assert core.accept_route(RouteUpdate(1, 0, 0.0, 1.0, seg.speed, np.empty(0), seg.sin_slope, True, 0.0)) is None
    d = sims[0].demand
    for k in range(seg.n_steps):
        sps = []
        for core, sim in zip(cores, sims):
            core.accept_soc(sim.model.soc, float(k))
            assert core.accept_demand(k, float(d.power[k]), float(d.speed[k]), bool(d.stopped[k])) is None
            trigger = core.replan_trigger(k)
            if trigger:
                core.install(core.solve_request(core.begin_replan(k, trigger)), trigger, 0.0)
            sps.append(core.decide(k))
            sim.run_step(sps[-1])
        assert repr(sps[0]) == repr(sps[1]), k       # (repr: a controller's price is nan)
    assert sims[0].model.fuel == sims[1].model.fuel and sims[0].model.soc == sims[1].model.soc


def test_simulator_fallback_takes_the_planners_last_price(params, vail):
    """Without a price the fallback is CD-CS; after a valid set-point with one, a missing set-point's step is
    decided at that price (the least fuel + price x dE of the step's points that keep the torque reserve),
    and it stays within the driver's demand."""
    import math

    from ems_dp.runtime.execution import choose
    from ems_dp.solvers.step_points import StepPoints, torque_reserve
    d = vail.segment(600.0, 200.0)
    sim = SimulatorCore(params, d, 0.6)
    for _ in range(20):
        sim.run_step(None)
    assert sim.fallback_steps == 20 and sim.priced_fallback_steps == 0
    k = sim.step
    dd = sim.driver_demand()
    sim.run_step(SetPoint(step=k, gear=4, mode=MODE_ELECTRIC, t_ice=0.0, t_em=0.0, soc_predicted=sim.model.soc,
                          equivalence_factor=2.5))
    for _ in range(30):
        dd = sim.driver_demand()
        soc, on = sim.model.soc, sim.model.engine_on
        pts = StepPoints(params)
        n = pts.fill(dd.power, dd.speed, dd.stopped, d.dt, dd.air_density, soc * params.e_cap)
        ok = np.ones(pts.gear.size, np.bool_)
        torque_reserve(pts.gear, pts.t_em, pts.mode, n, dd.speed, dd.power, d.dt, params, pts.battery, False, ok)
        s = min(max(2.5 + 5.0 * (sim.priced.soc_ref - soc), 0.0), 10.0)
        none = np.zeros(1)
        j = choose(pts.fuel, pts.de, pts.mode, n, soc * params.e_cap, params.e_min, params.e_max, 0.0, none, none,
                   none, on, params.eng_start, s / params.lhv, 10.0 / params.lhv, ok)
        r = sim.run_step(None)
        assert (r.gear, r.mode) == pts.setpoint(j)[:2]
    assert sim.priced_fallback_steps == 30 and math.isfinite(sim.priced.factor)
    assert sim.unmet_traction_steps == 0


def test_fallback_follows_the_last_plan_to_its_end(lookup, vail):
    """A planner that dies at step 111 of 400 and never comes back: with its last plan's SOC trajectory the
    fallback ends the trip within 0.01 of the plan's final SOC (0.85; 0.8454 measured: the proportional
    correction lets it lag); with only the last set-point's prediction it holds the SOC of the step it died
    at (0.872; the chaos test in CI once saw 0.875)."""
    from ems_dp.runtime.simulator_core import plan_trajectory_error
    seg = vail.segment(1000, 400)
    finals = {}
    for follow in (True, False):
        core = PlannerCore(lookup, PlannerSettings(soc_target=0.85))
        sim = SimulatorCore(lookup.params, seg, 0.9)
        assert core.accept_route(RouteUpdate(1, 0, 0.0, seg.dt, seg.speed, np.empty(0), seg.sin_slope, True,
                                             0.0)) is None
        d = sim.demand
        while not sim.done:
            k = sim.step
            sp = None
            if k < 111:
                core.accept_soc(float(np.float32(sim.model.soc)), k * seg.dt)
                assert core.accept_demand(k, float(d.power[k]), float(d.speed[k]), bool(d.stopped[k]),
                                          float(d.air_density[k])) is None
                trig = core.replan_trigger(k)
                if trig:
                    req = core.begin_replan(k, trig)
                    plan = core.solve_request(req)
                    core.install(plan, trig, req.route.stamp)
                    assert plan_trajectory_error(plan.start_step, plan.soc, seg.n_steps) is None
                    if follow:
                        sim.priced.follow(plan.start_step, plan.soc)
                sp = core.decide(k)
            sim.run_step(sp)
        assert sim.fallback_steps == 289 and sim.priced_fallback_steps == 289
        assert sim.unmet_traction_steps == 0
        finals[follow] = sim.model.soc
    assert abs(finals[True] - 0.85) < 0.01, finals
    assert finals[False] > 0.86, finals


def test_plan_trajectory_is_checked():
    from ems_dp.runtime.simulator_core import plan_trajectory_error
    assert plan_trajectory_error(0, [0.9, 0.8], 10) is None
    assert "start_step" in plan_trajectory_error(10, [0.9, 0.8], 10)
    assert "soc has 1 values" in plan_trajectory_error(0, [0.9], 10)
    assert "soc has 12 values" in plan_trajectory_error(0, np.full(12, 0.5), 10)
    assert "outside 0..1" in plan_trajectory_error(0, [0.9, float("nan")], 10)
    assert "outside 0..1" in plan_trajectory_error(0, [0.9, 1.5], 10)
