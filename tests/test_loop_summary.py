"""The closed-loop summary (runtime/loop_summary.py): one typed record from the simulator's JSON, the
launcher's and the recording's fields, and a refusal naming what a summary file gets wrong."""
import json

import pytest
from conftest import ROOT

from ems_dp.errors import EmsDpError
from ems_dp.recording.replay import load_recording, summarize
from ems_dp.runtime.loop_summary import LoopSummary

SIM = {"soc_final": 0.85, "fuel_g": 120.0, "fuel_l_per_100km": 5.0, "battery_kwh_per_100km": 3.0,
       "total_energy_mj": 9.0, "co2_g_per_km": 110.0, "steps": 300, "fallback_steps": 0, "missing_setpoints": 0,
       "invalid_setpoints": 0, "late_setpoints": 0, "overruns": 0, "wall_s": 2.0, "distance_km": 4.2,
       "setpoint_wait_p50_s": 0.001,
       "setpoint_wait_max_s": 0.01, "mode": "lockstep", "published": {"/clock": 3000}, "setpoints_received": 300,
       "unmet_traction_steps": 0, "speed_max_error_mps": 0.05, "speed_rms_error_mps": 0.01, "engine_starts": 4,
       "gear_shifts": 20}


def test_summary_round_trips_and_names_what_is_wrong():
    s = LoopSummary.from_dict(json.loads(json.dumps(SIM)))
    assert s.steps == 300 and s.published == {"/clock": 3000} and s.replans == 0 and s.bag == ""
    assert s.measured() == SIM                                          # what the simulator writes
    again = LoopSummary.from_dict(json.loads(json.dumps(s.to_dict())))
    assert json.dumps(again.to_dict()) == json.dumps(s.to_dict())         # (nan fields: not ==)
    with pytest.raises(EmsDpError, match="unknown field.*fuel_kg"):
        LoopSummary.from_dict({**SIM, "fuel_kg": 0.1})
    with pytest.raises(EmsDpError, match="gear_shifts"):
        LoopSummary.from_dict({k: v for k, v in SIM.items() if k != "gear_shifts"})


def test_the_recording_adds_its_statistics_not_the_drive():
    rec = summarize(load_recording(ROOT / "bags" / "vail_to_golden_1903s"))
    s = LoopSummary.from_dict(SIM).with_recording(rec)
    assert s.replans == rec["replans"] > 0 and s.triggers == rec["triggers"] and s.messages == rec["messages"]
    assert s.solve_p99_ms == rec["solve_p99_ms"]
    assert s.fuel_g == SIM["fuel_g"] and s.steps == SIM["steps"]        # the simulator's, not the bag's last state
