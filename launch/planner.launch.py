"""The planner alone, for an existing vehicle stack, as a lifecycle node.

    ros2 launch ems_dp planner.launch.py namespace:=vehicle1 soc_final:=0.25
    ros2 launch ems_dp planner.launch.py activate:=false      # a lifecycle manager drives the transitions

It subscribes to ems/route and ems/battery_state and publishes ems/setpoint and ems/plan in its namespace,
/diagnostics globally, and follows /clock if use_sim_time. With `activate` (default) launch configures the
node when it starts and activates it once it is inactive; otherwise it waits unconfigured.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

ARGS = (  # name, default, description
    ("namespace", "", "namespace of the planner, e.g. vehicle1"),
    ("params_file", "", "planner parameter file ('' = the shipped config/planner.param.yaml)"),
    ("soc_final", "0.3", "final-SOC target at the end of the trip"),
    ("strategy", "ltdp", "ltdp | ecms | aecms | cdcs"),
    ("execution", "demand", "set-points decided at the driver's demand (ems/driver_demand) | the planned ones (plan)"),
    ("deterministic", "false", "wait for replans and announced predictions (a lockstep simulation); false on a "
                               "vehicle's clock"),
    ("physics_preset", "physical", "physical | paper"),
    ("vehicle_config", "", "vehicle YAML ('' = shipped)"),
    ("solver_config", "", "solver YAML ('' = shipped)"),
    ("use_sim_time", "false", "follow /clock (true against a simulator)"),
    ("activate", "true", "configure and activate at start (false: leave it to a lifecycle manager)"),
)


def _planner(context):
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGS}
    params_file = arg["params_file"] or os.path.join(get_package_share_directory("ems_dp"), "config",
                                                     "planner.param.yaml")
    planner = LifecycleNode(
        package="ems_dp", executable="planner", name="ems_planner", namespace=arg["namespace"].strip("/"),
        parameters=[params_file, {"autostart": False, "soc_target": float(arg["soc_final"]),
                                  "use_sim_time": arg["use_sim_time"].lower() in ("true", "1", "yes"),
                                  "deterministic": arg["deterministic"].lower() in ("true", "1", "yes"),
                                  "execution": arg["execution"],
                                  **{k: arg[k] for k in ("physics_preset", "vehicle_config", "solver_config",
                                                         "strategy")}}],
        output="screen", sigterm_timeout="35")     # (its drain on stopping: ros/runner.py, up to 30 s)
    actions = [planner]
    if arg["activate"].lower() in ("true", "1", "yes"):
        def change(transition):
            return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(planner),
                                               transition_id=transition))
        # Only the configure that launch asked for leads to activate (handle_once): a later
        # deactivate or manual configure, also ending in inactive, must leave the node there.
        actions += [
            RegisterEventHandler(OnStateTransition(target_lifecycle_node=planner, start_state="configuring",
                                                   goal_state="inactive",
                                                   entities=[change(Transition.TRANSITION_ACTIVATE)],
                                                   handle_once=True)),
            change(Transition.TRANSITION_CONFIGURE),
        ]
    return actions


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(n, default_value=d, description=t) for n, d, t in ARGS]
                             + [OpaqueFunction(function=_planner)])
