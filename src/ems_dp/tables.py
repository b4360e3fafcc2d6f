"""Lookup tables of the LT-DP, paper section 3.1 (eq. 22-29), and their on-disk cache.

For every wheel power P (W), vehicle speed v (m/s) and battery-energy change per step
dE = m * energy_step + E_shift(P, v) (eq. 24), the tables hold the least fuel over all gears and
torque splits that realise exactly that dE, with its gear, engine and motor torque. E_shift is chosen so
that the best pure-electric edge lies exactly on the lattice (eq. 25); for braking it is the maximal
regeneration, and every dE between that and coasting is reachable fuel-free by blending friction brakes.

Beside the paper's tables we store the sensitivities dE/dP and dE/dv of the electric reference edge,
used online to correct the rounding of P and v to the grid (eq. 38, with the chain efficiency taken
from the model instead of a constant product of efficiencies).
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from .config import SolverConfig, VehicleConfig, config_hash
from .errors import CacheError
from .model import (INF, Params, ac_power_for_battery, battery_internal_power, build_params,
                    engine_fuel_row, engine_torque_max, inverter_dc_power, invert_p_ac, motor_nodes,
                    nodes_eval, request_torque)

TABLE_FORMAT = 1
_ARRAYS = ("fuel", "gear", "t_ice", "t_em", "e_shift", "dedp", "dedv", "t_req_ref")


@dataclass
class Tables:
    """LT-DP lookup tables. 3-D arrays are indexed [power, speed, m]; 2-D ones [power, speed]."""

    power: np.ndarray      # W, wheel-power axis
    speed: np.ndarray      # m/s, speed axis (index 0 = standstill)
    m_min: int             # dE index of m = 0 column: dE = (m_min + im) * energy_step + e_shift
    energy_step: float     # J
    dt: float              # s
    fuel: np.ndarray       # kg per step, float32, +inf = infeasible edge
    gear: np.ndarray       # int8, 1..G, 0 = standstill
    t_ice: np.ndarray      # N m, float32
    t_em: np.ndarray       # N m, float32
    e_shift: np.ndarray    # J, float64 (eq. 25)
    dedp: np.ndarray       # J/W, d(dE_ref)/dP of the electric reference edge
    dedv: np.ndarray       # J/(m/s), d(dE_ref)/dv
    t_req_ref: np.ndarray  # N m, request torque [power, speed, gear-1] (for the eq. 39 torque correction)
    key: str = ""          # config hash
    build_seconds: float = 0.0

    @property
    def n_m(self) -> int:
        return self.fuel.shape[2]

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, a).nbytes for a in _ARRAYS)

    def describe(self) -> str:
        mb = self.nbytes / 1e6
        return (f"tables {self.fuel.shape[0]} power x {self.fuel.shape[1]} speed x {self.n_m} dE "
                f"({self.power[0] / 1e3:g}..{self.power[-1] / 1e3:g} kW, 0..{self.speed[-1] * 3.6:g} km/h, "
                f"dE {self.m_min * self.energy_step / 1e3:g}..{(self.m_min + self.n_m - 1) * self.energy_step / 1e3:g}"
                f" kJ), {mb:.1f} MB, key {self.key[:12]}")


def table_axes(solver: SolverConfig):
    t = solver["tables"]
    n_p = int(round((t["power_max"] - t["power_min"]) / t["power_step"])) + 1
    power = t["power_min"] + t["power_step"] * np.arange(n_p)
    n_v = int(round(t["speed_max_kmh"] / t["speed_step_kmh"])) + 1
    speed = t["speed_step_kmh"] * np.arange(n_v) / 3.6
    return power, speed


def energy_axis(params: Params, dt: float, de: float):
    """m range covering the battery's largest charge to largest discharge in one step (+1 margin)."""
    m_min = int(np.floor(params.p_batt_min * dt / de)) - 1
    m_max = int(np.ceil(params.p_batt_max * dt / de)) + 1
    return m_min, m_max - m_min + 1


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def emode_reference(P, v, dt, p, tk, pk):
    """Battery-energy change (J) of the reference electric edge at wheel power P, speed v.

    Traction: least dE over gears with the motor alone. Braking: the largest regeneration within motor
    and battery limits. Returns (dE, gear) or (NaN, 0) if no gear can do it electrically.
    """
    best = np.nan
    best_g = 0
    t_wheel = P / v * p.r_wheel
    for g in range(p.ratios.shape[0]):
        ratio = p.ratios[g]
        w = v / p.r_wheel * ratio
        tmax = motor_nodes(w, p, tk, pk)
        if tmax < 0.0:
            continue
        t_req = request_torque(t_wheel, ratio, p.eta_trans)
        if t_req >= 0.0:
            if t_req > tmax:
                continue
            pb = battery_internal_power(inverter_dc_power(nodes_eval(t_req, tk, pk), p.eta_inv), p)
            if pb == INF:
                continue
            de = pb * dt
            if best != best or de < best:
                best = de
                best_g = g + 1
        else:
            de = _regen_min_de(t_req, tmax, dt, p, tk, pk)
            if best != best or de < best:
                best = de
                best_g = g + 1
    return best, best_g


