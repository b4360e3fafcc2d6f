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

from ems_dp.errors import ConfigError

_COL = re.compile(r"^(?P<q>[a-z_]+)@(?P<t>[-+0-9.eE]+)nm$")


@dataclass(frozen=True)
class RawMap:
    speed: np.ndarray        # rad/s
    max_torque: np.ndarray   # N m, by speed
    torque: np.ndarray       # N m, column axis
    values: np.ndarray       # [speed, torque]
    quantity: str


def read_map_csv(path: Path, quantity: str, limit: bool = True) -> RawMap:
    """Read and validate a speed x torque map CSV; `quantity` is the expected column prefix. `limit`: the
    second column is the torque limit by speed (`max_torque_nm`); without it `max_torque` is all +inf."""
    src = str(path)
    try:
        lines = [ln.strip() for ln in Path(path).read_text().splitlines()]
    except OSError as exc:
        raise ConfigError(f"{src}: cannot read map ({exc.strerror})") from None
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if len(lines) < 3:
        raise ConfigError(f"{src}: map needs a header and at least two rows")
    header = lines[0].split(",")
    lead = ["speed_rad_s", "max_torque_nm"] if limit else ["speed_rad_s"]
    if header[:len(lead)] != lead:
        raise ConfigError(f"{src}: header must start with '{','.join(lead)}', got {lines[0][:40]!r}")
    torques = []
    for name in header[len(lead):]:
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
    k = len(lead)
    if np.any(a[:, 1:] < 0):
        raise ConfigError(f"{src}: negative torque limit or map value")
    return RawMap(speed=a[:, 0], max_torque=a[:, 1] if limit else np.full(a.shape[0], np.inf), torque=t,
                  values=a[:, k:], quantity=quantity)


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
class LossFit:
    """Physical motor loss model fitted to a map's measured points (see `fit_motor_losses`)."""

    coef: np.ndarray         # W per basis term, >= 0, in the order of LOSS_TERMS
    rel_rms: float           # -, RMS of (model - measured) / measured loss over the fitted points
    eff_rms: float           # -, RMS efficiency error over the fitted points
    eff_max: float           # -, largest absolute efficiency error
    n_points: int

    def loss(self, t, w):
        """Model loss, W, at torque t (N m) and speed w (rad/s) (arrays broadcast)."""
        return sum(c * f(np.abs(t), w) for c, (_, f) in zip(self.coef, LOSS_TERMS))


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
    loss_fit: LossFit | None = None   # the fitted model, if placeholders were filled by it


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


# Loss model terms, W: constant (controller), w (hysteresis, bearing friction), w^2 (eddy currents),
# w^3 (windage), T^2 (copper, current ~ torque), T^2 w (copper in field weakening / AC resistance).
LOSS_TERMS = (("1", lambda t, w: np.ones_like(t * w, dtype=float)), ("w", lambda t, w: w + 0.0 * t),
              ("w^2", lambda t, w: w * w + 0.0 * t), ("w^3", lambda t, w: w ** 3 + 0.0 * t),
              ("T^2", lambda t, w: t * t + 0.0 * w), ("T^2 w", lambda t, w: t * t * w))


