"""Parameter declarations shared by the ems_dp nodes: descriptors with ranges, and the config parameters
that every node modelling the vehicle or the time grid takes (the same names and meaning everywhere)."""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.parameter import Parameter

from ems_dp.config import PRESETS, SolverConfig, VehicleConfig, load_solver_config, load_vehicle_config
from ems_dp.errors import EmsDpError


def float_range(description: str, lo: float, hi: float, read_only: bool = False) -> ParameterDescriptor:
    """A float parameter's descriptor: rclpy refuses values outside [lo, hi] at start and at `param set`."""
    return ParameterDescriptor(description=description, read_only=read_only,
                               floating_point_range=[FloatingPointRange(from_value=float(lo), to_value=float(hi))])


def int_range(description: str, lo: int, hi: int, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=read_only,
                               integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi))])


def text(description: str, choices: tuple[str, ...] | None = None, read_only: bool = False) -> ParameterDescriptor:
    """A string parameter; with `choices`, they are listed in the description (checked by `choice`)."""
    if choices:
        description = f"{description}: {' | '.join(choices)}"
    return ParameterDescriptor(description=description, read_only=read_only)


def choice(node, name: str, choices: tuple[str, ...]) -> str:
    """The value of string parameter `name`; EmsDpError naming it unless it is one of `choices`."""
    value = node.get_parameter(name).value
    if value not in choices:
        raise EmsDpError(f"parameter '{name}' must be one of {', '.join(choices)}, got {value!r}")
    return value


def declarer(node):
    """node.declare_parameter, except that an integer given for a float parameter is taken as that float,
    at start (`-p duration:=300`, a launch argument) and at runtime (`ros2 param set ... 300`)."""
    def coerce(params):
        out = []
        for p in params:
            if p.type_ == Parameter.Type.INTEGER and node.has_parameter(p.name) \
                    and node.get_parameter(p.name).type_ == Parameter.Type.DOUBLE:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            out.append(p)
        return out

    node.add_pre_set_parameters_callback(coerce)

    def declare(name: str, default, descriptor: ParameterDescriptor):
        # rclpy keeps the --ros-args -p values here until they are declared and has no public way to read
        # or convert them (no implicit int -> double cast: ros2/rclcpp#979, rclpy alike); declaring the
        # parameter first and setting it after would run the set callbacks on a half-built node
        overrides = node._parameter_overrides
        ov = overrides.get(name)
        if isinstance(default, float) and ov is not None and ov.type_ == Parameter.Type.INTEGER:
            overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(ov.value))
        return node.declare_parameter(name, default, descriptor)
    return declare


def min_subscribers(before: str) -> ParameterDescriptor:
    """The nodes' `min_subscribers` parameter (see interfaces.unmatched): `before` what it waits."""
    return int_range(f"{before}, wait until it has this many subscribers matched (a recorded loop: 2, the "
                     "recorder and the node it feeds): what is sent before a recorder matched never reaches the "
                     "bag", 0, 100, read_only=True)


CONFIG_PARAMS = ("vehicle_config", "physics_preset", "solver_config")


def declare_config_params(declare, read_only: bool = True) -> None:
    """vehicle_config, physics_preset, solver_config (declare: from `declarer`). Nodes that read them once
    at start declare them read-only; the planner reads them at configure and refuses changes otherwise."""
    declare("vehicle_config", "", text("vehicle YAML ('' = the shipped config/vehicle.yaml)", read_only=read_only))
    declare("physics_preset", "physical",
            text("physics preset applied on top of the vehicle YAML", PRESETS, read_only=read_only))
    declare("solver_config", "", text("solver YAML ('' = the shipped config/solver.yaml)", read_only=read_only))


def load_node_config(node) -> tuple[VehicleConfig, SolverConfig]:
    """The vehicle and solver configuration the config parameters name (EmsDpError if invalid)."""
    gp = node.get_parameter
    choice(node, "physics_preset", PRESETS)
    vehicle = load_vehicle_config(gp("vehicle_config").value or None, gp("physics_preset").value)
    solver = load_solver_config(gp("solver_config").value or None)
    return vehicle, solver
