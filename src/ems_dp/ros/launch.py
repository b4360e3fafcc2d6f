"""Start the ems_dp nodes as separate processes over DDS (what `ros2 launch` would do).

ros2launch is not installable here, so the closed-loop demo and the tests use this small launcher. It
imports no rclpy: it builds the environment of the colcon install tree and starts one Python process
per node with `--ros-args --params-file config/<node>.param.yaml` plus overrides.
"""
from __future__ import annotations

import dataclasses
import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ems_dp.config import PACKAGE_ROOT, default_config_dir
from ems_dp.runtime.loop_summary import LoopSummary

NODES = {
    "planner": "ems_dp.ros.planner_node",
    "powertrain_sim": "ems_dp.ros.powertrain_sim_node",
    "route_provider": "ems_dp.ros.route_provider_node",
    "recorder": "ems_dp.ros.recorder_node",
}


# subscribers of each simulator stream and of the set-points in a recorded loop: the recorder, and the
# planner, route provider or simulator (see run_closed_loop)
LOOP_SUBSCRIBERS = 2


def install_dir() -> Path:
    env = os.environ.get("EMS_DP_ROS_INSTALL")
    return Path(env) if env else PACKAGE_ROOT / "ros2_ws" / "install"


def ros_env(domain_id: int | None = None, base: dict | None = None) -> dict:
    """Environment for a node process: the message package from the install tree, the venv's ROS."""
    env = dict(os.environ if base is None else base)
    inst = install_dir() / "ems_dp_msgs"
    if not (inst / "share" / "ems_dp_msgs").is_dir():
        raise FileNotFoundError(f"{inst}: ems_dp_msgs is not built; run `make setup`")
    py = f"python{sys.version_info.major}.{sys.version_info.minor}"

    def prepend(key, value):
        env[key] = value + (os.pathsep + env[key] if env.get(key) else "")

    prepend("PYTHONPATH", str(inst / "lib" / py / "site-packages"))
    prepend("LD_LIBRARY_PATH", str(inst / "lib"))
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(inst), sys.prefix])
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(1, 101))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # UDP only (config/fastdds_udp.xml): Fast DDS's shared-memory transport keeps port files of SIGKILLed
    # processes in /dev/shm, and a later participant that reuses such a port can be left without data.
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(default_config_dir() / "fastdds_udp.xml"))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def loop_remaps(namespace: str) -> list[str]:
    """--ros-args remappings that put one closed loop into `namespace` (e.g. /vehicle1): the node namespace,
    which moves every contract topic, and /clock and /diagnostics, which each simulated vehicle has its own
    of (two simulators on one /clock would tear each other's time base). Empty namespace: none."""
    if not namespace:
        return []
    ns = "/" + namespace.strip("/")
    return ["-r", f"__ns:={ns}", "-r", f"/clock:={ns}/clock", "-r", f"/diagnostics:={ns}/diagnostics"]


def node_command(node: str, params: dict | None = None, param_file: Path | None = None,
                 namespace: str = "") -> list[str]:
    cmd = [sys.executable, "-m", NODES[node], "--ros-args", *loop_remaps(namespace)]
    pf = param_file or default_config_dir() / f"{node}.param.yaml"
    if pf.is_file():
        cmd += ["--params-file", str(pf)]
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, str):
            v = "'" + v.replace("'", "''") + "'"     # YAML string, also when empty or numeric-looking
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(json.dumps(x) for x in v) + "]"
        cmd += ["-p", f"{k}:={v}"]
    return cmd


@dataclass
class Launched:
    name: str
    proc: subprocess.Popen
    log: Path


