"""Drives (routes): CSV loading, validation, road-slope derivation and segment cutting.

A drive CSV has '#' comment lines, then columns time_s, speed_mps and either elevation_m or grade
(rise over horizontal run). Time must start anywhere, increase strictly and be uniform.
Barometric elevation is noisy and quantised, so the slope is derived over distance, not from 1 s
differences: elevation is averaged into distance bins, then the slope is the least-squares line
over a sliding distance window (a first-order Savitzky-Golay derivative).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ems_dp.errors import DriveError

GRADE_BIN = 10.0      # m, distance bin for elevation averaging
GRADE_WINDOW = 300.0  # m, default least-squares window for the slope
MAX_GRADE = 0.5       # -, steepest road accepted anywhere (rise over run, 50 %)


def sin_from_grade(grade):
    """sin(alpha) of a road with grade tan(alpha) = rise / horizontal run."""
    g = np.asarray(grade, float)
    return g / np.sqrt(1.0 + g * g)


MAX_SIN_SLOPE = float(sin_from_grade(MAX_GRADE))   # the same limit as sin(alpha), 0.447
MAX_SPEED = 100.0       # m/s, plausibility bound of a drive's or a prediction's speed (360 km/h)
MAX_ELEVATION = 10000.0  # m, plausibility bound of |elevation| above sea level


def shipped_drive() -> Path:
    """The drive every tool uses by default: the recorded Vail -> Golden (I-70) drive."""
    from ems_dp.config import PACKAGE_ROOT, default_config_dir
    here = PACKAGE_ROOT / "data" / "cycles" / "vail_to_golden_i70.csv"
    if here.is_file():
        return here
    return default_config_dir().parent / "data" / "cycles" / "vail_to_golden_i70.csv"


@dataclass(frozen=True)
class Drive:
    """A 1-D drive sampled on a uniform time grid (all arrays the same length, SI units)."""

    name: str
    time: np.ndarray        # s
    speed: np.ndarray       # m/s
    sin_slope: np.ndarray   # -, sin(alpha) of the road at each sample (uphill positive)
    elevation: np.ndarray   # m (reconstructed from the slope, starting at 0, if the file gave grade only)
    meta: dict = field(default_factory=dict)
    absolute_elevation: bool = True   # elevation is above sea level (False: relative to the start)

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0])

    @property
    def n_steps(self) -> int:
        return len(self.time) - 1

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    @property
    def distance(self) -> float:
        """Distance driven, m (trapezoidal)."""
        return float(np.sum(0.5 * (self.speed[1:] + self.speed[:-1])) * self.dt)

    def segment(self, start: float = 0.0, duration: float | None = None) -> "Drive":
        """Cut [start, start + duration] seconds (relative to the first sample)."""
        return cut_segment(self, start, duration)


def validate_arrays(time, speed, *, name="drive", dt_expected=None, min_samples=2):
    """Check time/speed arrays; raises DriveError naming the first bad row (1-based data row)."""
    time = np.asarray(time, dtype=float)
    speed = np.asarray(speed, dtype=float)
    if time.ndim != 1 or speed.shape != time.shape:
        raise DriveError(f"{name}: time and speed must be 1-D arrays of equal length "
                         f"(got {time.shape} and {speed.shape})")
    if len(time) < min_samples:
        raise DriveError(f"{name}: needs at least {min_samples} samples, got {len(time)}")
    for col, arr in (("time_s", time), ("speed_mps", speed)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise DriveError(f"{name}: row {bad[0] + 1}: {col} is not finite ({arr[bad[0]]})")
    bad = np.flatnonzero(speed < 0)
    if bad.size:
        raise DriveError(f"{name}: row {bad[0] + 1}: speed_mps is negative ({speed[bad[0]]})")
    bad = np.flatnonzero(speed > MAX_SPEED)
    if bad.size:
        raise DriveError(f"{name}: row {bad[0] + 1}: speed_mps {speed[bad[0]]:g} is above {MAX_SPEED:g} m/s")
    d = np.diff(time)
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        raise DriveError(f"{name}: row {bad[0] + 2}: time_s does not increase "
                         f"({time[bad[0]]} -> {time[bad[0] + 1]})")
    dt = d[0]
    bad = np.flatnonzero(np.abs(d - dt) > 1e-6 * max(1.0, dt))
    if bad.size:
        raise DriveError(f"{name}: row {bad[0] + 2}: time step {d[bad[0]]:g} s differs from {dt:g} s "
                         f"(time must be uniform)")
    if dt_expected is not None and abs(dt - dt_expected) > 1e-9:
        raise DriveError(f"{name}: time step is {dt:g} s, the solver grid needs {dt_expected:g} s")
    return time, speed


def distance_profile(speed: np.ndarray, dt: float) -> np.ndarray:
    """Cumulative distance at each sample, m (trapezoidal)."""
    s = np.zeros_like(speed)
    s[1:] = np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)
    return s


def slope_from_elevation(dist: np.ndarray, elevation: np.ndarray, window: float = GRADE_WINDOW,
                         bin_size: float = GRADE_BIN) -> np.ndarray:
    """sin(alpha) at each sample from a noisy elevation record, smoothed over distance.

    Elevation is averaged per distance bin (standstill samples fall into one bin), empty bins are
    interpolated, and the slope dh/ds is the least-squares slope over +-window/2 around each bin.
    """
    if dist[-1] - dist[0] < 2 * bin_size:
        return np.zeros_like(dist)
    idx = np.floor((dist - dist[0]) / bin_size).astype(np.int64)
    nb = int(idx[-1]) + 1
    sums = np.bincount(idx, weights=elevation, minlength=nb)
    cnt = np.bincount(idx, minlength=nb)
    centers = dist[0] + (np.arange(nb) + 0.5) * bin_size
    have = cnt > 0
    h = np.interp(centers, centers[have], sums[have] / cnt[have])
    half = max(1, int(round(0.5 * window / bin_size)))
    # Least-squares slope over a centred window, shrunk at the ends: sum((x-xm)(h-hm)) / sum((x-xm)^2)
    # with running sums, O(n).
    x = centers
    cx = np.concatenate([[0.0], np.cumsum(x)])
    ch = np.concatenate([[0.0], np.cumsum(h)])
    cxx = np.concatenate([[0.0], np.cumsum(x * x)])
    cxh = np.concatenate([[0.0], np.cumsum(x * h)])
    lo = np.clip(np.arange(nb) - half, 0, nb)
    hi = np.clip(np.arange(nb) + half + 1, 0, nb)
    n = hi - lo
    sx, sh, sxx, sxh = cx[hi] - cx[lo], ch[hi] - ch[lo], cxx[hi] - cxx[lo], cxh[hi] - cxh[lo]
    den = sxx - sx * sx / n
    grade_bins = np.where(den > 0, (sxh - sx * sh / n) / np.where(den > 0, den, 1.0), 0.0)
    s = np.interp(dist, centers, grade_bins)
    return np.clip(s, -MAX_SIN_SLOPE, MAX_SIN_SLOPE)


def make_drive(time, speed, *, elevation=None, grade=None, sin_slope=None, name="drive", dt_expected=None,
               grade_window=GRADE_WINDOW, meta=None) -> Drive:
    """Build a validated Drive from arrays: elevation (m above sea level) and/or the road slope, given
    either as grade (rise/run, |grade| <= MAX_GRADE) or as sin_slope (sin(alpha), the same limit).

    Elevation alone: the slope is derived from it. Slope alone: the elevation is reconstructed from it,
    relative to the start. Both: the slope is used as given, the elevation for the altitude (air density).
    """
    if grade is not None and sin_slope is not None:
        raise DriveError(f"{name}: give grade or sin_slope, not both")
    time, speed = validate_arrays(time, speed, name=name, dt_expected=dt_expected)
    dt = float(time[1] - time[0])
    dist = distance_profile(speed, dt)
    if elevation is not None:
        elevation = np.asarray(elevation, float)
        if elevation.shape != time.shape:
            raise DriveError(f"{name}: elevation has {elevation.size} samples, time has {time.size}")
        bad = np.flatnonzero(~(np.abs(elevation) <= MAX_ELEVATION))
        if bad.size:
            raise DriveError(f"{name}: row {bad[0] + 1}: elevation_m {elevation[bad[0]]:g} is not finite or "
                             f"beyond +-{MAX_ELEVATION:g} m")
    if elevation is not None and grade is None and sin_slope is None:
        sin_a = slope_from_elevation(dist, elevation, window=grade_window)
    else:
        field_, lim = ("sin_slope", MAX_SIN_SLOPE) if sin_slope is not None else ("grade", MAX_GRADE)
        g = np.asarray(sin_slope if sin_slope is not None else (np.zeros_like(time) if grade is None else grade),
                       float)
        if g.shape != time.shape:
            raise DriveError(f"{name}: {field_} has {g.size} samples, time has {time.size}")
        bad = np.flatnonzero(~np.isfinite(g) | (np.abs(g) > lim))
        if bad.size:
            raise DriveError(f"{name}: row {bad[0] + 1}: {field_} must be finite and within +-{lim:.3g} "
                             f"(a 50 % grade), got {g[bad[0]]}")
        sin_a = g if sin_slope is not None else sin_from_grade(g)
        if elevation is None:
            elevation = np.concatenate([[0.0], np.cumsum(0.5 * (sin_a[1:] + sin_a[:-1]) * np.diff(dist))])
            return Drive(name=name, time=time, speed=speed, sin_slope=sin_a, elevation=elevation,
                         meta=meta or {}, absolute_elevation=False)
    return Drive(name=name, time=time, speed=speed, sin_slope=sin_a, elevation=elevation, meta=meta or {})


def load_drive(path, *, dt_expected=None, grade_window=GRADE_WINDOW) -> Drive:
    """Load a drive CSV (time_s, speed_mps, elevation_m | grade); raises DriveError naming the row."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise DriveError(f"{src}: cannot read drive file ({exc.strerror})") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise DriveError(f"{src}: no header line")
    reader = csv.reader(lines)
    header = [h.strip() for h in next(reader)]
    for need in ("time_s", "speed_mps"):
        if need not in header:
            raise DriveError(f"{src}: missing column '{need}' (header: {','.join(header)})")
    cols = {h: [] for h in header}
    for row_no, row in enumerate(reader, start=1):
        if len(row) != len(header):
            raise DriveError(f"{src}: row {row_no} has {len(row)} fields, header has {len(header)}")
        for h, val in zip(header, row):
            try:
                cols[h].append(float(val))
            except ValueError:
                raise DriveError(f"{src}: row {row_no}: {h} is not a number ({val.strip()!r})") from None
    elev = np.array(cols["elevation_m"]) if "elevation_m" in cols else None
    grade = np.array(cols["grade"]) if "grade" in cols else None
    return make_drive(cols["time_s"], cols["speed_mps"], elevation=elev, grade=grade, name=path.stem,
                      dt_expected=dt_expected, grade_window=grade_window, meta={"path": src})


