"""What one closed-loop drive over DDS did: one typed summary for the simulator node that measures it, the
launcher that runs the processes and the application job that adds the recording's statistics.

The simulator writes it as JSON (its `summary_file`, and the values of its last diagnostics); the
launcher reads it back with `LoopSummary.from_dict` and adds its own fields, `app.loop` the recording's.
Each field says its unit in its name or its comment.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from ems_dp.errors import EmsDpError

NAN = float("nan")


@dataclass(frozen=True)
class LoopSummary:
    """One closed-loop drive (see the module doc)."""

    # what the simulated powertrain measured (vehicle.metrics.consumption and the simulator's counts)
    steps: int                       # steps driven
    distance_km: float
    fuel_g: float
    soc_final: float                 # -
    fuel_l_per_100km: float
    battery_kwh_per_100km: float
    total_energy_mj: float
    co2_g_per_km: float
    fallback_steps: int              # steps driven on the simulator's own rule
    missing_setpoints: int
    invalid_setpoints: int           # refused (on arrival over ROS, at the step in-process)
    late_setpoints: int
    overruns: int                    # realtime: steps the simulator itself began after their deadline
    setpoints_received: int
    unmet_traction_steps: int        # steps the powertrain fell short of the driver's demand
    speed_max_error_mps: float       # largest gap between the car and the trace
    speed_rms_error_mps: float
    engine_starts: int
    gear_shifts: int
    wall_s: float                    # s of the simulator's drive loop
    setpoint_wait_p50_s: float       # s the simulator waited for a set-point, median
    setpoint_wait_max_s: float
    mode: str                        # lockstep | realtime
    published: dict = field(default_factory=dict)    # topic -> messages the simulator published
    # what the launcher adds (ros.launch.run_closed_loop)
    loop_wall_s: float = NAN         # s from the simulator's start to its exit
    bag: str = ""
    domain_id: int = -1
    # what the recording adds (app.loop; recording.replay.summarize)
    replans: int = 0
    triggers: dict = field(default_factory=dict)     # replan trigger -> plans
    solve_p50_ms: float = NAN
    solve_p99_ms: float = NAN
    solve_max_ms: float = NAN
    setpoint_latency_p50_ms: float = NAN             # battery state -> set-point, in the bag
    setpoint_latency_max_ms: float = NAN
    setpoint_latency_during_replans_max_ms: float = NAN
    steps_during_replans: int = 0
    messages: dict = field(default_factory=dict)     # topic -> messages in the bag

    def to_dict(self) -> dict:
        """JSON-ready (`ems-dp loop --json`)."""
        return dataclasses.asdict(self)

    def measured(self) -> dict:
        """The simulator's own fields, JSON-ready (its summary file and last diagnostics; the launcher's
        and the recording's are added later, from_dict gives them their defaults)."""
        return {k: v for k, v in self.to_dict().items() if k in SIMULATOR_FIELDS}

    @classmethod
    def from_dict(cls, d: dict) -> "LoopSummary":
        """From to_dict's output (a summary file); EmsDpError naming a missing or unknown field."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise EmsDpError(f"loop summary: unknown field(s) {', '.join(unknown)}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise EmsDpError(f"loop summary: {exc}") from None

    def with_recording(self, recorded: dict) -> "LoopSummary":
        """This summary with the recording's statistics (recording.replay.summarize's keys that are fields)."""
        names = {f.name for f in dataclasses.fields(self)} - {"steps", "fuel_g", "soc_final", "distance_km",
                                                               "fallback_steps"}
        return dataclasses.replace(self, **{k: v for k, v in recorded.items() if k in names})


# the fields the simulator measures (the ones without a default, and the messages it published)
SIMULATOR_FIELDS = tuple(f.name for f in dataclasses.fields(LoopSummary) if f.default is dataclasses.MISSING
                         and f.default_factory is dataclasses.MISSING) + ("published",)