@njit(cache=True, nogil=True)
def _regen_min_de(t_req, tmax, dt, p, tk, pk):
    """Most negative dE (J) reachable by regeneration for a braking request t_req < 0."""
    t_lo = max(t_req, -tmax)
    # lowest AC power on [t_lo, 0] (the curve may fall then rise when losses exceed shaft power)
    pmin = nodes_eval(t_lo, tk, pk)
    for k in range(tk.shape[0]):
        if t_lo < tk[k] < 0.0 and pk[k] < pmin:
            pmin = pk[k]
    p0 = nodes_eval(0.0, tk, pk)
    if p0 < pmin:
        pmin = p0
    p_ac_lim = ac_power_for_battery(p.p_batt_min, p)
    if pmin < p_ac_lim:
        pmin = p_ac_lim
    pb = battery_internal_power(inverter_dc_power(pmin, p.eta_inv), p)
    return pb * dt


@njit(cache=True, nogil=True)
def build_cell(P, v, dt, de_step, m_min, p, tk, pk, frow, fuel, gear, t_ice, t_em, t_req_out):
    """Fill one (P, v) cell: fuel/gear/torques per m. Returns E_shift (J)."""
    n_m = fuel.shape[0]
    n_g = p.ratios.shape[0]
    for im in range(n_m):
        fuel[im] = INF
        gear[im] = 0
        t_ice[im] = np.nan
        t_em[im] = np.nan
    if v <= 0.0:
        for g in range(n_g):
            t_req_out[g] = 0.0
        if P == 0.0:
            im0 = -m_min
            fuel[im0] = 0.0
            gear[im0] = 0
            t_ice[im0] = 0.0
            t_em[im0] = 0.0
        return 0.0
    de_ref, g_ref = emode_reference(P, v, dt, p, tk, pk)
    shift = 0.0
    if de_ref == de_ref:
        shift = de_ref - np.round(de_ref / de_step) * de_step
    t_wheel = P / v * p.r_wheel
    p_ac_lim_lo = ac_power_for_battery(p.p_batt_min, p)
    for g in range(n_g):
        ratio = p.ratios[g]
        w = v / p.r_wheel * ratio
        t_req = request_torque(t_wheel, ratio, p.eta_trans)
        t_req_out[g] = t_req
        tmax_m = motor_nodes(w, p, tk, pk)
        if tmax_m < 0.0:
            continue
        # electric edges
        if t_req >= 0.0:
            if g + 1 == g_ref:
                im = int(np.round((de_ref - shift) / de_step)) - m_min
                if 0 <= im < n_m:
                    fuel[im] = 0.0
                    gear[im] = g + 1
                    t_ice[im] = 0.0
                    t_em[im] = t_req
        else:
            # braking: any dE between maximal regeneration and coasting, friction brakes take the rest
            t_lo = max(t_req, -tmax_m)
            de_lo = _regen_min_de(t_req, tmax_m, dt, p, tk, pk)
            pb0 = battery_internal_power(inverter_dc_power(nodes_eval(0.0, tk, pk), p.eta_inv), p)
            de_hi = pb0 * dt
            for im in range(n_m):
                de = (m_min + im) * de_step + shift
                if de < de_lo - 1e-6 or de > de_hi + 1e-6 or fuel[im] == 0.0:
                    continue
                p_ac = ac_power_for_battery(de / dt, p)
                if p_ac < p_ac_lim_lo:
                    continue
                tm = invert_p_ac(p_ac, t_lo, 0.0, tk, pk)
                if tm != tm:
                    continue
                fuel[im] = 0.0
                gear[im] = g + 1
                t_ice[im] = 0.0
                t_em[im] = tm
        # hybrid edges: clutch closed, 0 <= T_ice <= T_max, T_em = T_req - T_ice
        tmax_e = engine_torque_max(w, p)
        if tmax_e < 0.0:
            continue
        engine_fuel_row(w, p, frow)
        lo = max(t_req - tmax_e, -tmax_m)
        hi = min(t_req, tmax_m)
        if lo > hi:
            continue
        for im in range(n_m):
            de = (m_min + im) * de_step + shift
            pb = de / dt
            if pb > p.p_batt_max or pb < p.p_batt_min:
                continue
            tm = invert_p_ac(ac_power_for_battery(pb, p), lo, hi, tk, pk)
            if tm != tm:
                continue
            te = t_req - tm
            if te < 0.0:
                te = 0.0
            # fuel rate on the map row at this speed, linear in torque between nodes
            j = np.searchsorted(p.eng_t, te, side="right") - 1
            if j > p.eng_t.shape[0] - 2:
                j = p.eng_t.shape[0] - 2
            fr = frow[j] + (te - p.eng_t[j]) / (p.eng_t[j + 1] - p.eng_t[j]) * (frow[j + 1] - frow[j])
            f = fr * dt
            if f < fuel[im]:
                fuel[im] = f
                gear[im] = g + 1
                t_ice[im] = te
                t_em[im] = tm
    return shift


