"""The contract (ems_dp.contract) against the interface definitions: every enum value is the message
constant of the same name, in the .msg files and in the generated Python message classes."""
import re
from pathlib import Path

import pytest

from ems_dp.contract import (
    TOPIC_BATTERY,
    TOPIC_DEMAND,
    TOPIC_PLAN,
    TOPIC_ROUTE,
    TOPIC_SETPOINT,
    TOPIC_STATE,
    Decision,
    Event,
    Flag,
    Mode,
    PlanStatus,
    SetPoint,
    Trigger,
)

MSG = Path(__file__).resolve().parents[1] / "msg"

# enum, message, constant prefix, enum member -> value as the message names it
CASES = [
    (Mode, "SetPoint", "MODE_", {m.name: int(m) for m in Mode}),
    (Decision, "SetPoint", "DECISION_", {m.name: int(m) for m in Decision}),
    (Flag, "Plan", "FLAG_", {m.name: int(m) for m in Flag}),
    (Event, "PowertrainState", "EVENT_", {m.name: int(m) for m in Event}),
    (PlanStatus, "Plan", "STATUS_", {m.name: m.code for m in PlanStatus}),
]


def _msg_constants(name: str, prefix: str) -> dict:
    text = (MSG / f"{name}.msg").read_text()
    return {m.group(1): int(m.group(2)) for m in re.finditer(rf"^\s*uint8\s+{prefix}(\w+)\s*=\s*(\d+)", text, re.M)}


@pytest.mark.parametrize("enum, msg, prefix, values", CASES, ids=[c[0].__name__ for c in CASES])
def test_enums_equal_the_msg_files(enum, msg, prefix, values):
    assert values == _msg_constants(msg, prefix)


@pytest.mark.ros
@pytest.mark.parametrize("enum, msg, prefix, values", CASES, ids=[c[0].__name__ for c in CASES])
def test_enums_equal_the_generated_messages(enum, msg, prefix, values):
    """The generated classes (colcon build of ems_dp_msgs), imported in a process with the ROS environment."""
    import json
    import subprocess
    import sys

    from ems_dp.ros.launch import ros_env
    code = (f"import json; from ems_dp_msgs.msg import {msg} as M; "
            f"print(json.dumps({{k[{len(prefix)}:]: getattr(M, k) for k in dir(M) if k.startswith('{prefix}')}}))")
    r = subprocess.run([sys.executable, "-c", code], env=ros_env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    generated = {k: int(v) for k, v in json.loads(r.stdout).items()}
    assert values == generated


def test_string_enums_print_their_value():
    assert str(PlanStatus.TARGET_ADJUSTED) == "target_adjusted" and f"{Trigger.SOC_DRIFT}" == "soc_drift"
    assert PlanStatus("best_effort") is PlanStatus.BEST_EFFORT
    assert {t.value for t in Trigger} == {"initial", "route", "soc_drift", "periodic", "parameter"}
    # and the Plan message documents exactly these
    line = next(s for s in (MSG / "Plan.msg").read_text().splitlines() if s.startswith("string trigger"))
    assert set(line.split(":", 1)[1].replace(" ", "").split(",")) == {t.value for t in Trigger}


def test_topics_are_relative_and_setpoint_frozen():
    for t in (TOPIC_ROUTE, TOPIC_BATTERY, TOPIC_SETPOINT, TOPIC_PLAN, TOPIC_STATE, TOPIC_DEMAND):
        assert not t.startswith("/"), t
    sp = SetPoint(step=3, gear=2, mode=Mode.HYBRID, t_ice=50.0, t_em=-5.0)
    assert sp.engine_on and not SetPoint(step=3, gear=2, mode=Mode.ELECTRIC, t_ice=0.0, t_em=5.0).engine_on
    with pytest.raises(AttributeError):
        sp.gear = 3
