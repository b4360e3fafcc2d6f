"""Job: build, load or check the LT-DP tables of a configuration."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ems_dp.app.setup import Setup
from ems_dp.solvers.ltdp.table_cache import cache_path, table_key
from ems_dp.solvers.ltdp.tables import Tables


@dataclass(frozen=True)
class TablesResult:
    """The tables of a configuration and where they are cached."""

    tables: Tables
    path: Path                 # cache file

    def to_dict(self) -> dict:
        """`ems-dp tables --json`."""
        t = self.tables
        return {"path": str(self.path), "key": t.key, "size_mb": t.nbytes / 1e6, "shape": list(t.gear.shape),
                "power_w": [float(t.power[0]), float(t.power[-1])], "speed_kmh": [0.0, float(t.speed[-1] * 3.6)],
                "d_energy_j": [t.m_min * t.energy_step, (t.m_min + t.n_m - 1) * t.energy_step],
                "feasible_fraction": float((t.gear > 0).mean()), "build_seconds": t.build_seconds}


def build_tables(setup: Setup, rebuild: bool = False, check: bool = False) -> TablesResult:
    """The tables from the cache, or built and cached. rebuild: discard the cache first; check: only load
    and verify (CacheError if missing or invalid)."""
    path = cache_path(table_key(setup.vehicle, setup.solver), setup.cache_dir)
    if rebuild and path.exists():
        path.unlink()
    return TablesResult(tables=setup.tables(rebuild=not check), path=path)