@njit(cache=True, nogil=True)
def build_kernel(power, speed, dt, de_step, m_min, p, fuel, gear, t_ice, t_em, e_shift, t_req):
    n_t = p.mot_t.shape[0]
    tk = np.empty(2 * n_t - 1)
    pk = np.empty(2 * n_t - 1)
    frow = np.empty(p.eng_t.shape[0])
    for iv in range(speed.shape[0]):
        for ip in range(power.shape[0]):
            e_shift[ip, iv] = build_cell(power[ip], speed[iv], dt, de_step, m_min, p, tk, pk, frow,
                                         fuel[ip, iv], gear[ip, iv], t_ice[ip, iv], t_em[ip, iv],
                                         t_req[ip, iv])


@njit(cache=True, nogil=True)
def edge_de(P, v, dt, gear, t_ice, electric, p, tk, pk):
    """Battery-energy change (J) of an edge: gear and engine torque fixed, the motor takes the rest.

    Electric braking edges regenerate as much of the request as motor and battery allow (friction
    brakes take the rest). NaN if infeasible. Used for the rounding sensitivities (eq. 38).
    """
    ratio = p.ratios[gear - 1]
    w = v / p.r_wheel * ratio
    tmax = motor_nodes(w, p, tk, pk)
    if tmax < 0.0:
        return np.nan
    t_req = request_torque(P / v * p.r_wheel, ratio, p.eta_trans)
    if electric and t_req < 0.0:
        return _regen_min_de(t_req, tmax, dt, p, tk, pk)
    tm = t_req - t_ice
    if abs(tm) > tmax:
        return np.nan
    pb = battery_internal_power(inverter_dc_power(nodes_eval(tm, tk, pk), p.eta_inv), p)
    if pb == INF:
        return np.nan
    return pb * dt