def cut_segment(drive: Drive, start: float = 0.0, duration: float | None = None) -> Drive:
    """Segment [start, start+duration] s of `drive`, slope already derived on the whole drive."""
    dt = drive.dt
    if not math.isfinite(start) or start < 0:
        raise DriveError(f"{drive.name}: segment start {start} s must be finite and >= 0")
    i0 = int(round(start / dt))
    if abs(i0 * dt - start) > 1e-6:
        raise DriveError(f"{drive.name}: segment start {start} s is not on the {dt:g} s time grid")
    if i0 >= drive.n_steps:
        raise DriveError(f"{drive.name}: segment start {start} s is beyond the drive ({drive.duration:g} s)")
    if duration is None:
        i1 = drive.n_steps
    else:
        if not math.isfinite(duration) or duration <= 0:
            raise DriveError(f"{drive.name}: segment duration {duration} s must be finite and > 0")
        i1 = i0 + int(round(duration / dt))
        if i1 > drive.n_steps:
            raise DriveError(f"{drive.name}: segment {start:g}+{duration:g} s is beyond the drive "
                             f"({drive.duration:g} s)")
    sl = slice(i0, i1 + 1)
    return Drive(name=drive.name, time=drive.time[sl] - drive.time[i0], speed=drive.speed[sl],
                 sin_slope=drive.sin_slope[sl], elevation=drive.elevation[sl],
                 meta={**drive.meta, "start": start, "duration": (i1 - i0) * dt},
                 absolute_elevation=drive.absolute_elevation)
