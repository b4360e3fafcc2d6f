"""ROS 2 tests: real node processes over Fast DDS on localhost, a unique ROS_DOMAIN_ID per session."""
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import VAIL

from ems_dp.contract import Decision
from ems_dp.recording.bag import read_messages
from ems_dp.recording.replay import load_recording
from ems_dp.ros.launch import Session, install_dir, ros_env, run_closed_loop
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate

pytestmark = pytest.mark.ros

START, DURATION = 200.0, 300.0


def wait_for_clock(session, seconds: float, timeout: float = 120.0) -> None:
    """Until the session's /clock passes `seconds` (the simulator has driven that far); fails at the
    deadline."""
    probe = subprocess.run([sys.executable, str(Path(__file__).parent / "ros_wait_clock.py"), str(seconds),
                            str(timeout)], env=session.env, timeout=timeout + 30)
    assert probe.returncode == 0, f"/clock did not pass {seconds} s within {timeout} s"


def wait_for_bag(bag: Path, topic: str, n: int, timeout: float = 60.0) -> list:
    """Until the bag being recorded holds more than n messages on `topic` (in its closed chunks: the
    recorder's flush_period); returns them; fails at the deadline."""
    deadline, got = time.monotonic() + timeout, []
    while len(got) <= n:
        assert time.monotonic() < deadline, f"only {len(got)} messages on {topic} in {bag} after {timeout} s"
        time.sleep(0.1)
        got = [m for t, m, _ in read_messages(bag) if t == topic] if list(bag.glob("*.mcap")) else []
    return got


@pytest.fixture(scope="module", autouse=True)
def _built():
    inst = install_dir()
    assert (inst / "ems_dp_msgs" / "share" / "ems_dp_msgs").is_dir(), \
        f"{inst}: the colcon workspace is not built (make setup builds it)"


@pytest.fixture(scope="module")
def loop_run(tmp_path_factory, tables):
    """One short closed loop with replanning off, so it must reproduce the offline plan."""
    d = tmp_path_factory.mktemp("loop")
    res = run_closed_loop(d / "bag", d / "logs", start=START, duration=DURATION, soc_initial=0.9, soc_target=0.85,
                          drive_file=str(VAIL), timeout=240,
                          planner_params={"replan_period_steps": 0, "soc_drift_threshold": 1.0},
                          sim_params={"max_rate": 0.0})
    return d, res


def test_closed_loop_matches_offline_simulation(loop_run, vail, params, tables, solver_cfg):
    d, res = loop_run
    assert res.steps == DURATION
    assert res.fallback_steps == 0 and res.missing_setpoints == 0 and res.invalid_setpoints == 0
    drive = vail.segment(START, DURATION)
    plan = LookupDP.from_config(tables, params, solver_cfg).solve(drive_demand(drive, params), 0.9, 0.85)
    sim = simulate(params, drive, plan)
    assert res.fuel_g == pytest.approx(sim.fuel_total * 1e3, rel=0.005)
    assert res.soc_final == pytest.approx(sim.soc_final, abs=1e-3)