@njit(cache=True, nogil=True)
def sensitivity_kernel(power, speed, dt, p, fuel, gear, t_ice, dedp, dedv):
    """d(dE)/dP and d(dE)/dv of each cell's representative edge, by central differences.

    The representative edge is the electric one where it exists (the edge eq. 25 puts on the lattice),
    otherwise the median feasible hybrid edge (its gear and engine torque held, the motor taking the
    change). NaN where neither exists.
    """
    n_t = p.mot_t.shape[0]
    tk = np.empty(2 * n_t - 1)
    pk = np.empty(2 * n_t - 1)
    dp = 50.0
    dv = 0.05
    n_m = fuel.shape[2]
    for iv in range(1, speed.shape[0]):
        v = speed[iv]
        for ip in range(power.shape[0]):
            P = power[ip]
            g = 0
            te = 0.0
            electric = False
            n_ok = 0
            for im in range(n_m):
                if fuel[ip, iv, im] == 0.0 and gear[ip, iv, im] > 0:
                    g = gear[ip, iv, im]
                    electric = True
                    break
                if fuel[ip, iv, im] < INF:
                    n_ok += 1
            if not electric and n_ok > 0:
                k = 0
                for im in range(n_m):
                    if fuel[ip, iv, im] < INF:
                        if k == n_ok // 2:
                            g = gear[ip, iv, im]
                            te = t_ice[ip, iv, im]
                            break
                        k += 1
            if g == 0:
                continue
            a = edge_de(P + dp, v, dt, g, te, electric, p, tk, pk)
            b = edge_de(P - dp, v, dt, g, te, electric, p, tk, pk)
            dedp[ip, iv] = (a - b) / (2 * dp)
            lo = max(v - dv, 1e-3)
            a = edge_de(P, v + dv, dt, g, te, electric, p, tk, pk)
            b = edge_de(P, lo, dt, g, te, electric, p, tk, pk)
            dedv[ip, iv] = (a - b) / (v + dv - lo)


def _fill_nearest_along_power(a: np.ndarray) -> np.ndarray:
    """Replace NaNs by the nearest finite value along the power axis (same speed); 0 if none."""
    out = a.copy()
    idx = np.arange(a.shape[0])
    for iv in range(a.shape[1]):
        col = a[:, iv]
        ok = np.isfinite(col)
        if not ok.any():
            out[:, iv] = 0.0
            continue
        src = idx[ok]
        nearest = src[np.clip(np.searchsorted(src, idx), 0, len(src) - 1)]
        left = src[np.clip(np.searchsorted(src, idx) - 1, 0, len(src) - 1)]
        pick = np.where(np.abs(left - idx) <= np.abs(nearest - idx), left, nearest)
        out[:, iv] = np.where(ok, col, col[pick])
    return out


def build_tables(params: Params, solver: SolverConfig, key: str = "", progress=None) -> Tables:
    """Compute the lookup tables for one vehicle configuration (a few seconds with numba)."""
    t0 = time.perf_counter()
    power, speed = table_axes(solver)
    dt, de = solver["time_step"], solver["energy_step"]
    m_min, n_m = energy_axis(params, dt, de)
    n_p, n_v, n_g = len(power), len(speed), len(params.ratios)
    fuel = np.empty((n_p, n_v, n_m), np.float32)
    gear = np.empty((n_p, n_v, n_m), np.int8)
    t_ice = np.empty((n_p, n_v, n_m), np.float32)
    t_em = np.empty((n_p, n_v, n_m), np.float32)
    e_shift = np.empty((n_p, n_v))
    t_req = np.empty((n_p, n_v, n_g), np.float32)
    if progress:
        progress(f"building lookup tables {n_p} x {n_v} x {n_m} ...")
    build_kernel(power, speed, dt, de, m_min, params, fuel, gear, t_ice, t_em, e_shift, t_req)
    dedp = np.full((n_p, n_v), np.nan)
    dedv = np.full((n_p, n_v), np.nan)
    sensitivity_kernel(power, speed, dt, params, fuel, gear, t_ice, dedp, dedv)
    dedp[:, 0] = 0.0
    dedv[:, 0] = 0.0
    # Cells with no feasible edge at all (beyond the drivetrain) never enter a plan; give them the
    # nearest defined value so the array stays finite.
    dedp = _fill_nearest_along_power(dedp).astype(np.float32)
    dedv = _fill_nearest_along_power(dedv).astype(np.float32)
    tab = Tables(power=power, speed=speed, m_min=m_min, energy_step=de, dt=dt, fuel=fuel, gear=gear,
                 t_ice=t_ice, t_em=t_em, e_shift=e_shift, dedp=dedp, dedv=dedv, t_req_ref=t_req, key=key)
    tab.build_seconds = time.perf_counter() - t0
    return tab


