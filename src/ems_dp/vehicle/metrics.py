"""Consumption metrics of paper Table IV, with eq. 41-42 corrected.

- eq. 41: E_total = E_electric + E_fuel = dSOC * E_battery,nom + m_fuel * H_i. The paper's bracket puts
  dSOC in front of both terms; the fuel energy does not scale with the SOC change. H_i is the lower
  heating value (the paper says "higher", but H_i denotes the lower one and is what engine maps use).
- eq. 42: m_CO2 = 110 g/MJ * E_electric + 3.17 kg/kg * m_fuel. The paper prints 31.733 g/kg, which is
  a typo for ~3173 g/kg (gasoline is ~86.5 % carbon by mass: 0.865 * 44/12 = 3.17).
Electricity is counted at the battery (charging losses neglected, as in the paper).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ems_dp.vehicle.params import MODE_HYBRID, Params


@dataclass(frozen=True)
class Consumption:
    """Table IV figures of a drive (field names are the `compare --json` keys)."""

    soc_final: float                 # -
    fuel_g: float                    # g
    fuel_l_per_100km: float          # L / 100 km (nan for a drive of no distance, as the two below)
    battery_kwh_per_100km: float     # kWh / 100 km, from the battery
    total_energy_mj: float           # MJ, eq. 41 corrected
    co2_g_per_km: float              # g / km, eq. 42 corrected

    def to_dict(self) -> dict:
        return asdict(self)


def consumption(params: Params, distance: float, soc_initial: float, soc_final: float,
                fuel_kg: float) -> Consumption:
    """Table IV figures for a drive of `distance` m from soc_initial to soc_final (-) on fuel_kg (kg)."""
    km = distance / 1e3
    e_el = (soc_initial - soc_final) * params.e_cap               # J, from the battery
    fuel_l = fuel_kg / params.fuel_density * 1e3                    # L
    e_total = e_el + fuel_kg * params.lhv                          # J, eq. 41 corrected
    co2 = params.co2_el * e_el + params.co2_fuel * fuel_kg         # kg, eq. 42 corrected
    return Consumption(
        soc_final=soc_final,
        fuel_g=fuel_kg * 1e3,
        fuel_l_per_100km=fuel_l / km * 100.0 if km > 0 else float("nan"),
        battery_kwh_per_100km=e_el / 3.6e6 / km * 100.0 if km > 0 else float("nan"),
        total_energy_mj=e_total / 1e6,
        co2_g_per_km=co2 * 1e3 / km if km > 0 else float("nan"),
    )


def engine_starts(mode: np.ndarray, engine_on: bool = False) -> np.ndarray:
    """1 where the engine starts (a hybrid step after a non-hybrid one, or the first step if the engine was
    off before it), else 0, per step of `mode`."""
    on = np.asarray(mode) == MODE_HYBRID
    before = np.concatenate([[engine_on], on[:-1]])
    return (on & ~before).astype(float)


def is_gear_shift(last_gear: int, gear: int) -> bool:
    """A shift between two gears: `gear` (0 = neutral) differs from the last gear engaged before it;
    into and out of neutral are no shifts (a stop in 2nd that pulls away in 1st is one)."""
    return last_gear > 0 and gear > 0 and gear != last_gear


def shift_steps(gear: np.ndarray, last_gear: int = 0) -> np.ndarray:
    """1 where a step shifts (is_gear_shift against the last gear engaged before it; last_gear: the one
    engaged before the first step, 0 = none), else 0, per step of `gear`."""
    g = np.asarray(gear, dtype=int)
    out = np.zeros(g.size)
    last = int(last_gear)
    for k in np.flatnonzero(g > 0):
        out[k] = is_gear_shift(last, int(g[k]))
        last = int(g[k])
    return out


def gear_shifts(gear: np.ndarray) -> int:
    """Shifts (is_gear_shift) over a sequence of gears per step."""
    return int(shift_steps(gear).sum())


def drivability(gear: np.ndarray, mode: np.ndarray, engine_on: bool = False) -> dict:
    """Engine starts and gear shifts of a drive's steps (the `engine_starts` and `gear_shifts` metrics)."""
    return {"engine_starts": int(engine_starts(mode, engine_on).sum()), "gear_shifts": gear_shifts(gear)}


def relative_error_pct(a: float, ref: float) -> float:
    """Signed error of a against ref, percent."""
    return (a - ref) / abs(ref) * 100.0 if ref != 0 else float("nan")


OPTIMUM_FLOOR_KG = 0.1     # kg: below it a fuel difference is taken relative to this, not to the optimum's fuel


def vs_optimum_pct(fuel_kg: float, optimum_kg: float) -> float:
    """Fuel at equal final SOC against the optimum's, percent of the optimum's fuel (at least
    OPTIMUM_FLOOR_KG: a short or downhill drive needs almost none, or less than none once the SOC it ends
    above the target is credited, and a percentage of that says nothing)."""
    return (fuel_kg - optimum_kg) / max(abs(optimum_kg), OPTIMUM_FLOOR_KG) * 100.0


@dataclass(frozen=True)
class Metric:
    """One row of the consumption tables: the `consumption` key, its label (paper Table IV), its format."""

    key: str
    label: str
    fmt: str
    compared: bool = True      # a relative difference between two runs means something (not for the SOC)

    def format(self, value: float) -> str:
        return self.fmt.format(value)


# Every table of consumption figures (compare, loop, replay, report) lists these rows, in this order.
METRICS = (
    Metric("soc_final", "SOC_final", "{:.4f}", compared=False),
    Metric("fuel_l_per_100km", "fuel / l/100km", "{:.3f}"),
    Metric("fuel_g", "fuel / g", "{:.1f}"),
    Metric("battery_kwh_per_100km", "E_battery / kWh/100km", "{:.3f}"),
    Metric("total_energy_mj", "E_total / MJ", "{:.3f}"),
    Metric("co2_g_per_km", "m_CO2 / g/km", "{:.2f}"),
    Metric("engine_starts", "engine starts", "{:.0f}", compared=False),
    Metric("gear_shifts", "gear shifts", "{:.0f}", compared=False),
)


def differences_pct(a: dict, ref: dict) -> dict:
    """Signed relative difference of a against ref, percent, for every compared metric both hold."""
    return {m.key: relative_error_pct(a[m.key], ref[m.key]) for m in METRICS
            if m.compared and m.key in a and m.key in ref}