def test_bag_is_read_by_independent_readers(loop_run):
    d, res = loop_run
    bag = d / "bag"
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        types = {c.topic: c.msgtype for c in r.connections}
        extra = {}
        for c in r.connections:
            if c.msgtype.startswith("ems_dp_msgs/"):
                extra.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        store.register(extra)
        decoded = {}
        for c, _t, raw in r.messages():
            decoded.setdefault(c.topic, []).append(store.deserialize_cdr(raw, c.msgtype))
    assert types == {"/ems/route": "ems_dp_msgs/msg/RoutePrediction",
                     "/ems/battery_state": "sensor_msgs/msg/BatteryState",
                     "/ems/setpoint": "ems_dp_msgs/msg/SetPoint", "/ems/plan": "ems_dp_msgs/msg/Plan",
                     "/ems/driver_demand": "ems_dp_msgs/msg/DriverDemand",
                     "/ems/powertrain_state": "ems_dp_msgs/msg/PowertrainState", "/clock": "rosgraph_msgs/msg/Clock",
                     "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
    # nothing lost between the simulator's publishers and the bag once the drive runs (the first copies of
    # the initial state may go out before DDS discovery has matched the recorder)
    t = lambda st: st.sec + st.nanosec * 1e-9  # noqa: E731
    driving = {"/clock": sum(1 for m in decoded["/clock"] if t(m.clock) > 0),
               "/ems/battery_state": sum(1 for m in decoded["/ems/battery_state"] if t(m.header.stamp) > 0),
               "/ems/powertrain_state": sum(1 for m in decoded["/ems/powertrain_state"] if t(m.header.stamp) > 0)}
    assert driving == {k: int(DURATION) for k in driving}
    for topic, n in res.published.items():
        assert 0 <= n - counts[topic] <= n - int(DURATION), topic
    assert counts["/ems/route"] == 1 and counts["/ems/plan"] == 1
    steps = {m.step for m in decoded["/ems/setpoint"]}
    assert steps == set(range(int(DURATION)))
    assert {m.step for m in decoded["/ems/driver_demand"]} == steps
    # every set-point was decided at the driver's demand of its step, and says at what energy price
    demand = {m.step: m.wheel_power for m in decoded["/ems/driver_demand"]}
    assert all(m.decision == 1 and m.demand_power == demand[m.step] and np.isfinite(m.equivalence_factor)
               for m in decoded["/ems/setpoint"])
    plan = decoded["/ems/plan"][0]
    assert len(plan.equivalence_factor) == len(plan.gear) and 1.0 < np.median(plan.equivalence_factor) < 4.0
    assert decoded["/ems/powertrain_state"][-1].finished
    soc = [m.percentage for m in decoded["/ems/battery_state"]]
    assert 0.84 < soc[-1] < 0.86
    # mcap-ros2-support decodes every message from the stored schemas, without ROS
    n = sum(1 for _ in read_messages(bag))
    assert n == sum(counts.values())
    meta = (bag / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta and "offered_qos_profiles" in meta


def test_replay_of_this_run_is_identical(loop_run, tables, params, solver_cfg):
    from ems_dp.recording.replay import replay
    d, _ = loop_run
    out = replay(load_recording(d / "bag"), LookupDP.from_config(tables, params, solver_cfg))
    assert out.identical and out.setpoints_compared >= DURATION


def test_install_tree_and_console_entry_points():
    inst = install_dir()
    exes = {p.name for p in (inst / "ems_dp" / "lib" / "ems_dp").iterdir()}
    assert {"planner", "powertrain_sim", "route_provider", "recorder"} <= exes
    assert (inst / "ems_dp" / "share" / "ems_dp" / "package.xml").is_file()
    assert (inst / "ems_dp" / "share" / "ament_index" / "resource_index" / "packages" / "ems_dp").is_file()
    assert (inst / "ems_dp_msgs" / "share" / "ems_dp_msgs" / "msg" / "SetPoint.msg").is_file()
    env = ros_env(domain_id=0)
    r = subprocess.run([sys.executable, "-c", "from ems_dp_msgs.msg import Plan, SetPoint, RoutePrediction, "
                        "PowertrainState; print(Plan.STATUS_TARGET_ADJUSTED)"], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "2", r.stderr


def test_horizon_noise_and_realtime(tmp_path):
    """A sliding 120 s horizon with speed-prediction noise, in real time at 10x: the loop completes."""
    res = run_closed_loop(tmp_path / "bag", tmp_path / "logs", start=START, duration=200, soc_initial=0.9,
                          soc_target=0.8, drive_file=str(VAIL), mode="realtime", timeout=120,
                          sim_params={"speed_factor": 10.0},
                          route_params={"horizon": 120.0, "update_period": 20, "noise_std": 0.5, "seed": 3})
    assert res.steps == 200
    assert res.fallback_steps <= 5      # real time on a loaded 2-core machine: a rare late set-point
    rec = load_recording(tmp_path / "bag")
    assert len(rec.routes) >= 5
    assert all(not r.ends_trip for r in rec.routes[:3]) and rec.routes[-1].ends_trip
    # spent in proportion to distance: no early depletion to the trip target inside the first horizon
    first = rec.plans[0]
    assert first.soc_target > 0.8 + 0.01
    assert res.soc_final == pytest.approx(0.8, abs=0.03)


def test_bad_and_stale_inputs_are_rejected_with_diagnostics(tmp_path):
    """Every bad input is rejected at the callback, named in /diagnostics; the planner keeps going."""
    with Session(tmp_path / "logs") as s:
        s.start("planner", {"soc_target": 0.3, "use_sim_time": True, "diagnostics_period": 0.2,
                            "replan_period_steps": 0, "deterministic": False})
        r = subprocess.run([sys.executable, str(Path(__file__).parent / "ros_probe.py"), str(VAIL)], env=s.env,
                           capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-3000:]
        out = json.loads(r.stdout.strip().splitlines()[-1])
        planner_log = s.log_text("planner")
    failed = [k for k, v in out.items() if v is not True and k != "setpoints_before"]
    assert not failed, (out, planner_log[-3000:])
    assert out["setpoints_before"] == list(range(10))
    assert "Traceback" not in planner_log


@pytest.mark.parametrize("params, needle", [
    ({"vehicle_config": "@bad"}, "missing field 'battery.internal_resistance'"),
    ({"soc_target": 1.5}, "soc_target"),
    ({"soc_target": 0.05}, "soc_target 0.05 is outside the vehicle's usable SOC window [0.15, 0.95]"),
])
def test_planner_refuses_bad_configuration(tmp_path, params, needle):
    import shutil

    import yaml
    from conftest import CONFIG
    if params.get("vehicle_config") == "@bad":
        shutil.copytree(CONFIG / "maps", tmp_path / "maps")
        data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
        data["battery"].pop("internal_resistance")
        (tmp_path / "vehicle.yaml").write_text(yaml.safe_dump(data))
        params = {"vehicle_config": str(tmp_path / "vehicle.yaml")}
    with Session(tmp_path / "logs") as s:
        s.start("planner", params)
        rc = s.wait("planner", 60)
        text = s.log_text("planner")
    assert rc not in (None, 0), text
    assert needle in text


@pytest.mark.parametrize("node, params, needle", [
    ("powertrain_sim", {"soc_initial": 1.5}, "soc_initial"),
    ("powertrain_sim", {"mode": "fast"}, "parameter 'mode' must be one of lockstep, realtime"),
    ("powertrain_sim", {"physics_preset": "nope"}, "parameter 'physics_preset' must be one of physical, paper"),
    ("route_provider", {"noise_std": -1.0}, "noise_std"),
    ("route_provider", {"solver_config": "/nonexistent.yaml"}, "nonexistent.yaml"),
    ("recorder", {"compression": "gzip"}, "parameter 'compression' must be one of zstd, lz4, none"),
    ("recorder", {"topics": ["ems/nope"]}, "unknown topic(s) ems/nope"),
])
def test_nodes_refuse_bad_parameters_in_one_line(tmp_path, node, params, needle):
    """Every node: a bad parameter (rclpy's range check or the node's own) ends it with exit status 2 and one
    line naming the parameter, not a traceback."""
    with Session(tmp_path / "logs") as s:
        s.start(node, {"bag": str(tmp_path / "bag"), **params} if node == "recorder" else params)
        rc = s.wait(node, 60)
        text = s.log_text(node)
    assert rc == 2, text
    assert needle in text and "Traceback" not in text, text
    assert f"ems_{node}: error:" in text, text


def test_bad_executor_choice_ends_the_node_before_it_publishes(tmp_path):
    """EMS_DP_EXECUTOR is checked before the node exists: exit status 2, one line naming it, no route sent."""
    with Session(tmp_path / "logs") as s:
        s.env["EMS_DP_EXECUTOR"] = "threads"
        s.start("route_provider")
        rc = s.wait("route_provider", 60)
        text = s.log_text("route_provider")
    assert rc == 2, text
    assert "ems_route_provider: error: EMS_DP_EXECUTOR must be one of events, single, got 'threads'" in text, text
    assert "published" not in text and "Traceback" not in text, text


@pytest.mark.parametrize("executor", ["events", "single"])
def test_cleanup_while_a_solve_runs(tmp_path, executor):
    """Deactivate and clean up the planner during a replan: no exception, nothing published after the
    cleanup, the finished solve dropped, every publisher destroyed, and the node plans again afterwards,
    even with the finished solve's executor task doing nothing; with either executor a node process may
    spin (the finished solve comes back as an executor task). A solve held past SLOW_SOLVE: WARN, its
    running time in the diagnostics."""
    env = ros_env()
    r = subprocess.run([sys.executable, str(Path(__file__).parent / "ros_cleanup_race.py"), str(VAIL), executor],
                       env=env, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["errors"] == [], (out, r.stderr[-3000:])
    assert out["configure"] and out["solve_started"] and out["deactivate"] and out["cleanup"], out
    assert out["result_dropped"], out
    assert out["plans_after_cleanup"] == 0 and out["setpoints_after_cleanup"] == 0, out
    assert out["publishers_left"] == [], out
    assert out["reconfigure"] and out["plans_again"] and out["plan_id_after"] == 1, out
    level, text, values = out["diag_while_solving"]
    assert values["solving"] == "True" and float(values["solving_for_s"]) > 0.2, values
    assert level == 1 and "replan (initial) running for" in text, (level, text)
    assert "Traceback" not in r.stderr, r.stderr[-3000:]


def test_two_namespaced_loops_in_one_domain(tmp_path):
    """Two closed loops in one ROS domain, in /vehicle1 and /vehicle2: each bag holds only its own loop's
    topics and messages (its route id everywhere), and neither planner saw the other's inputs."""
    import random
    import threading
    domain = random.randint(1, 101)
    out = {}

    def loop(ns, route_id, start):
        d = tmp_path / ns
        try:
            out[ns] = run_closed_loop(d / "bag", d / "logs", start=start, duration=150.0, soc_initial=0.9,
                                      soc_target=0.85, drive_file=str(VAIL), timeout=240, namespace=ns,
                                      domain_id=domain, planner_params={"replan_period_steps": 30},
                                      sim_params={"max_rate": 50.0, "route_id": route_id},
                                      route_params={"route_id": route_id})
        except Exception as exc:  # noqa: BLE001 - reported below
            out[ns] = exc

    threads = [threading.Thread(target=loop, args=("vehicle1", 1, 200.0)),
               threading.Thread(target=loop, args=("vehicle2", 2, 1000.0))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for ns, route_id in (("vehicle1", 1), ("vehicle2", 2)):
        res = out[ns]
        assert not isinstance(res, Exception), res
        assert res.domain_id == domain and res.steps == 150 and res.fallback_steps == 0, res
        rec = load_recording(tmp_path / ns / "bag")
        assert rec.counts and all(t.startswith(f"/{ns}/") for t in rec.counts), rec.counts
        assert {f"/{ns}/ems/setpoint", f"/{ns}/ems/plan", f"/{ns}/clock"} <= set(rec.counts)
        assert {m.route_id for m in rec.routes} == {route_id}
        assert {m.route_id for m in rec.plans} == {route_id} and {m.route_id for m in rec.setpoints} == {route_id}
        assert {m.route_id for m in rec.states} == {route_id}
        planner_log = (tmp_path / ns / "logs" / "planner.log").read_text()
        assert "rejected" not in planner_log, planner_log[-2000:]


def test_unthrottled_whole_drive_loses_nothing(tmp_path):
    """The whole 5905 s drive as fast as the loop runs here: the bag holds every message published on
    every topic (the simulator's counts; every set-point step once; plan ids without a gap) and its
    metadata says no message was lost."""
    import yaml
    res = run_closed_loop(tmp_path / "bag", tmp_path / "logs", start=0.0, duration=0.0, soc_initial=0.9,
                          soc_target=0.3, drive_file=str(VAIL), timeout=400, sim_params={"max_rate": 0.0})
    rec = load_recording(tmp_path / "bag")
    assert res.steps == 5905
    for topic, n in res.published.items():
        assert rec.counts[topic] == n, (topic, n, rec.counts)
    steps = [m.step for m in rec.setpoints]
    assert sorted(steps) == list(range(5905)) and res.setpoints_received == 5905
    # the plans are in the bag in order and without a gap, every plan a set-point was decided from among
    # them (how many there are depends on the machine's load: a periodic replan due while one is solving
    # is skipped)
    ids = [p.plan_id for p in rec.plans]
    used = {m.plan_id for m in rec.setpoints}
    assert len(ids) > 10 and ids == list(range(1, len(ids) + 1)) and used <= set(ids) and ids[-1] >= max(used)
    custom = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"][
        "custom_data"]
    assert custom["messages_lost"] == "0" and custom["lost_detection"] == "True", custom
    print(f"\nunthrottled whole drive: {res.steps / res.wall_s:.0f} steps/s, "
          f"{sum(rec.counts.values())} messages recorded, 0 lost")


def test_a_frozen_recorder_loses_nothing(tmp_path):
    """The recorder stopped (SIGSTOP) from early in the drive until the simulator has finished: the
    publishers keep what it has not acknowledged, the simulator waits for it before exiting, and the bag
    holds every message of every stream."""
    import os
    import signal

    def freeze(session, summary):
        wait_for_clock(session, 5.0)     # the drive has begun (the recorder was matched before it)
        rec = session.procs["recorder"].proc
        os.kill(rec.pid, signal.SIGSTOP)
        try:
            deadline = time.monotonic() + 120
            while not summary.exists():          # the simulator writes it when the drive has ended
                assert time.monotonic() < deadline, "the drive did not end within 120 s"
                time.sleep(0.05)
        finally:
            os.kill(rec.pid, signal.SIGCONT)
    res = run_closed_loop(tmp_path / "bag", tmp_path / "logs", start=START, duration=300.0, soc_initial=0.9,
                          soc_target=0.85, drive_file=str(VAIL), timeout=240, sim_params={"max_rate": 50.0},
                          while_driving=freeze)
    rec = load_recording(tmp_path / "bag")
    assert res.steps == 300
    for topic, n in res.published.items():
        assert rec.counts[topic] == n, (topic, n, rec.counts)
    assert sorted(m.step for m in rec.setpoints) == list(range(300))


@pytest.mark.parametrize("part", ["loop", "route"])
def test_live_and_read_only_parameters(tmp_path, part):
    """`ros2 param set` on every node, through the parameter services: each parameter either takes effect
    in the running loop or is refused with a reason (read-only, read at configure, out of range)."""
    drive = {"drive_file": str(VAIL), "start": START, "duration": 2000.0}
    with Session(tmp_path / "logs") as s:
        if part == "loop":
            s.start("recorder", {"bag": str(tmp_path / "bag")})
            s.start("route_provider", {**drive, "use_sim_time": True})
        else:
            s.start("route_provider", {**drive, "use_sim_time": True, "horizon": 60.0, "update_period": 10})
        s.start("planner", {"soc_target": 0.3, "use_sim_time": True})
        s.start("powertrain_sim", {**drive, "soc_initial": 0.9, "max_rate": 25.0})
        r = subprocess.run([sys.executable, str(Path(__file__).parent / "ros_params_probe.py"), part], env=s.env,
                           capture_output=True, text=True, timeout=180)
        logs = {n: s.log_text(n) for n in ("planner", "powertrain_sim", "route_provider")}
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["driving"], (out, logs)
    if part == "loop":
        # planner, live: the next plan is a replan for the new target, and the target stays
        assert out["soc_target_set"] == [True, ""] and out["soc_target_get"] == 0.5, out
        assert out["parameter_plan"] and out["later_plans_target"] == [0.5], out
        assert out["int_for_float"][0] and out["int_for_float_get"] == 20.0 and isinstance(
            out["int_for_float_get"], float), out
        for key in ("out_of_range", "outside_window", "wrong_type", "configure_time", "configure_time_cache",
                    "planner_read_only"):
            assert out[key][0], (key, out[key])
        # simulator: the drive is fixed, the stepping rate follows max_rate at once
        assert out["sim_read_only"] == [True] * 4, out
        assert out["max_rate_set"][0] and 10 < out["rate_before"] < 30, out
        # (200 steps/s from then on: not a burst to catch up on the slower start)
        assert 2.5 * out["rate_before"] < out["rate_after"] < 1.2 * 200, out
        assert out["recorder_read_only"] == [True] * 3, out
        assert out["flush_set"][0] and out["flush_get"] == 1.0, out
    else:
        assert out["route_read_only"] == [True] * 3, out
        assert out["update_period_set"][0] and out["noise_set"][0], out
        assert out["update_spacing"] == [7], out
        assert out["noise_max_dev"] is not None and out["noise_max_dev"] > 0.5, out
    assert all("Traceback" not in t for t in logs.values()), logs
    print(f"\n{part}: {json.dumps(out)}")


@pytest.mark.parametrize("strategy", ["ecms", "aecms", "cdcs"])
def test_planner_runs_every_strategy(tmp_path, strategy, vail, tables, params, solver_cfg):
    """The planner node's `strategy`: ECMS plans (and replans) like LT-DP; A-ECMS and CD-CS serve a
    set-point per step from the measured SOC without a plan. The loop never falls back and drives exactly
    as the same strategy in the in-process loop."""
    from ems_dp.runtime.closed_loop import run_inprocess
    from ems_dp.runtime.planner_core import PlannerSettings
    from ems_dp.solvers.strategies import make_strategy
    res = run_closed_loop(tmp_path / "bag", tmp_path / "logs", start=START, duration=DURATION, soc_initial=0.9,
                          soc_target=0.85, drive_file=str(VAIL), timeout=240,
                          planner_params={"strategy": strategy}, sim_params={"max_rate": 100.0})
    rec = load_recording(tmp_path / "bag")
    assert res.steps == DURATION and res.fallback_steps == 0, res
    assert res.setpoints_received == DURATION, res
    # a controller serves set-points from the simulator's first step; the planner's first waits for the
    # recorder to match (min_subscribers; under load it once matched 1.6 s into the drive, at step 164)
    steps = sorted(m.step for m in rec.setpoints)
    assert steps == list(range(int(DURATION))), steps[:12]
    # every set-point says it came from that kind of strategy (a plan's price, or the controller's)
    want = {Decision.PRICE} if strategy == "ecms" else {Decision.CONTROLLER}
    assert {m.decision for m in rec.setpoints} <= want, {m.decision for m in rec.setpoints}
    kw = ({"planner": make_strategy("ecms", params, solver_cfg)} if strategy == "ecms"
          else {"controller": make_strategy(strategy, params, solver_cfg)})
    ref = run_inprocess(LookupDP.from_config(tables, params, solver_cfg), vail.segment(START, DURATION), 0.9,
                        PlannerSettings(soc_target=0.85), **kw)
    if strategy == "ecms":
        assert rec.plans and all(m.plan_id > 0 for m in rec.setpoints)
        assert res.soc_final == pytest.approx(0.85, abs=0.005)
        # (replans are asynchronous over DDS: a plan may take effect a step later than in process)
        assert res.fuel_g == pytest.approx(ref.fuel_g, rel=2e-3)
    else:
        assert not rec.plans and all(m.plan_id == 0 for m in rec.setpoints)
        assert res.soc_final == pytest.approx(ref.soc_final, abs=1e-9)
        assert res.fuel_g == pytest.approx(ref.fuel_g, rel=1e-9)
    print(f"\n{strategy}: SOC {res.soc_final:.4f} (in process {ref.soc_final:.4f}), fuel {res.fuel_g:.1f} g")


def test_noisy_predictions_over_dds_decide_as_in_process(tmp_path, vail, tables, params, solver_cfg):
    """A noisy route provider renewing its prediction every 10 steps, the planner deciding every step at
    the simulator's driver demand, replanning on each prediction: the lockstep DDS loop makes exactly the
    in-process loop's decisions (the planner waits for each replan and each announced prediction), and
    the bag replays to the same plans and set-points."""
    from ems_dp.recording.replay import replay
    from ems_dp.runtime.closed_loop import run_inprocess
    from ems_dp.runtime.planner_core import PlannerSettings
    from ems_dp.runtime.prediction_trust import TrustSettings
    from ems_dp.vehicle.prediction import PredictionError
    route = {"noise_std": 2.0, "update_period": 10, "seed": 3}
    res = run_closed_loop(tmp_path / "bag", tmp_path / "logs", start=START, duration=DURATION, soc_initial=0.9,
                          soc_target=0.85, drive_file=str(VAIL), timeout=300, route_params=route,
                          sim_params={"max_rate": 100.0})
    lookup = LookupDP.from_config(tables, params, solver_cfg)
    trust = TrustSettings.from_config(solver_cfg)
    ref = run_inprocess(lookup, vail.segment(START, DURATION), 0.9, PlannerSettings(soc_target=0.85),
                        prediction=PredictionError(**route), trust=trust)
    assert res.steps == DURATION and res.fallback_steps == 0, res
    assert ref.triggers.get("route", 0) >= DURATION // 10 - 2, ref.triggers
    assert res.fuel_g == ref.fuel_g and res.soc_final == ref.soc_final, (res, ref)
    assert res.unmet_traction_steps == ref.unmet_traction_steps == 0
    rec = load_recording(tmp_path / "bag")
    assert len(rec.plans) == ref.replans
    out = replay(rec, lookup, trust=trust)
    assert out.identical and out.setpoints_compared == DURATION and out.execution == "demand", out
