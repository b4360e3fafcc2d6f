"""Overload (issue 23.3, tests/ros_overload.py): 1000 steps in real time at 200 steps/s with a busy loop per
core beside the loop. Every step whose set-point misses its 5 ms slot is counted and runs on the fallback
(recorded as such), the car drives the trip, and the bag holds every message: the simulator's, every
set-point it received, each step's record, none reported lost. The longer run: benchmarks/overload.py."""
import pytest
from conftest import VAIL
from ros_overload import run_overload

pytestmark = pytest.mark.ros


def test_overload_misses_are_counted_and_covered_and_nothing_is_lost(tmp_path, tables):
    r = run_overload(tmp_path, str(VAIL), rate=200.0, start=600.0, duration=1000.0, soc_target=0.8)
    assert r["steps"] == 1000
    # a miss is counted and covered: each fallback step is a counted miss, and recorded as a fallback
    assert r["invalid_setpoints"] == 0
    assert r["fallback_steps"] == r["deadline_misses"] == r["fallback_recorded"], r
    assert r["unmet_traction_steps"] == 0, r
    # nothing lost: what the simulator published, what the planner sent it, every step's record
    assert r["in_bag"] == r["published"], r
    assert r["setpoints_in_bag"] >= r["setpoints_received"] > 0, r
    assert r["steps_without_record"] == 0 and r["recorder_lost"] == 0 and r["lost_detection"], r
