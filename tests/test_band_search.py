"""The replan fast path (band search around the previous plan, route edges computed once) against the
exact solve on the whole lattice: the same plan on random drives, SOCs and drifts, and a fallback to the
whole lattice where the band cannot hold the optimum."""
import numpy as np
import pytest
from conftest import CYCLES, VAIL
from hypothesis import given, settings
from hypothesis import strategies as st

from ems_dp.plan import Band
from ems_dp.runtime.planner_core import PlannerCore
from ems_dp.solvers.ltdp.solver import BAND_HALF_WIDTH, LookupDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.route import load_drive

DRIVES = {"vail": VAIL, "wltc": CYCLES / "wltc_class3b.csv", "udds": CYCLES / "udds.csv"}


@pytest.fixture(scope="module")
def lookup(tables, params, solver_cfg):
    lt = LookupDP.from_config(tables, params, solver_cfg)
    lt.warm_up()
    return lt


@pytest.fixture(scope="module")
def demands(params):
    return {k: drive_demand(load_drive(p), params) for k, p in DRIVES.items()}


def near_of(plan, k, soc, target, e_cap):
    """What the planner core passes: the plan's energy from k, moved to start at soc and to end shifted
    by the change of the target."""
    core = PlannerCore.__new__(PlannerCore)      # (only its _near: the rule the planner applies)
    core.plan, core.params = plan, plan_params(e_cap)
    core.route = type("R", (), {"end_step": plan.start_step + plan.n_steps})()
    return core._near(k, soc, target)


def plan_params(e_cap):
    return type("P", (), {"e_cap": e_cap})()


# derandomized: the same 40 cases on every run (CI stays deterministic; bench_replan and the 800-case
# check in the issue note cover more)
@settings(max_examples=40, deadline=None, derandomize=True)
@given(drive=st.sampled_from(sorted(DRIVES)), start=st.floats(0.0, 0.8), length=st.integers(150, 900),
       soc0=st.floats(0.45, 0.9), drop=st.floats(0.0, 0.3), at=st.floats(0.05, 0.9),
       drift=st.floats(-0.015, 0.015))
def test_band_replan_equals_the_exact_solve(lookup, demands, params, drive, start, length, soc0, drop, at, drift):
    full = demands[drive]
    k0 = int(start * max(full.n_steps - length, 0))
    dem = full.slice(k0, k0 + length)
    target = soc0 - drop
    plan = lookup.solve(dem, soc0, target, on_unreachable="nearest")
    k = int(at * (dem.n_steps - 2))
    soc = float(np.clip(plan.soc[k] + drift, 0.16, 0.94))
    edges = lookup.edges(dem)
    near = near_of(plan, k, soc, target, params.e_cap)
    fast = lookup.solve(dem.slice(k), soc, target, start_step=k, on_unreachable="nearest", near=near,
                        edges=edges.slice(k))
    exact = lookup.solve(dem.slice(k), soc, target, start_step=k, on_unreachable="nearest")
    if near is None:        # the plan did not end at its target: no band (the planner's rule)
        assert fast.stats.band is Band.OFF
    else:
        assert fast.stats.band in (Band.USED, Band.FALLBACK)
    assert fast.fuel_total == pytest.approx(exact.fuel_total, rel=5e-5, abs=1e-6)     # 0.005 %
    assert fast.soc_final == pytest.approx(exact.soc_final, abs=1e-6) and fast.status == exact.status


def test_band_far_from_the_optimum_falls_back(lookup, demands, params):
    """A band centred 0.1 SOC above the optimum (the path would have to hug its lower edge) and one that
    misses the start: both solved on the whole lattice, with the exact result."""
    dem = demands["vail"].slice(200, 900)
    plan = lookup.solve(dem, 0.9, 0.7)
    exact = lookup.solve(dem, 0.9, 0.7)
    high = plan.soc * params.e_cap + 0.1 * params.e_cap
    high[0] = plan.soc[0] * params.e_cap                     # the start inside, the rest far off
    for near in (high, plan.soc * params.e_cap + 2 * BAND_HALF_WIDTH):
        fast = lookup.solve(dem, 0.9, 0.7, near=near)
        assert fast.stats.band is Band.FALLBACK and fast.stats.band_reason, fast.stats.band
        assert fast.fuel_total == pytest.approx(exact.fuel_total, rel=1e-9) and np.array_equal(fast.gear, exact.gear)
    ok = lookup.solve(dem, 0.9, 0.7, near=plan.soc * params.e_cap)
    assert ok.stats.band is Band.USED and ok.fuel_total == pytest.approx(exact.fuel_total, rel=1e-9)