# ---------------------------------------------------------------------------------------------
# Cache: atomic write, keyed and checked by the config hash, verified by a checksum on load
# ---------------------------------------------------------------------------------------------

def _code_hash() -> str:
    """Hash of the sources that define table contents: new code never reuses old tables."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in ("model.py", "maps.py", "tables.py"):
        h.update((here / name).read_bytes())
    return h.hexdigest()


def default_cache_dir() -> Path:
    env = os.environ.get("EMS_DP_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ems_dp" / "tables"


def _checksum(arrays: dict) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_tables(tab: Tables, path: Path) -> None:
    """Write atomically (temp file + rename) with metadata and a checksum."""
    arrays = {a: getattr(tab, a) for a in _ARRAYS}
    arrays["power"] = tab.power
    arrays["speed"] = tab.speed
    meta = {"format": TABLE_FORMAT, "key": tab.key, "m_min": tab.m_min, "energy_step": tab.energy_step,
            "dt": tab.dt, "build_seconds": tab.build_seconds, "checksum": _checksum(arrays)}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_tables_file(path: Path, expected_key: str | None = None) -> Tables:
    """Load and verify a cache file; raises CacheError if corrupt, truncated or for another config."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            arrays = {name: z[name] for name in (*_ARRAYS, "power", "speed")}
    except FileNotFoundError:
        raise
    except Exception as exc:  # zip/npy errors of a damaged file
        raise CacheError(f"{path}: table cache is corrupt or truncated ({type(exc).__name__})") from None
    if meta.get("format") != TABLE_FORMAT:
        raise CacheError(f"{path}: table cache format {meta.get('format')} != {TABLE_FORMAT}")
    if expected_key is not None and meta.get("key") != expected_key:
        raise CacheError(f"{path}: table cache was built for another configuration "
                         f"(key {str(meta.get('key'))[:12]}, expected {expected_key[:12]})")
    if _checksum(arrays) != meta.get("checksum"):
        raise CacheError(f"{path}: table cache checksum mismatch (file damaged)")
    return Tables(power=arrays["power"], speed=arrays["speed"], m_min=int(meta["m_min"]),
                  energy_step=float(meta["energy_step"]), dt=float(meta["dt"]),
                  **{a: arrays[a] for a in _ARRAYS}, key=meta["key"],
                  build_seconds=float(meta.get("build_seconds", 0.0)))


def table_key(vehicle: VehicleConfig, solver: SolverConfig) -> str:
    """Cache key: vehicle config, map files, table grids, table format and table code."""
    return config_hash(vehicle, solver, {"format": TABLE_FORMAT, "code": _code_hash()})


def cache_path(key: str, cache_dir: Path | None = None) -> Path:
    return (cache_dir or default_cache_dir()) / f"ltdp_{key[:24]}.npz"


def load_or_build(vehicle: VehicleConfig, solver: SolverConfig, params: Params | None = None,
                  cache_dir: Path | None = None, rebuild: bool = True, log=None) -> Tables:
    """Tables for this config: from the cache if valid, else built (and cached) or refused.

    rebuild=False refuses (CacheError) instead of rebuilding a missing or invalid cache.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr))
    key = table_key(vehicle, solver)
    path = cache_path(key, cache_dir)
    if path.exists():
        try:
            t0 = time.perf_counter()
            tab = load_tables_file(path, key)
            log(f"loaded {tab.describe()} from {path} in {time.perf_counter() - t0:.2f} s")
            return tab
        except CacheError as exc:
            if not rebuild:
                raise
            log(f"{exc}; rebuilding")
    elif not rebuild:
        raise CacheError(f"{path}: no table cache for this configuration (key {key[:12]})")
    params = params or build_params(vehicle)
    tab = build_tables(params, solver, key=key, progress=log)
    save_tables(tab, path)
    log(f"built {tab.describe()} in {tab.build_seconds:.1f} s -> {path}")
    return tab