def _nnls_small(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Non-negative least squares by enumerating the active sets (exact; a handful of unknowns)."""
    n = a.shape[1]
    best, best_x = np.inf, np.zeros(n)
    for mask in range(1, 1 << n):
        cols = [i for i in range(n) if mask >> i & 1]
        x, *_ = np.linalg.lstsq(a[:, cols], b, rcond=None)
        if np.all(x >= 0):
            r = float(np.sum((a[:, cols] @ x - b) ** 2))
            if r < best:
                best = r
                best_x = np.zeros(n)
                best_x[cols] = x
    return best_x


def fit_motor_losses(speed, torque, loss, measured) -> LossFit:
    """Fit P_loss(T, w) = sum c_i term_i(T, w), c_i >= 0, to the measured points of a loss map.

    Least squares on the relative error (low-load points, which decide coasting losses, weigh as much
    as full-load ones). speed (rad/s) and torque (N m) are the map axes; `measured` masks [speed, torque].
    """
    w, t = np.meshgrid(speed, torque, indexing="ij")
    w, t, y = w[measured], t[measured], loss[measured]
    a = np.column_stack([f(t, w) for _, f in LOSS_TERMS])
    scale = np.abs(a).max(axis=0)
    x = _nnls_small(a / scale / y[:, None], np.ones_like(y)) / scale
    fit = LossFit(coef=x, rel_rms=0.0, eff_rms=0.0, eff_max=0.0, n_points=int(y.size))
    pred = fit.loss(t, w)
    p_mech = t * w
    de = p_mech / (p_mech + pred) - p_mech / (p_mech + y)
    return LossFit(coef=x, rel_rms=float(np.sqrt(np.mean(((pred - y) / y) ** 2))),
                   eff_rms=float(np.sqrt(np.mean(de ** 2))), eff_max=float(np.abs(de).max()),
                   n_points=int(y.size))


def monotone_fill(loss: np.ndarray, model: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """The filled cells of a loss map [speed, torque] (W) made non-decreasing in torque at every speed,
    measured cells kept: a fill below a row's first measured torque is at most the loss above it less the
    model's own rise between the two (the fit's no-load loss lay above the map's measured 25 N m loss in
    10 of 15 speed rows, up to 0.6 kW: an extra shaft watt would have cost less than a watt), and a fill
    above a measured torque at least the loss below it. Rows without a measured cell keep the model,
    which rises with |torque| (non-negative coefficients of T^2 terms)."""
    out = np.array(loss, dtype=float)
    for i in range(out.shape[0]):
        m = np.flatnonzero(measured[i])
        if m.size == 0:
            continue
        for j in range(m[0] - 1, -1, -1):
            out[i, j] = max(min(out[i, j], out[i, j + 1] - (model[i, j + 1] - model[i, j])), 0.0)
        for j in range(m[0] + 1, out.shape[1]):
            if not measured[i, j]:
                out[i, j] = max(out[i, j], out[i, j - 1])
    return out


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
    # an efficiency at zero shaft power (standstill, zero torque) measures no loss: a placeholder whatever
    # its value (with `efficiency_placeholder` 0 these were taken as zero losses, and the fit's relative
    # errors divided by them)
    bad_rows = [i for i in range(len(speed)) if _is_placeholder(eff[i], ph) or speed[i] == 0.0]
    bad_cols = [j for j in range(len(torque)) if _is_placeholder(eff[:, j], ph) or torque[j] == 0.0]
    good_rows = [i for i in range(len(speed)) if i not in bad_rows]
    good_cols = [j for j in range(len(torque)) if j not in bad_cols]
    if len(good_rows) < 2 or len(good_cols) < 2:
        raise ConfigError(f"{src}: fewer than two measured rows/columns besides placeholders")
    # Loss = P_mech (1/eta - 1) at measured points; placeholders are filled by the fitted loss model or
    # by extrapolation. With the fit, the filler beyond the torque limit (the source repeats the last
    # efficiency there) is unmeasured too and also takes the model's values.
    p_mech = np.abs(speed[:, None] * torque[None, :])
    loss = p_mech * (1.0 / eff - 1.0)
    fit = None
    if m["placeholder_losses"] == "fit":
        placeholder = np.zeros(loss.shape, bool)
        placeholder[bad_rows, :] = True
        placeholder[:, bad_cols] = True
        beyond = torque[None, :] > raw.max_torque[:, None] * m["torque_scale"] + 1e-9
        measured = ~placeholder & ~beyond & (loss > 0.0)     # (an efficiency of 1 gives no loss to fit)
        fit = fit_motor_losses(speed, torque, loss, measured)
        w, t = np.meshgrid(speed, torque, indexing="ij")
        model = fit.loss(t, w)
        loss = monotone_fill(np.where(measured, loss, model), model, measured)
    else:
        for j in bad_cols:
            loss[:, j] = _extrapolate(loss, torque, j, good_cols, axis=1)
        for i in bad_rows:
            loss[i] = _extrapolate(loss, speed, i, good_rows, axis=0)
    if m["speed_max"] > speed[-1] + 1e-6:
        raise ConfigError(f"{cfg.source}: 'motor.speed_max' {m['speed_max']} rad/s exceeds the scaled map's "
                          f"{speed[-1]:.2f}")
    return MotorMap(speed=speed, torque=torque, loss=loss, max_torque=raw.max_torque * m["torque_scale"],
                    torque_max=m["torque_max"], power_max=m["power_max"], speed_max=m["speed_max"],
                    loss_fit=fit)


@dataclass(frozen=True)
class InverterLoss:
    """Inverter (power electronics) loss over motor speed x motor torque, the same for generating."""

    speed: np.ndarray        # rad/s, starts at 0
    torque: np.ndarray       # N m, starts at 0
    loss: np.ndarray         # W, [speed, torque], >= 0, non-decreasing in torque


def load_inverter_loss(cfg, motor: MotorMap) -> InverterLoss:
    """The `inverter.loss_table` CSV (`speed_rad_s,loss_w@<torque>nm,...`), checked: axes from 0, finite
    losses >= 0, non-decreasing in torque at every speed (more current never costs less), and covering
    the motor's whole range (`motor.speed_max`, the top torque of the loaded, scaled map `motor`) so that
    nothing is extrapolated."""
    path = cfg.inverter_table_path()
    src = str(path)
    raw = read_map_csv(path, "loss_w", limit=False)
    if raw.speed[0] != 0.0 or raw.torque[0] != 0.0:
        raise ConfigError(f"{src}: inverter loss axes must start at 0 rad/s and 0 N m")
    if np.any(np.diff(raw.values, axis=1) < 0.0):
        i = int(np.argwhere(np.diff(raw.values, axis=1) < 0.0)[0][0])
        raise ConfigError(f"{src}: the inverter loss falls as torque rises at {raw.speed[i]:g} rad/s")
    m = cfg["motor"]
    top_t = float(motor.torque[-1])
    if raw.speed[-1] < m["speed_max"] - 1e-6 or raw.torque[-1] < min(top_t, m["torque_max"]) - 1e-6:
        raise ConfigError(f"{cfg.source}: 'inverter.loss_table' {src} covers {raw.speed[-1]:g} rad/s and "
                          f"{raw.torque[-1]:g} N m; the motor needs {m['speed_max']:g} rad/s and "
                          f"{min(top_t, m['torque_max']):g} N m")
    return InverterLoss(speed=raw.speed, torque=raw.torque, loss=raw.values)


def _bilinear_grid(xs, ys, z, x, y):
    """z (on axes xs, ys) bilinearly interpolated at every point of the grid x by y (clamped to the axes)."""
    x = np.clip(x, xs[0], xs[-1])
    y = np.clip(y, ys[0], ys[-1])
    i = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, xs.size - 2)
    j = np.clip(np.searchsorted(ys, y, side="right") - 1, 0, ys.size - 2)
    f = ((x - xs[i]) / (xs[i + 1] - xs[i]))[:, None]
    g = ((y - ys[j]) / (ys[j + 1] - ys[j]))[None, :]
    ii, jj = i[:, None], j[None, :]
    return ((1 - f) * (1 - g) * z[ii, jj] + f * (1 - g) * z[ii + 1, jj] + (1 - f) * g * z[ii, jj + 1]
            + f * g * z[ii + 1, jj + 1])


def with_inverter_losses(motor: MotorMap, inverter: InverterLoss) -> MotorMap:
    """The motor map with the inverter's loss added: one electric-drive loss map on the union of both grids
    (within the motor map's range). On each cell of the union both maps are bilinear, so the sum is
    exactly their sum everywhere, and the kernels see one map as before: nothing is added online."""
    def union(a, b):    # (b's points within 1e-6 of one of a's are a's: an axis written rounded)
        b = b[(b < a[-1]) & (np.abs(a[np.searchsorted(a, b).clip(0, a.size - 1)] - b) > 1e-6)
              & (np.abs(a[(np.searchsorted(a, b) - 1).clip(0)] - b) > 1e-6)]
        return np.union1d(a, b)

    speed, torque = union(motor.speed, inverter.speed), union(motor.torque, inverter.torque)
    loss = (_bilinear_grid(motor.speed, motor.torque, motor.loss, speed, torque)
            + _bilinear_grid(inverter.speed, inverter.torque, inverter.loss, speed, torque))
    return MotorMap(speed=speed, torque=torque, loss=np.ascontiguousarray(loss),
                    max_torque=np.interp(speed, motor.speed, motor.max_torque), torque_max=motor.torque_max,
                    power_max=motor.power_max, speed_max=motor.speed_max, loss_fit=motor.loss_fit)


@dataclass(frozen=True)
class TransmissionLoss:
    """Gearbox + final drive loss torque at the input (N m) per gear, over input speed x signed input
    torque: the output torque is ratio * (T_in - loss) in either direction of power."""

    speed: np.ndarray        # rad/s, input, starts at 0
    torque: np.ndarray       # N m, input, signed, increasing
    loss: np.ndarray         # N m [gear, speed, torque], >= 0


def _data_lines(path: Path, what: str) -> list[str]:
    """The non-empty, non-comment lines of a table CSV; ConfigError naming the file if it cannot be read."""
    try:
        return [ln.strip() for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror})") from None


def load_transmission_loss(cfg, ratios) -> TransmissionLoss:
    """The `transmission.loss_table` CSV (columns gear, ratio, input_speed_rad_s, then one per signed input
    torque; a block of speed rows per gear), checked against the configured overall `ratios`: every gear,
    the same speed rows, finite losses >= 0 that rise more slowly than the torque (so that the output
    torque rises with the input torque and the backward model's inversion is unique)."""
    path = cfg.transmission_table_path()
    src = str(path)
    lines = _data_lines(path, "the transmission loss table")
    if len(lines) < 3:
        raise ConfigError(f"{src}: the transmission loss table needs a header and at least two rows")
    head = lines[0].split(",")
    if head[:3] != ["gear", "ratio", "input_speed_rad_s"] or len(head) < 5:
        raise ConfigError(f"{src}: expected a header 'gear,ratio,input_speed_rad_s,<input torques>'")
    try:
        torque = np.array([float(x) for x in head[3:]])
        rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    except ValueError as exc:
        raise ConfigError(f"{src}: not a numeric table ({exc})") from None
    if rows.ndim != 2 or rows.shape[1] != torque.size + 3:
        raise ConfigError(f"{src}: every row needs {torque.size + 3} values")
    if not (np.all(np.isfinite(torque)) and np.all(np.isfinite(rows))):
        raise ConfigError(f"{src}: a NaN or infinite value")
    if np.any(rows[:, 0] != np.round(rows[:, 0])) or np.any(rows[:, 0] < 1) or np.any(rows[:, 0] > len(ratios)):
        raise ConfigError(f"{src}: the gear column must hold whole numbers 1..{len(ratios)}")
    if np.any(np.diff(torque) <= 0) or torque[0] >= 0 or torque[-1] <= 0:
        raise ConfigError(f"{src}: input torques must increase and span both signs")
    n_g = len(ratios)
    gears = rows[:, 0].astype(int)
    if sorted(set(gears)) != list(range(1, n_g + 1)):
        raise ConfigError(f"{src}: gears {sorted(set(gears))} in the table, the vehicle has 1..{n_g}")
    speed = rows[gears == 1, 2]
    if speed[0] != 0.0 or np.any(np.diff(speed) <= 0):
        raise ConfigError(f"{src}: input speeds must start at 0 rad/s and increase")
    loss = np.empty((n_g, speed.size, torque.size))
    for g in range(1, n_g + 1):
        block = rows[gears == g]
        if block.shape[0] != speed.size or not np.array_equal(block[:, 2], speed):
            raise ConfigError(f"{src}: gear {g} has other speed rows than gear 1")
        if not np.allclose(block[:, 1], ratios[g - 1], rtol=1e-5):
            raise ConfigError(f"{src}: gear {g} ratio {block[0, 1]:g} is not the vehicle's overall "
                              f"{ratios[g - 1]:g} (regenerate the table for these ratios)")
        loss[g - 1] = block[:, 3:]
    if not np.all(np.isfinite(loss)) or np.any(loss < 0):
        raise ConfigError(f"{src}: losses must be finite and >= 0")
    if np.any(np.diff(loss, axis=2) / np.diff(torque) >= 1.0):
        raise ConfigError(f"{src}: a loss rising as fast as the torque: the output would not rise with "
                          f"the input")
    return TransmissionLoss(speed=speed, torque=torque, loss=np.ascontiguousarray(loss))


@dataclass(frozen=True)
class BatteryCurves:
    """The pack's open-circuit voltage (V) and resistances (ohm) on a uniform grid of the state of energy
    u = e / e_cap, 0..1, and the charge-based SOC at each grid point (-)."""

    voltage: np.ndarray
    r_discharge: np.ndarray
    r_charge: np.ndarray
    soc_charge: np.ndarray


BATTERY_GRID = 201          # points of the state-of-energy grid (0.005 apart)
BATTERY_REFERENCE_C = 25.0  # C, the cell temperature open_circuit_voltage and internal_resistance hold at
BATTERY_COLUMNS = ["temperature_c", "soc", "ocv_v", "r_discharge_ohm", "r_charge_ohm"]


def load_battery_curves(cfg) -> BatteryCurves:
    """The `battery.cell_table` CSV (one cell: OCV and discharge / charge resistance over the charge-based
    SOC 0..1, one block of rows per temperature) at `battery.temperature` (linear between the table's
    temperatures), scaled to the pack and put on the state of energy, the solvers' state.

    Scaling, from the cell at 25 C (BATTERY_REFERENCE_C): the OCV curve's mean over SOC 0..1 (the pack's
    energy per charge) is `open_circuit_voltage`, so that `capacity_kwh` is the energy from empty to full
    there, and the discharge resistance at SOC 0.5 is `internal_resistance`; the curves at
    `battery.temperature` take the same factors (a cold cell: more resistance, a little less voltage; the
    capacity in charge is held). The state of energy u(s) = integral of OCV from 0 to s over its integral from 0
    to 1 (exact for the table's piecewise-linear OCV)."""
    path = cfg.battery_table_path()
    src = str(path)
    lines = _data_lines(path, "the battery cell table")
    if not lines or lines[0].split(",") != BATTERY_COLUMNS:
        raise ConfigError(f"{src}: expected a header '{','.join(BATTERY_COLUMNS)}'")
    try:
        rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    except ValueError as exc:
        raise ConfigError(f"{src}: not a numeric table ({exc})") from None
    if rows.ndim != 2 or rows.shape[0] < 2 or rows.shape[1] != len(BATTERY_COLUMNS):
        raise ConfigError(f"{src}: every row needs {len(BATTERY_COLUMNS)} values, and at least two rows")
    if not np.all(np.isfinite(rows)):
        raise ConfigError(f"{src}: a NaN or infinite value")
    temps = np.unique(rows[:, 0])
    blocks = [rows[rows[:, 0] == t] for t in temps]
    soc = blocks[0][:, 1]
    for t, blk in zip(temps, blocks):
        if blk.shape[0] != soc.size or np.any(blk[:, 1] != soc):
            raise ConfigError(f"{src}: the rows at {t:g} C have other SOC points than at {temps[0]:g} C")
    if soc[0] != 0.0 or soc[-1] != 1.0 or np.any(np.diff(soc) <= 0.0):
        raise ConfigError(f"{src}: the SOC points must rise from 0 to 1")
    if np.any(rows[:, 2:] <= 0.0):
        raise ConfigError(f"{src}: open-circuit voltages and resistances must be > 0")
    if np.any(np.diff(np.array([blk[:, 2] for blk in blocks]), axis=1) < 0.0):
        raise ConfigError(f"{src}: the open-circuit voltage falls as the SOC rises")
    b = cfg["battery"]
    t_c = b["temperature"] - 273.15
    if not temps[0] - 1e-9 <= t_c <= temps[-1] + 1e-9:
        raise ConfigError(f"{cfg.source}: 'battery.temperature' {b['temperature']:g} K ({t_c:g} C) is outside "
                          f"the cell table's {temps[0]:g}..{temps[-1]:g} C ({src})")
    cols = np.array([blk[:, 2:] for blk in blocks])                 # [temperature, soc, 3]

    def at(t):
        if temps.size == 1:
            return cols[0]
        i = int(np.clip(np.searchsorted(temps, t, side="right") - 1, 0, temps.size - 2))
        w = min(max((t - temps[i]) / (temps[i + 1] - temps[i]), 0.0), 1.0)
        return (1.0 - w) * cols[i] + w * cols[i + 1]

    def energy(ocv):        # energy per charge from 0 to s: exact trapezoids on the table's own points
        return np.concatenate([[0.0], np.cumsum(0.5 * (ocv[1:] + ocv[:-1]) * np.diff(soc))])

    # the pack's scale from the cell at the reference temperature; another temperature keeps it, so that a
    # cold cell's higher resistance and lower voltage reach the pack
    ref = at(BATTERY_REFERENCE_C)
    k_v = b["open_circuit_voltage"] / energy(ref[:, 0])[-1]
    k_r = b["internal_resistance"] / float(np.interp(0.5, soc, ref[:, 1]))
    cell = at(t_c)
    ocv, r_dis, r_chg = cell[:, 0], cell[:, 1], cell[:, 2]
    e_cum = energy(ocv)
    u = np.linspace(0.0, 1.0, BATTERY_GRID)
    s_u = _soc_of_energy(u * e_cum[-1], soc, ocv, e_cum)
    return BatteryCurves(voltage=k_v * np.interp(s_u, soc, ocv), r_discharge=k_r * np.interp(s_u, soc, r_dis),
                         r_charge=k_r * np.interp(s_u, soc, r_chg), soc_charge=s_u)


def _soc_of_energy(e: np.ndarray, soc: np.ndarray, ocv: np.ndarray, e_cum: np.ndarray) -> np.ndarray:
    """Charge-based SOC at energy per charge e (V, integral of the piecewise-linear OCV from 0): the root
    of the quadratic in the segment holding e."""
    i = np.clip(np.searchsorted(e_cum, e, side="right") - 1, 0, soc.size - 2)
    v_a = ocv[i]
    slope = (ocv[i + 1] - ocv[i]) / (soc[i + 1] - soc[i])
    de = e - e_cum[i]
    # v_a x + slope x^2 / 2 = de, x >= 0 (the stable form of the root)
    x = 2.0 * de / (v_a + np.sqrt(v_a * v_a + 2.0 * slope * de))
    return np.clip(soc[i] + x, 0.0, 1.0)
