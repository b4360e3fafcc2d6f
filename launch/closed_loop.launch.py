"""Closed loop on one drive: route provider, planner, simulated powertrain and recorder.

    ros2 launch ems_dp closed_loop.launch.py duration:=1903 bag:=bags/demo
    ros2 launch ems_dp closed_loop.launch.py namespace:=vehicle1     # a second loop in the same domain

The defaults are the shipped parameter files' scenario (the README's demo). It shuts down when the drive
ends; the recorder then closes its bag. With a namespace, /clock and /diagnostics move into it too: every
simulated vehicle has its own clock.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGS = (  # name, default, description
    ("drive_file", "", "drive CSV ('' = the shipped Vail-Golden drive)"),
    ("start", "0.0", "segment start, s"),
    ("duration", "1903.0", "segment duration, s (0 = to the end of the drive)"),
    ("soc_initial", "0.9", "initial SOC"),
    ("soc_final", "0.3", "final-SOC target at the end of the drive"),
    ("strategy", "ltdp", "planner strategy: ltdp | ecms | aecms | cdcs"),
    ("execution", "demand", "set-points decided at the driver's demand | the planned ones (plan)"),
    ("mode", "lockstep", "lockstep | realtime (the planner is deterministic in lockstep only)"),
    ("profile", "trace", "predicted speed: trace | segment_mean | speed_limit (navigation-grade)"),
    ("segment_length", "500.0", "m, road segment of the navigation-grade profiles"),
    ("noise_std", "0.0", "m/s, AR(1) speed prediction noise"),
    ("speed_bias", "0.0", "relative speed error of the prediction"),
    ("max_rate", "200.0", "lockstep: at most this many steps per wall second (0 = unlimited)"),
    ("speed_factor", "1.0", "realtime: drive seconds per wall second"),
    ("physics_preset", "physical", "physical | paper"),
    ("vehicle_config", "", "vehicle YAML ('' = shipped)"),
    ("solver_config", "", "solver YAML ('' = shipped)"),
    ("bag", "", "bag directory to write ('' = bags/ems_dp_<time>)"),
    ("namespace", "", "namespace of the whole loop, e.g. vehicle1 ('' = none)"),
    ("use_sim_time", "true", "planner and route provider follow the simulator's /clock"),
)


def _param_file(node):
    return os.path.join(get_package_share_directory("ems_dp"), "config", f"{node}.param.yaml")


def _nodes(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGS}
    num = {k: float(arg[k]) for k in ("start", "duration", "soc_initial", "soc_final", "max_rate", "speed_factor",
                                      "segment_length", "noise_std", "speed_bias")}
    sim_time = arg["use_sim_time"].lower() in ("true", "1", "yes")
    ns = arg["namespace"].strip("/")
    remaps = [("/clock", f"/{ns}/clock"), ("/diagnostics", f"/{ns}/diagnostics")] if ns else []
    config = {k: arg[k] for k in ("physics_preset", "vehicle_config", "solver_config")}
    drive = {"drive_file": arg["drive_file"], "start": num["start"], "duration": num["duration"]}

    def node(executable, params):
        # a stopping node drains (ros/runner.py: its subscribers' acks up to 20 s, its input until quiet, up
        # to 10 s): launch's default 5 s before SIGTERM cut the recorder's drain short
        return Node(package="ems_dp", executable=executable, name=f"ems_{executable}", namespace=ns,
                    parameters=[_param_file(executable), params], remappings=remaps, output="screen",
                    sigterm_timeout="35")

    recorder = node("recorder", {"bag": arg["bag"]} if arg["bag"] else {})
    route = node("route_provider", {**config, **drive, "use_sim_time": sim_time, "profile": arg["profile"],
                                    **{k: num[k] for k in ("segment_length", "noise_std", "speed_bias")},
                                    "min_subscribers": 2})
    planner = node("planner", {**config, "soc_target": num["soc_final"], "strategy": arg["strategy"],
                               "execution": arg["execution"], "deterministic": arg["mode"] == "lockstep",
                               "use_sim_time": sim_time, "min_subscribers": 2})
    sim = node("powertrain_sim", {**config, **drive, "soc_initial": num["soc_initial"], "mode": arg["mode"],
                                  "max_rate": num["max_rate"], "speed_factor": num["speed_factor"],
                                  # the recorder and the planner (or route provider) on every stream before
                                  # the drive starts: nothing sent before the recorder matched is recorded
                                  "min_subscribers": 2})
    done = RegisterEventHandler(OnProcessExit(target_action=sim, on_exit=[
        EmitEvent(event=Shutdown(reason="the drive ended"))]))
    return [recorder, route, planner, sim, done]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(n, default_value=d, description=t) for n, d, t in ARGS]
                             + [OpaqueFunction(function=_nodes)])
