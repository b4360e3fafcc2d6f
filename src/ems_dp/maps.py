"""Engine fuel map and motor loss map: CSV loading, validation and scaling (config, not code).

Map CSVs have '#' comment lines, then a header `speed_rad_s,max_torque_nm,<quantity>@<torque>nm,...`
and one row per speed. Axes must be strictly increasing, values finite. Everything is converted to SI
arrays (rad/s, N m, kg/s, W) used by the numba model kernels.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError

_COL = re.compile(r"^(?P<q>[a-z_]+)@(?P<t>[-+0-9.eE]+)nm$")


@dataclass(frozen=True)
class RawMap:
    speed: np.ndarray        # rad/s
    max_torque: np.ndarray   # N m, by speed
    torque: np.ndarray       # N m, column axis
    values: np.ndarray       # [speed, torque]
    quantity: str


def read_map_csv(path: Path, quantity: str) -> RawMap:
    """Read and validate a speed x torque map CSV; `quantity` is the expected column prefix."""
    src = str(path)
    try:
        lines = [ln.strip() for ln in Path(path).read_text().splitlines()]
    except OSError as exc:
        raise ConfigError(f"{src}: cannot read map ({exc.strerror})") from None
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if len(lines) < 3:
        raise ConfigError(f"{src}: map needs a header and at least two rows")
    header = lines[0].split(",")
    if header[:2] != ["speed_rad_s", "max_torque_nm"]:
        raise ConfigError(f"{src}: header must start with 'speed_rad_s,max_torque_nm', got {lines[0][:40]!r}")
    torques = []
    for name in header[2:]:
        m = _COL.match(name)
        if not m or m.group("q") != quantity:
            raise ConfigError(f"{src}: column '{name}' is not '{quantity}@<torque>nm'")
        torques.append(float(m.group("t")))
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        parts = ln.split(",")
        if len(parts) != len(header):
            raise ConfigError(f"{src}: data row {i - 1} has {len(parts)} fields, header has {len(header)}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise ConfigError(f"{src}: data row {i - 1} has a non-numeric field") from None
    a = np.array(rows)
    if not np.all(np.isfinite(a)):
        r = int(np.argwhere(~np.isfinite(a))[0][0]) + 1
        raise ConfigError(f"{src}: data row {r} has a NaN or infinite value")
    t = np.array(torques)
    for name, axis in (("speed_rad_s", a[:, 0]), ("torque columns", t)):
        if np.any(np.diff(axis) <= 0):
            raise ConfigError(f"{src}: {name} axis must be strictly increasing")
    if np.any(a[:, 1] < 0) or np.any(a[:, 2:] < 0):
        raise ConfigError(f"{src}: negative torque limit or map value")
    return RawMap(speed=a[:, 0], max_torque=a[:, 1], torque=t, values=a[:, 2:], quantity=quantity)


@dataclass(frozen=True)
class EngineMap:
    """Engine fuel-rate map in SI, with the zero-torque column added (Willans extrapolation)."""

    speed: np.ndarray        # rad/s
    torque: np.ndarray       # N m, starts at 0
    fuel_rate: np.ndarray    # kg/s, [speed, torque]
    max_torque: np.ndarray   # N m full-load curve by speed (before the power/torque caps)
    torque_max: float        # N m cap
    power_max: float         # W cap
    speed_min: float         # rad/s, lowest coupled speed
    speed_max: float         # rad/s


@dataclass(frozen=True)
class MotorMap:
    """Motor (+controller) electric loss map in SI; losses symmetric in torque sign."""

    speed: np.ndarray        # rad/s, starts at 0
    torque: np.ndarray       # N m, starts at 0
    loss: np.ndarray         # W, [speed, torque]
    max_torque: np.ndarray   # N m limit by speed (before caps)
    torque_max: float
    power_max: float
    speed_max: float


def load_engine_map(cfg) -> EngineMap:
    e = cfg["engine"]
    raw = read_map_csv(cfg.map_path("engine"), "fuel_g_per_s")
    src = str(cfg.map_path("engine"))
    if raw.torque[0] <= 0:
        raise ConfigError(f"{src}: expected positive torque columns (0 N m is extrapolated)")
    speed = raw.speed * e["speed_scale"]
    torque = raw.torque * e["torque_scale"]
    fuel = raw.values * e["fuel_scale"] * 1e-3  # g/s -> kg/s
    # Zero-torque column: linear extrapolation of the first two columns (Willans line), >= 0.
    f0 = fuel[:, 0] - (fuel[:, 1] - fuel[:, 0]) * torque[0] / (torque[1] - torque[0])
    fuel = np.column_stack([np.maximum(f0, 0.0), fuel])
    torque = np.concatenate([[0.0], torque])
    if np.any(np.diff(fuel, axis=1) < 0):
        raise ConfigError(f"{src}: fuel rate must not decrease with torque at fixed speed")
    if e["speed_max"] > speed[-1] + 1e-6 or e["speed_min_coupled"] < speed[0] - 1e-6:
        raise ConfigError(f"{cfg.source}: engine speed range [{e['speed_min_coupled']}, {e['speed_max']}] "
                          f"rad/s lies outside the map's [{speed[0]:.2f}, {speed[-1]:.2f}]")
    return EngineMap(speed=speed, torque=torque, fuel_rate=fuel,
                     max_torque=raw.max_torque * e["torque_scale"], torque_max=e["torque_max"],
                     power_max=e["power_max"], speed_min=e["speed_min_coupled"], speed_max=e["speed_max"])


def _is_placeholder(v: np.ndarray, value: float) -> bool:
    return bool(np.all(np.abs(v - value) < 1e-12))


def _extrapolate(loss: np.ndarray, axis_vals: np.ndarray, idx: int, good: list[int], axis: int) -> np.ndarray:
    """Linear extrapolation of the loss line at `idx` from the two nearest measured lines, >= 0."""
    near = sorted(good, key=lambda j: abs(j - idx))[:2]
    a, b = sorted(near)
    la = loss[a] if axis == 0 else loss[:, a]
    lb = loss[b] if axis == 0 else loss[:, b]
    x = (axis_vals[idx] - axis_vals[a]) / (axis_vals[b] - axis_vals[a])
    return np.maximum(la + (lb - la) * x, 0.0)


def load_motor_map(cfg) -> MotorMap:
    m = cfg["motor"]
    raw = read_map_csv(cfg.map_path("motor"), "efficiency")
    src = str(cfg.map_path("motor"))
    eff = raw.values
    if np.any(eff <= 0) or np.any(eff > 1):
        raise ConfigError(f"{src}: efficiencies must lie in (0, 1]")
    if raw.speed[0] != 0 or raw.torque[0] != 0:
        raise ConfigError(f"{src}: motor map axes must start at 0 rad/s and 0 N m")
    speed = raw.speed * m["speed_scale"]
    torque = raw.torque * m["torque_scale"]
    ph = m["efficiency_placeholder"]
    bad_rows = [i for i in range(len(speed)) if _is_placeholder(eff[i], ph)]
    bad_cols = [j for j in range(len(torque)) if _is_placeholder(eff[:, j], ph)]
    good_rows = [i for i in range(len(speed)) if i not in bad_rows]
    good_cols = [j for j in range(len(torque)) if j not in bad_cols]
    if len(good_rows) < 2 or len(good_cols) < 2:
        raise ConfigError(f"{src}: fewer than two measured rows/columns besides placeholders")
    # Loss = P_mech (1/eta - 1) at measured points; placeholders are filled by extrapolation.
    p_mech = np.abs(speed[:, None] * torque[None, :])
    loss = p_mech * (1.0 / eff - 1.0)
    for j in bad_cols:
        loss[:, j] = _extrapolate(loss, torque, j, good_cols, axis=1)
    for i in bad_rows:
        loss[i] = _extrapolate(loss, speed, i, good_rows, axis=0)
    if m["speed_max"] > speed[-1] + 1e-6:
        raise ConfigError(f"{cfg.source}: 'motor.speed_max' {m['speed_max']} rad/s exceeds the scaled map's "
                          f"{speed[-1]:.2f}")
    return MotorMap(speed=speed, torque=torque, loss=loss, max_torque=raw.max_torque * m["torque_scale"],
                    torque_max=m["torque_max"], power_max=m["power_max"], speed_max=m["speed_max"])