@dataclass
class Session:
    """A set of node processes sharing one ROS domain; logs go to log_dir/<node>.log."""

    log_dir: Path
    domain_id: int = field(default_factory=lambda: random.randint(1, 101))
    procs: dict = field(default_factory=dict)
    namespace: str = ""        # every node of the session in this namespace (see loop_remaps)

    def __post_init__(self):
        self.log_dir = Path(self.log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = ros_env(self.domain_id)

    def start(self, node: str, params: dict | None = None, name: str | None = None, nice: int = 0) -> Launched:
        """Start a node process; `nice` > 0 lowers its CPU priority (e.g. a simulator below the planner)."""
        name = name or node
        log = self.log_dir / f"{name}.log"
        fh = open(log, "ab")
        proc = subprocess.Popen(node_command(node, params, namespace=self.namespace), env=self.env, stdout=fh,
                                stderr=subprocess.STDOUT, cwd=str(PACKAGE_ROOT), start_new_session=True,
                                preexec_fn=(lambda: os.nice(nice)) if nice else None)
        fh.close()
        self.procs[name] = Launched(name, proc, log)
        return self.procs[name]

    def stop(self, name: str, sig=signal.SIGINT, timeout: float = 30.0) -> int | None:
        """Signal a node and wait for it (it drains first: runner.ACK_TIMEOUT, DRAIN_MAX); killed after
        `timeout` s."""
        lp = self.procs.get(name)
        if lp is None or lp.proc.poll() is not None:
            return lp.proc.returncode if lp else None
        lp.proc.send_signal(sig)
        try:
            return lp.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            lp.proc.kill()
            return lp.proc.wait(5)

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.stop(name)

    def wait(self, name: str, timeout: float) -> int | None:
        try:
            return self.procs[name].proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def log_text(self, name: str) -> str:
        return self.procs[name].log.read_text(errors="replace")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop_all()


def run_closed_loop(bag: Path, log_dir: Path, start: float = 0.0, duration: float = 0.0, soc_initial: float = 0.9,
                    soc_target: float = 0.3, mode: str = "lockstep", drive_file: str = "", timeout: float = 600.0,
                    planner_params: dict | None = None, sim_params: dict | None = None,
                    route_params: dict | None = None, sim_nice: int = 10, node_nice: int = 0, progress=None,
                    namespace: str = "",
                    domain_id: int | None = None, while_driving: Callable[[Session, Path], None] | None = None
                    ) -> LoopSummary:
    """Route provider + planner + simulator + recorder over DDS; returns the simulator's summary with the
    loop's wall time, bag and domain.

    The simulator runs at a lower CPU priority (sim_nice): in lockstep it would otherwise take every
    cycle it can and the planner's replans would measure the test harness, not the planner. node_nice: the
    other nodes' (< 0, a higher priority, needs the privilege: the loop above other load).
    namespace: run the loop in it (loop_remaps); domain_id: the ROS domain (default: a random one).
    while_driving(session, summary_file): called once the simulator is started, before it is waited for
    (a fault to inject: stop or kill a node); summary_file appears when the drive has ended.
    """
    log_dir = Path(log_dir)
    bag = Path(bag)
    if bag.exists() and any(bag.iterdir()):
        raise FileExistsError(f"bag directory {bag} exists and is not empty: choose another --bag")
    summary_file = log_dir / "summary.json"
    if summary_file.exists():
        summary_file.unlink()
    drive = {"drive_file": drive_file, "start": float(start), "duration": float(duration)}
    session = Session(log_dir, namespace=namespace) if domain_id is None else \
        Session(log_dir, domain_id=domain_id, namespace=namespace)
    with session as s:
        s.start("recorder", {"bag": str(bag)}, nice=node_nice)
        # planner and route provider follow the simulator's /clock, so that header-stamp watchdogs
        # compare like with like
        s.start("route_provider", {**drive, "use_sim_time": True, "min_subscribers": LOOP_SUBSCRIBERS,
                                   **(route_params or {})}, nice=node_nice)
        # lockstep: the planner waits for its replans and announced predictions (the in-process decisions
        # exactly); on the clock it decides at once
        s.start("planner", {"soc_target": float(soc_target), "use_sim_time": True,
                            "deterministic": mode == "lockstep", "min_subscribers": LOOP_SUBSCRIBERS,
                            **(planner_params or {})}, nice=node_nice)
        t0 = time.monotonic()
        # every stream of the simulator has two subscribers (the recorder; the planner or the route
        # provider), the planner's set-points too (the recorder, the simulator): none is sent before they
        # are matched
        s.start("powertrain_sim", {**drive, "soc_initial": float(soc_initial), "mode": mode,
                                   "summary_file": str(summary_file), "min_subscribers": LOOP_SUBSCRIBERS,
                                   **(sim_params or {})}, nice=sim_nice)
        if progress:
            progress(f"closed loop running (ROS_DOMAIN_ID={s.domain_id}, logs in {log_dir})")
        if while_driving:
            while_driving(s, summary_file)
        rc = s.wait("powertrain_sim", timeout)
        wall = time.monotonic() - t0
        # the simulator exits once every subscriber (the recorder) has acknowledged its messages, the
        # planner and the route provider on SIGINT once theirs are; the recorder then drains its queue
        s.stop("route_provider")
        s.stop("planner")
        rc_rec = s.stop("recorder")
        if rc is None:
            raise TimeoutError(f"closed loop did not finish within {timeout} s; see {log_dir}")
        if rc != 0 or not summary_file.exists():
            raise RuntimeError(f"powertrain simulator exited with {rc}; see {s.procs['powertrain_sim'].log}")
        if rc_rec != 0 or not (bag / "metadata.yaml").exists():
            raise RuntimeError(f"recorder exited with {rc_rec} and no complete bag; see {s.procs['recorder'].log}")
    summary = LoopSummary.from_dict(json.loads(summary_file.read_text()))
    return dataclasses.replace(summary, loop_wall_s=wall, bag=str(bag), domain_id=s.domain_id)
