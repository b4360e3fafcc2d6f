"""The vehicle's parameters as the numba kernels take them: `Params`, a numba StructRef of floats and
arrays (SI units) built from the vehicle configuration and its maps (`build_params`), and the operating
modes and constants the kernels share. The physics itself is in `model.py`.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.experimental import structref

from ems_dp.config import VehicleConfig
from ems_dp.contract import Mode
from ems_dp.maps import (load_battery_curves, load_engine_map, load_inverter_loss, load_motor_map,
                         load_transmission_loss, with_inverter_losses)

# Operating modes as plain ints for the numba kernels (defined in contract.Mode)
MODE_STANDSTILL = int(Mode.STANDSTILL)
MODE_ELECTRIC = int(Mode.ELECTRIC)
MODE_HYBRID = int(Mode.HYBRID)

INF = math.inf

# Air density models (config ambient.air_density_model)
AIR_CONSTANT = 0
AIR_ISA = 1
ISA_LAPSE = 0.0065          # K/m, troposphere temperature lapse rate
ISA_R = 287.05287           # J/(kg K), specific gas constant of dry air
ISA_G0 = 9.80665            # m/s^2, standard gravity of the barometric formula


class _ParamFields(NamedTuple):
    """Model parameters in SI units (the fields of `Params`)."""

    mass: float            # kg
    gravity: float         # m/s^2
    roll: float            # -, rolling-resistance coefficient
    drag_area: float       # m^2, 1/2 c_w A_f (the drag force is rho * drag_area * v^2)
    air_model: int         # AIR_CONSTANT or AIR_ISA
    air_rho: float         # kg/m^3, density of the constant model
    air_t0: float          # K, ISA sea-level temperature
    air_p0: float          # Pa, ISA sea-level pressure
    elevation_default: float  # m, elevation assumed where a drive gives none
    mass_eff: float        # kg, m + J_wheel / r^2
    r_wheel: float         # m
    ratios: np.ndarray     # -, overall ratio per gear (gearbox x final drive), index gear-1
    eta_trans: float       # -, constant efficiency (used unless trans_table)
    trans_table: int       # 1: losses from the table below (transmission.losses: table), 0: eta_trans
    trans_w: np.ndarray    # rad/s, table input speeds (starts at 0)
    trans_t: np.ndarray    # N m, table input torques (signed, increasing)
    trans_loss: np.ndarray # N m [gear, w, t], loss torque at the input
    eng_w: np.ndarray      # rad/s
    eng_t: np.ndarray      # N m, starts at 0
    eng_f: np.ndarray      # kg/s [w, t]
    eng_curve: np.ndarray  # N m full-load curve on eng_w
    eng_kinks: np.ndarray  # int, indices into eng_t of the columns where the fuel rate's slope increases
    eng_tmax: float        # N m
    gear_shift: float      # kg charged per gear shift (0: shifts are free)
    gear_dwell: float      # s a gear stays engaged after a shift before the next (0: none)
    eng_pmax: float        # W
    eng_wmin: float        # rad/s, lowest coupled speed
    eng_wmax: float        # rad/s
    eng_start: float       # kg of fuel charged per engine start (0: starts are free)
    eng_derate: int        # 1: full load x air density / eng_rho_ref (engine.full_load_altitude), 0: none
    eng_rho_ref: float     # kg/m^3, air density the map's full load holds at (sea level of the atmosphere)
    mot_w: np.ndarray      # rad/s, starts at 0
    mot_t: np.ndarray      # N m, starts at 0
    mot_loss: np.ndarray   # W [w, t], symmetric in torque sign
    mot_curve: np.ndarray  # N m limit on mot_w
    mot_tmax: float        # N m
    mot_pmax: float        # W
    mot_wmax: float        # rad/s
    eta_inv: float         # -
    v0: float              # V, open-circuit voltage (battery.model table: the mean over the SOC range)
    r_batt: float          # ohm (battery.model table: the discharge resistance at SOC 0.5)
    bat_model: int         # 0: V0 and R constant (battery.model: constant), 1: the curves below
    bat_v: np.ndarray      # V, pack open-circuit voltage on a uniform state-of-energy grid 0..1 (e / e_cap)
    bat_rd: np.ndarray     # ohm, pack discharge resistance on the same grid
    bat_rc: np.ndarray     # ohm, pack charge resistance on the same grid
    p_batt_max: float      # W, internal (chemical) power limit, discharge (I_max x the lowest V0 of the window)
    p_batt_min: float      # W, internal power limit, charge (negative; the same rule)
    e_cap: float           # J, nominal battery energy
    e_min: float           # J, usable window low
    e_max: float           # J, usable window high
    lhv: float             # J/kg
    fuel_density: float    # kg/m^3
    co2_el: float          # kg CO2 per J electricity
    co2_fuel: float        # kg CO2 per kg fuel


@structref.register
class ParamsType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Params(structref.StructRefProxy):
    """Model parameters in SI units (fields: see `_ParamFields`), for the numba kernels.

    A numba structure passed by reference: a kernel taking `p` costs one reference count per call,
    where a tuple holding these arrays would cost one per array (~0.1 us a call on the hot paths).
    Python code reads the fields as attributes; the object pickles.
    """

    def __new__(cls, **fields):
        values = _ParamFields(**fields)._replace(
            ratios=np.ascontiguousarray(fields["ratios"], np.float64),
            eng_f=np.ascontiguousarray(fields["eng_f"], np.float64),
            mot_loss=np.ascontiguousarray(fields["mot_loss"], np.float64),
            trans_loss=np.ascontiguousarray(fields["trans_loss"], np.float64),
            trans_w=np.ascontiguousarray(fields["trans_w"], np.float64),
            trans_t=np.ascontiguousarray(fields["trans_t"], np.float64), trans_table=int(fields["trans_table"]),
            eng_kinks=np.ascontiguousarray(fields["eng_kinks"], np.int64),
            air_model=int(fields["air_model"]), eng_derate=int(fields["eng_derate"]),
            bat_model=int(fields["bat_model"]), bat_v=np.ascontiguousarray(fields["bat_v"], np.float64),
            bat_rd=np.ascontiguousarray(fields["bat_rd"], np.float64),
            bat_rc=np.ascontiguousarray(fields["bat_rc"], np.float64))
        self = structref.StructRefProxy.__new__(cls, *values)
        self._values = values
        return self

    def __getattr__(self, name):
        try:
            return getattr(self.__dict__["_values"], name)
        except (KeyError, AttributeError):
            raise AttributeError(name) from None

    def __reduce__(self):
        return (_params_from_fields, (self._values._asdict(),))


def _params_from_fields(fields: dict) -> Params:
    return Params(**fields)


structref.define_proxy(Params, ParamsType, list(_ParamFields._fields))


@njit(cache=True)
def _new_params(*values):
    return Params(*values)


# The proxy's own constructor is compiled anew in every process (~0.5 s and ~55 MB of compiler memory that
# stays resident); this one comes from numba's cache.
Params._StructRefProxy__numba_ctor = _new_params


def engine_kinks(torque: np.ndarray, fuel_rate: np.ndarray, rel: float = 1e-3) -> np.ndarray:
    """Indices of the torque columns of a fuel map where the fuel rate's slope in torque increases at
    some speed.

    The map is linear in torque between columns, so at a fixed battery-energy price the best engine
    torque of a step is one of these columns or the full-load torque; solvers add them as extra edges.
    """
    slope = np.diff(fuel_rate, axis=1) / np.diff(torque)[None, :]
    kink = np.any(slope[:, 1:] > slope[:, :-1] * (1.0 + rel) + 1e-15, axis=0)
    return np.ascontiguousarray(np.flatnonzero(kink) + 1, dtype=np.int64)


def sea_level_air_density(amb: dict) -> float:
    """kg/m^3 at 0 m of the configured atmosphere (ambient section): ISA p0 / (R T0), or the constant."""
    if amb["air_density_model"] == "constant":
        return float(amb["air_density"])
    return float(amb["sea_level_pressure"] / (ISA_R * amb["sea_level_temperature"]))


def build_params(cfg: VehicleConfig) -> Params:
    """Assemble `Params` from a validated vehicle config (loads and scales the maps)."""
    b, body, tr, amb = cfg["battery"], cfg["body"], cfg["transmission"], cfg["ambient"]
    em, mm = load_engine_map(cfg), load_motor_map(cfg)
    inverter = cfg.inverter_model
    if inverter == "table":     # one electric-drive loss map: the kernels are unchanged
        mm = with_inverter_losses(mm, load_inverter_loss(cfg, mm))
    r = body["wheel_radius"]
    ratios = np.array([g * f for g, f in zip(tr["gear_ratios"], tr["final_drive"])])
    if tr["losses"] == "table":
        tl = load_transmission_loss(cfg, ratios)
        trans = dict(trans_table=1, trans_w=tl.speed, trans_t=tl.torque, trans_loss=tl.loss)
    else:       # (placeholders of the right types: the kernels read them only with trans_table)
        trans = dict(trans_table=0, trans_w=np.zeros(2), trans_t=np.array([-1.0, 1.0]),
                     trans_loss=np.zeros((len(ratios), 2, 2)))
    cap = cfg.battery_capacity
    if b["model"] == "table":
        bc = load_battery_curves(cfg)
        bat = dict(bat_model=1, bat_v=bc.voltage, bat_rd=bc.r_discharge, bat_rc=bc.r_charge)
        # the power limits: the current limits at the lowest open-circuit voltage of the SOC window (one
        # limit for every state, so that a plan at a limit stays feasible wherever the SOC lies in it)
        u = np.linspace(0.0, 1.0, len(bc.voltage))
        inside = (u >= b["soc_min"] - 1e-12) & (u <= b["soc_max"] + 1e-12)
        v_low = float(min(bc.voltage[inside].min(), np.interp(b["soc_min"], u, bc.voltage)))
    else:
        bat = dict(bat_model=0, bat_v=np.full(2, b["open_circuit_voltage"]),
                   bat_rd=np.full(2, b["internal_resistance"]), bat_rc=np.full(2, b["internal_resistance"]))
        v_low = b["open_circuit_voltage"]
    return Params(
        mass=body["mass"], gravity=body["gravity"], roll=body["rolling_resistance"],
        drag_area=0.5 * body["drag_coefficient"] * body["frontal_area"],
        air_model=AIR_ISA if amb["air_density_model"] == "isa" else AIR_CONSTANT, air_rho=amb["air_density"],
        air_t0=amb["sea_level_temperature"], air_p0=amb["sea_level_pressure"],
        elevation_default=amb["default_elevation"],
        mass_eff=body["mass"] + body["wheel_inertia"] / r ** 2, r_wheel=r,
        ratios=ratios, eta_trans=tr["efficiency"], **trans,
        gear_shift=tr["shift_fuel"], gear_dwell=tr["min_dwell"],
        eng_w=em.speed, eng_t=em.torque, eng_f=np.ascontiguousarray(em.fuel_rate), eng_curve=em.max_torque,
        eng_kinks=engine_kinks(em.torque, em.fuel_rate),
        eng_tmax=em.torque_max, eng_pmax=em.power_max, eng_wmin=em.speed_min, eng_wmax=em.speed_max,
        eng_start=cfg["engine"]["start_fuel"],
        eng_derate=int(cfg["engine"]["full_load_altitude"] == "air_density"),
        eng_rho_ref=sea_level_air_density(amb),
        mot_w=mm.speed, mot_t=mm.torque, mot_loss=np.ascontiguousarray(mm.loss), mot_curve=mm.max_torque,
        mot_tmax=mm.torque_max, mot_pmax=mm.power_max, mot_wmax=mm.speed_max,
        # the inverter: inside the motor map (motor + controller), its table added to the map, or a constant
        eta_inv=cfg["inverter"]["efficiency"] if inverter == "efficiency" else 1.0,
        v0=b["open_circuit_voltage"], r_batt=b["internal_resistance"], **bat,
        p_batt_max=v_low * b["current_max_discharge"], p_batt_min=-v_low * b["current_max_charge"],
        e_cap=cap, e_min=b["soc_min"] * cap, e_max=b["soc_max"] * cap,
        lhv=cfg["engine"]["lower_heating_value"], fuel_density=cfg["engine"]["fuel_density"],
        co2_el=cfg["emissions"]["co2_electricity_g_per_mj"] * 1e-3 / 1e6,
        co2_fuel=cfg["emissions"]["co2_per_fuel_mass"],
    )
