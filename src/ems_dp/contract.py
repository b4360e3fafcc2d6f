"""The contract between the core and its users (ROS nodes, bags, the command line), without rclpy.

Every code that the interface definitions in msg/ also define is defined here once, as an enum whose
values are the message constants (tests/test_contract.py holds them equal): operating mode, set-point
decision, plan flags, plan status, powertrain events; and the replan triggers and the execution modes,
which travel as strings. A set-point is a frozen SetPoint, the driver's request for a step a frozen
DriverDemand. Topic names are relative, so that a node namespace (`--ros-args -r __ns:=/vehicle1`)
moves a whole loop; /clock and /diagnostics are global by ROS convention.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass


class Mode(enum.IntEnum):
    """Operating mode of a step (SetPoint.MODE_*)."""

    STANDSTILL = 0   # vehicle held by the brakes, engine off
    ELECTRIC = 1     # clutch open, engine off (no fuel), motor drives / regenerates, friction brakes the rest
    HYBRID = 2       # clutch closed, engine on, engine + motor torque = request


class Flag(enum.IntFlag):
    """Per-step plan flags (Plan.FLAG_*)."""

    BRAKE_BELOW_TABLE = 1    # braking deeper than the tables' lowest power row: friction takes it
    BEYOND_DRIVETRAIN = 2    # demand the drivetrain cannot meet: planned as best effort
    SPEED_BEYOND_TABLE = 4   # speed above the tables' top speed: planned at the top speed


class Event(enum.IntFlag):
    """What the forward model saw during a step (PowertrainState.EVENT_*)."""

    CLUTCH_SLIP = 1          # vehicle below the engine's coupled speed: the clutch slips at the minimum
    ENGINE_CLAMPED = 2       # planned engine torque above full load at the actual speed
    MOTOR_SATURATED = 4      # motor torque or battery power limit reached
    UNMET_TRACTION = 8       # demand above what engine + motor deliver: the vehicle falls behind


class Execution(str, enum.Enum):
    """How the planner turns its plan into each step's set-point (planner setting `execution`)."""

    DEMAND = "demand"   # decided at the driver's measured demand of the step, against the plan's cost-to-go
    PLAN = "plan"       # the planned set-point of the step, for the predicted demand (no demand input needed)

    def __str__(self) -> str:
        return self.value


class Decision(enum.IntEnum):
    """Where a set-point came from (SetPoint.DECISION_*)."""

    PLANNED = 0      # the plan's own set-point for the predicted demand (execution `plan`)
    VALUE = 1        # decided at the measured demand against the plan's cost-to-go
    PRICE = 2        # decided at the measured demand at a constant energy price (ECMS plans; past a plan's end)
    CONTROLLER = 3   # a controller's decision (A-ECMS, CD-CS)


class PlanStatus(str, enum.Enum):
    """Outcome of a solve; the value is what JSON and logs show, `code` the Plan.STATUS_* constant."""

    OK = "ok"
    BEST_EFFORT = "best_effort"            # some steps flagged BEYOND_DRIVETRAIN / SPEED_BEYOND_TABLE
    TARGET_ADJUSTED = "target_adjusted"    # final-SOC target unreachable: the nearest reachable one used
    FAILED = "failed"                      # no plan (the message says why)

    def __str__(self) -> str:
        return self.value

    @property
    def code(self) -> int:
        return _STATUS_CODES[self]


_STATUS_CODES = {PlanStatus.OK: 0, PlanStatus.BEST_EFFORT: 1, PlanStatus.TARGET_ADJUSTED: 2, PlanStatus.FAILED: 3}


class Trigger(str, enum.Enum):
    """Why the planner replanned (Plan.trigger)."""

    INITIAL = "initial"
    ROUTE = "route"
    SOC_DRIFT = "soc_drift"
    PERIODIC = "periodic"
    PARAMETER = "parameter"    # a planning parameter (the final-SOC target) was changed at runtime

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class SetPoint:
    """Powertrain set-point for one drive step (SI units; see msg/SetPoint.msg)."""

    step: int                 # drive step index
    gear: int                 # 1..G, 0 = neutral (standstill)
    mode: Mode
    t_ice: float              # N m, engine torque (>= 0)
    t_em: float               # N m, motor torque, feed-forward (motoring > 0)
    soc_predicted: float = float("nan")   # -, planned SOC at the end of the step
    plan_id: int = 0
    route_id: int = 0
    equivalence_factor: float = float("nan")  # -, energy price of the decision: fuel-equivalent of 1 J of battery
                                              # energy is s / LHV kg (nan: none)
    demand_power: float = float("nan")        # W, the driver's wheel power it was decided for (nan: planned)
    decision: int = 0                         # Decision code

    @property
    def engine_on(self) -> bool:
        """Engine coupled and fuelled."""
        return self.mode == Mode.HYBRID


@dataclass(frozen=True)
class RouteUpdate:
    """A route prediction as the planner takes it (SI; see msg/RoutePrediction.msg): sample speeds,
    elevations and slopes every time_step s from drive step start_step on; validated by
    PlannerCore.accept_route."""

    route_id: int             # trip the prediction belongs to (a new id starts a new trip)
    start_step: int           # drive step index of the first sample
    start_time: float         # s, drive time of the first sample
    time_step: float          # s between samples
    speed: object             # m/s per sample (array-like)
    elevation: object         # m per sample (empty: no absolute elevation)
    slope: object             # -, sin of the road slope per sample
    ends_trip: bool           # the last sample is the trip's end
    stamp: float              # s, header stamp (must not go backwards within a trip)
    trip_distance: float = 0.0    # m from the first sample to the trip's end (0: unknown)
    next_update_step: int = 0     # step the source sends its next prediction at (0: not announced)


@dataclass(frozen=True)
class DriverDemand:
    """The driver's request for one drive step, known to the powertrain before the step is driven (SI;
    see msg/DriverDemand.msg)."""

    step: int                 # drive step index
    power: float              # W at the wheels, mean over the step (< 0 braking)
    speed: float              # m/s, mean vehicle speed over the step
    stopped: bool = False     # standstill step: the brakes hold the car
    air_density: float = 0.0  # kg/m^3 the engine breathes in the step (its full load); 0: not measured


# Topics, relative to the node's namespace
TOPIC_ROUTE = "ems/route"
TOPIC_BATTERY = "ems/battery_state"
TOPIC_SETPOINT = "ems/setpoint"
TOPIC_DEMAND = "ems/driver_demand"
TOPIC_PLAN = "ems/plan"
TOPIC_STATE = "ems/powertrain_state"
TOPIC_CLOCK = "/clock"
TOPIC_DIAGNOSTICS = "/diagnostics"
