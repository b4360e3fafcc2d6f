"""The configuration a job runs with: vehicle, solver, model parameters, the table cache, logging."""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ems_dp.config import SolverConfig, VehicleConfig, load_solver_config, load_vehicle_config
from ems_dp.errors import EmsDpError
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.table_cache import load_or_build
from ems_dp.solvers.ltdp.tables import Tables
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.solvers.strategies import make_strategy
from ems_dp.vehicle.params import Params, build_params
from ems_dp.vehicle.route import Drive, load_drive, shipped_drive
from ems_dp.vehicle.validation import check_soc_window


def _silent(msg: str) -> None:
    pass


@dataclass
class Setup:
    """Loaded configuration shared by the jobs.

    log(msg): where progress messages go (default: nowhere); show_progress: progress bars for long steps
    (standard DP, replay) on stderr.
    """

    vehicle: VehicleConfig
    solver: SolverConfig
    params: Params
    cache_dir: Path | None = None
    log: Callable[[str], None] = _silent
    show_progress: bool = False
    vehicle_file: str = ""     # the YAML files it was loaded from ('' = shipped), for the node processes
    solver_file: str = ""
    _tables: Tables | None = field(default=None, repr=False)

    @classmethod
    def load(cls, vehicle_config=None, preset: str | None = None, solver_config=None, cache_dir=None,
             log: Callable[[str], None] | None = None, show_progress: bool = False) -> "Setup":
        """Load and validate the vehicle YAML (with a physics preset) and the solver YAML; None = shipped."""
        vehicle = load_vehicle_config(vehicle_config, preset)
        return cls(vehicle=vehicle, solver=load_solver_config(solver_config), params=build_params(vehicle),
                   cache_dir=Path(cache_dir) if cache_dir else None, log=log or _silent,
                   show_progress=show_progress,
                   vehicle_file=str(Path(vehicle_config).resolve()) if vehicle_config else "",
                   solver_file=str(Path(solver_config).resolve()) if solver_config else "")

    def node_params(self) -> dict:
        """The config parameters that give an ems_dp node this configuration (ros/params.py)."""
        return {"vehicle_config": self.vehicle_file, "physics_preset": self.vehicle.preset,
                "solver_config": self.solver_file}

    def tables(self, rebuild: bool = True) -> Tables:
        """The LT-DP tables of this configuration, from the cache or built (rebuild=False: CacheError instead)."""
        if self._tables is None:
            self._tables = load_or_build(self.vehicle, self.solver, self.params, self.cache_dir, rebuild=rebuild,
                                         log=self.log)
        return self._tables

    def lookup(self) -> LookupDP:
        return make_strategy("ltdp", self.params, self.solver, self.tables())

    def standard(self) -> StandardDP:
        return make_strategy("dp", self.params, self.solver)

    def drive(self, path=None, start: float = 0.0, duration: float | None = None) -> Drive:
        """A segment of a drive CSV (default the shipped drive) on the solver's time step."""
        d = load_drive(path or shipped_drive(), dt_expected=self.solver["time_step"])
        return d.segment(start, duration)

    def check_soc(self, soc_initial: float, soc_final: float) -> None:
        """EmsDpError unless both SOCs lie in the battery's usable window."""
        why = check_soc_window(self.params, soc_initial, soc_final)
        if why:
            raise EmsDpError(why)

    def progress(self, label: str):
        """A progress(done, total) callback for a long step, or None."""
        if not self.show_progress:
            return None
        from ems_dp.progress import Progress
        return Progress(label, stream=sys.stderr)
