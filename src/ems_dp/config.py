"""Load and validate vehicle.yaml and solver.yaml.

Each file is checked against a schema: every field present, of the right type, finite and in range,
no unknown (mistyped) fields. Errors name the file and the dotted field path.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ems_dp.errors import ConfigError

PACKAGE_ROOT = Path(__file__).resolve().parents[2]


def default_config_dir() -> Path:
    """Directory holding vehicle.yaml / solver.yaml: $EMS_DP_CONFIG_DIR, the source tree, or share/."""
    env = os.environ.get("EMS_DP_CONFIG_DIR")
    if env:
        return Path(env)
    here = PACKAGE_ROOT / "config"
    if here.is_dir():
        return here
    # installed by colcon: <prefix>/share/ems_dp/config
    return Path(__file__).resolve().parents[4] / "share" / "ems_dp" / "config"


# Schema: field -> (kind, low, high). kind: "float", "str", "floatlist", "bool", or "choice" (low is
# the tuple of allowed strings). Bounds are inclusive.
_F = "float"
VEHICLE_SCHEMA: dict[str, dict[str, tuple]] = {
    "body": {
        "mass": (_F, 100.0, 10000.0),
        "frontal_area": (_F, 0.1, 20.0),
        "drag_coefficient": (_F, 0.05, 2.0),
        "rolling_resistance": (_F, 0.0, 0.1),
        "wheel_radius": (_F, 0.1, 1.0),
        "wheel_inertia": (_F, 0.0, 100.0),
        "gravity": (_F, 9.0, 10.5),
    },
    "ambient": {
        "air_density_model": ("choice", ("isa", "constant"), None),
        "sea_level_temperature": (_F, 200.0, 340.0),
        "sea_level_pressure": (_F, 80000.0, 110000.0),
        "air_density": (_F, 0.3, 1.5),
        "default_elevation": (_F, -500.0, 6000.0),
    },
    "transmission": {
        "gear_ratios": ("floatlist", 0.1, 10.0),
        "final_drive": ("floatlist", 0.5, 20.0),
        "efficiency": (_F, 0.5, 1.0),
        "losses": ("choice", ("efficiency", "table"), None),
        "loss_table": ("str", None, None),
        "shift_fuel": (_F, 0.0, 0.01),
        "min_dwell": (_F, 0.0, 10.0),
    },
    "engine": {
        "map": ("str", None, None),
        "torque_scale": (_F, 0.1, 10.0),
        "fuel_scale": (_F, 0.1, 10.0),
        "speed_scale": (_F, 0.1, 10.0),
        "torque_max": (_F, 1.0, 2000.0),
        "power_max": (_F, 1000.0, 1e6),
        "speed_min_coupled": (_F, 0.0, 2000.0),
        "speed_max": (_F, 10.0, 2000.0),
        "start_fuel": (_F, 0.0, 0.01),
        "full_load_altitude": ("choice", ("air_density", "none"), None),
        "lower_heating_value": (_F, 1e7, 1e8),
        "fuel_density": (_F, 500.0, 1000.0),
    },
    "motor": {
        "map": ("str", None, None),
        "speed_scale": (_F, 0.1, 10.0),
        "torque_scale": (_F, 0.1, 10.0),
        "torque_max": (_F, 1.0, 5000.0),
        "power_max": (_F, 1000.0, 1e6),
        "speed_max": (_F, 10.0, 5000.0),
        "efficiency_placeholder": (_F, 0.0, 1.0),
        "placeholder_losses": ("choice", ("fit", "extrapolate"), None),
    },
    "inverter": {"efficiency": (_F, 0.5, 1.0), "included_in_motor_map": ("bool", None, None),
                 "losses": ("choice", ("efficiency", "table"), None), "loss_table": ("str", None, None)},
    "battery": {
        "capacity_kwh": (_F, 0.1, 200.0),
        "open_circuit_voltage": (_F, 10.0, 1500.0),
        "internal_resistance": (_F, 1e-4, 10.0),
        "current_max_discharge": (_F, 1.0, 5000.0),
        "current_max_charge": (_F, 1.0, 5000.0),
        "soc_min": (_F, 0.0, 1.0),
        "soc_max": (_F, 0.0, 1.0),
        "model": ("choice", ("constant", "table"), None),
        "cell_table": ("str", None, None),
        "temperature": (_F, 200.0, 400.0),
    },
    "emissions": {
        "co2_electricity_g_per_mj": (_F, 0.0, 1000.0),
        "co2_per_fuel_mass": (_F, 0.0, 10.0),
    },
}

SOLVER_SCHEMA: dict[str, Any] = {
    "time_step": (_F, 0.1, 10.0),
    "energy_step": (_F, 10.0, 1e5),
    "tables": {
        "power_min": (_F, -1e6, 0.0),
        "power_max": (_F, 0.0, 1e6),
        "power_step": (_F, 10.0, 1e5),
        "speed_max_kmh": (_F, 10.0, 400.0),
        "speed_step_kmh": (_F, 0.05, 10.0),
        "elevation_max": (_F, 0.0, 9000.0),
        "elevation_step": (_F, 100.0, 9000.0),
    },
    "ltdp": {"cost_to_go_mb": (_F, 0.001, 1e6)},
    "prediction": {"ensemble_weight": (_F, 0.01, 1.0), "slow_window_s": (_F, 2.0, 600.0),
                   "trust_lead_s": (_F, 1.0, 3600.0), "replay_s": (_F, 10.0, 36000.0),
                   "min_evidence_s": (_F, 0.0, 36000.0)},
    "dp": {"energy_step": (_F, 10.0, 1e5), "motor_torque_step": (_F, 0.01, 50.0)},
    "strategies": {
        "soc_correction_factor": (_F, 0.0, 20.0),
        "ecms": {"factor_min": (_F, 0.0, 100.0), "factor_max": (_F, 0.0, 100.0),
                 "soc_tolerance": (_F, 1e-7, 0.1)},
        "aecms": {"factor_initial": (_F, 0.0, 100.0), "kp": (_F, 0.0, 1e4), "ki": (_F, 0.0, 1e3),
                  "factor_min": (_F, 0.0, 100.0), "factor_max": (_F, 0.0, 100.0)},
        "cdcs": {"soc_band": (_F, 0.0, 0.5), "engine_on_power": (_F, 0.0, 1e6),
                 "engine_speed_min_rpm": (_F, 0.0, 20000.0)},
    },
}


def _check_value(src: str, path: str, value: Any, spec: tuple) -> Any:
    kind, lo, hi = spec
    if kind == "str":
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{src}: field '{path}' must be a non-empty string, got {value!r}")
        return value
    if kind == "choice":
        if value not in lo:
            raise ConfigError(f"{src}: field '{path}' must be one of {', '.join(lo)}, got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{src}: field '{path}' must be true or false, got {value!r}")
        return value
    if kind == "floatlist":
        if not isinstance(value, list) or not value:
            raise ConfigError(f"{src}: field '{path}' must be a non-empty list of numbers, got {value!r}")
        return tuple(_check_value(src, f"{path}[{i}]", v, (_F, lo, hi)) for i, v in enumerate(value))
    # float
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{src}: field '{path}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{src}: field '{path}' must be finite, got {value}")
    if value < lo or value > hi:
        raise ConfigError(f"{src}: field '{path}' = {value:g} is out of range [{lo:g}, {hi:g}]")
    return value


def _validate(src: str, data: Any, schema: dict, prefix: str = "") -> dict:
    if not isinstance(data, dict):
        where = f"section '{prefix.rstrip('.')}'" if prefix else "top level"
        raise ConfigError(f"{src}: {where} must be a mapping, got {type(data).__name__}")
    out = {}
    for key, spec in schema.items():
        path = prefix + key
        if key not in data:
            raise ConfigError(f"{src}: missing field '{path}'")
        if isinstance(spec, dict):
            out[key] = _validate(src, data[key], spec, path + ".")
        else:
            out[key] = _check_value(src, path, data[key], spec)
    unknown = sorted(set(data) - set(schema))
    if unknown:
        raise ConfigError(f"{src}: unknown field '{prefix + str(unknown[0])}' (mistyped?)")
    return out


def read_yaml_mapping(path: Path) -> dict:
    """A YAML file whose top level is a mapping (ConfigError otherwise, or if unreadable)."""
    data = _read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def _read_yaml(path: Path) -> Any:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None


@dataclass(frozen=True)
class VehicleConfig:
    """Validated vehicle.yaml; `data` is the nested dict of checked values, `base_dir` resolves maps.

    `preset` names the physics preset applied on top of the file ("physical": none).
    """

    data: dict
    base_dir: Path
    source: str
    preset: str = "physical"

    def __getitem__(self, section: str) -> dict:
        return self.data[section]

    @property
    def battery_capacity(self) -> float:
        """Nominal battery energy, J."""
        return self.data["battery"]["capacity_kwh"] * 3.6e6

    def map_path(self, which: str) -> Path:
        return (self.base_dir / self.data[which]["map"]).resolve()

    def transmission_table_path(self) -> Path:
        """The transmission loss table (used with `transmission.losses: table`)."""
        return (self.base_dir / self.data["transmission"]["loss_table"]).resolve()

    def battery_table_path(self) -> Path:
        """The battery cell table (used with `battery.model: table`)."""
        return (self.base_dir / self.data["battery"]["cell_table"]).resolve()

    def inverter_table_path(self) -> Path:
        """The inverter loss table (used with `inverter.losses: table`)."""
        return (self.base_dir / self.data["inverter"]["loss_table"]).resolve()

    @property
    def inverter_model(self) -> str:
        """How the inverter's losses are counted: 'in motor map', 'efficiency' or 'table'."""
        inv = self.data["inverter"]
        return "in motor map" if inv["included_in_motor_map"] else inv["losses"]


@dataclass(frozen=True)
class SolverConfig:
    """Validated solver.yaml."""

    data: dict
    source: str

    def __getitem__(self, section: str):
        return self.data[section]


# Physics presets. "physical" is the shipped vehicle.yaml as it is (the physically consistent set);
# every other preset is a file presets/<name>.yaml of overrides applied on top of the vehicle file.
PRESETS = ("physical", "paper")


def physics_summary(vehicle: "VehicleConfig") -> dict:
    """The physics assumptions of a configuration: its preset and the fields the presets differ in."""
    amb = vehicle["ambient"]
    return {"vehicle": vehicle.source, "preset": vehicle.preset, "air_density_model": amb["air_density_model"],
            "air_density": amb["air_density"] if amb["air_density_model"] == "constant" else None,
            "sea_level_temperature_k": amb["sea_level_temperature"],
            "inverter_in_motor_map": vehicle["inverter"]["included_in_motor_map"],
            "inverter_efficiency": vehicle["inverter"]["efficiency"],
            "inverter_losses": (f"table {vehicle['inverter']['loss_table']}" if vehicle.inverter_model == "table"
                                else None),
            "motor_placeholder_losses": vehicle["motor"]["placeholder_losses"],
            "engine_full_load_altitude": vehicle["engine"]["full_load_altitude"],
            "battery": (f"table {vehicle['battery']['cell_table']} at {vehicle['battery']['temperature']:g} K"
                        if vehicle["battery"]["model"] == "table" else "constant"),
            "transmission_losses": (f"table {vehicle['transmission']['loss_table']}"
                                    if vehicle["transmission"]["losses"] == "table"
                                    else f"efficiency {vehicle['transmission']['efficiency']:g}"),
            "gear_shift_fuel_kg": vehicle["transmission"]["shift_fuel"],
            "gear_min_dwell_s": vehicle["transmission"]["min_dwell"]}


def describe_physics(ph: dict) -> str:
    """One line for a physics_summary."""
    air = (f"air {ph['air_density']:g} kg/m^3 everywhere" if ph["air_density_model"] == "constant"
           else f"ISA air density at the road elevation ({ph['sea_level_temperature_k']:g} K at sea level)")
    inv = ("inverter inside the motor map" if ph["inverter_in_motor_map"]
           else f"inverter loss {ph['inverter_losses']} on top of the motor map" if ph.get("inverter_losses")
           else f"inverter {ph['inverter_efficiency']:g} on top of the motor map")
    loss = ("fitted motor loss model at the map's placeholders" if ph["motor_placeholder_losses"] == "fit"
            else "extrapolated motor losses at the map's placeholders")
    gearbox = ph.get("transmission_losses")
    full = {"air_density": "engine full load scaled by air density", "none": "engine full load at any altitude"
            }.get(ph.get("engine_full_load_altitude"))
    battery = ph.get("battery")
    shift, dwell = ph.get("gear_shift_fuel_kg") or 0.0, ph.get("gear_min_dwell_s") or 0.0
    return (f"preset {ph['preset']} ({air}; {inv}; {loss}" + (f"; gearbox {gearbox}" if gearbox else "")
            + (f"; {full}" if full else "")
            + (f"; battery OCV and R over SOC from {battery[6:]}" if battery and battery != "constant" else "")
            + (f"; {shift * 1e3:g} g per gear shift, {dwell:g} s minimum dwell" if shift or dwell else "") + ")")


def _merge(base: Any, over: Any, src: str, prefix: str = "") -> Any:
    """`base` with the fields of `over` replaced (nested mappings merged field by field)."""
    if not isinstance(over, dict) or not isinstance(base, dict):
        return over
    out = dict(base)
    for key, val in over.items():
        if key not in base:
            raise ConfigError(f"{src}: unknown field '{prefix + str(key)}' (mistyped?)")
        out[key] = _merge(base[key], val, src, f"{prefix}{key}.")
    return out


def preset_path(name: str) -> Path:
    return default_config_dir() / "presets" / f"{name}.yaml"


def load_vehicle_config(path: str | os.PathLike | None = None, preset: str | None = None,
                        overrides: dict | None = None, overrides_source: str = "overrides") -> VehicleConfig:
    """Load and validate vehicle.yaml (default: the shipped config), with a physics preset applied.

    preset: one of PRESETS (None = "physical", the file as it is). overrides: vehicle.yaml fields that
    replace the file's (and the preset's), e.g. {"battery": {"capacity_kwh": 8.0}} for a variant;
    overrides_source names them in errors.
    """
    path = Path(path) if path is not None else default_config_dir() / "vehicle.yaml"
    src = str(path)
    preset = preset or "physical"
    if preset not in PRESETS:
        raise ConfigError(f"physics preset '{preset}' is unknown (choose one of {', '.join(PRESETS)})")
    raw = _read_yaml(path)
    if preset != "physical":
        pp = preset_path(preset)
        over = _read_yaml(pp)
        if not isinstance(over, dict) or not isinstance(over.get("overrides"), dict):
            raise ConfigError(f"{pp}: a preset needs a mapping 'overrides'")
        raw = _merge(raw, over["overrides"], str(pp))
        src = f"{src} + preset {preset}"
    if overrides:
        raw = _merge(raw, overrides, overrides_source)
        src = f"{src} + {overrides_source}"
    data = _validate(src, raw, VEHICLE_SCHEMA)
    tr = data["transmission"]
    if len(tr["gear_ratios"]) != len(tr["final_drive"]):
        raise ConfigError(f"{src}: 'transmission.final_drive' has {len(tr['final_drive'])} entries, "
                          f"'transmission.gear_ratios' has {len(tr['gear_ratios'])}: they must match")
    if len(tr["gear_ratios"]) > 16:
        raise ConfigError(f"{src}: 'transmission.gear_ratios' has more than 16 gears")
    b = data["battery"]
    if not b["soc_min"] < b["soc_max"]:
        raise ConfigError(f"{src}: 'battery.soc_min' ({b['soc_min']}) must be below 'battery.soc_max' "
                          f"({b['soc_max']})")
    e = data["engine"]
    if not e["speed_min_coupled"] < e["speed_max"]:
        raise ConfigError(f"{src}: 'engine.speed_min_coupled' must be below 'engine.speed_max'")
    cfg = VehicleConfig(data=data, base_dir=path.resolve().parent, source=src, preset=preset)
    for which in ("engine", "motor"):
        if not cfg.map_path(which).is_file():
            raise ConfigError(f"{src}: '{which}.map' file not found: {cfg.map_path(which)}")
    return cfg


# solver.yaml sections under their earlier names (accepted with a DeprecationWarning) -> names
SOLVER_SECTION_ALIASES = {"lookup_dp": "ltdp", "standard_dp": "dp"}


def _rename_sections(src: str, data: Any) -> Any:
    if not isinstance(data, dict):
        return data
    for old, new in SOLVER_SECTION_ALIASES.items():
        if old in data:
            if new in data:
                raise ConfigError(f"{src}: sections '{old}' and '{new}' are the same; keep '{new}'")
            warnings.warn(f"{src}: section '{old}' is deprecated, call it '{new}'", DeprecationWarning, stacklevel=3)
            data = {(new if k == old else k): v for k, v in data.items()}
    return data


def load_solver_config(path: str | os.PathLike | None = None) -> SolverConfig:
    """Load and validate solver.yaml (default: the shipped config; sections `lookup_dp` and `standard_dp`
    are accepted as the deprecated names of `ltdp` and `dp`)."""
    path = Path(path) if path is not None else default_config_dir() / "solver.yaml"
    src = str(path)
    data = _validate(src, _rename_sections(src, _read_yaml(path)), SOLVER_SCHEMA)
    t = data["tables"]
    if t["power_max"] - t["power_min"] < t["power_step"]:
        raise ConfigError(f"{src}: 'tables.power_max' - 'tables.power_min' must span at least one "
                          f"'tables.power_step'")
    for lo, hi, step, name in ((t["power_min"], t["power_max"], t["power_step"], "power"),
                               (0.0, t["speed_max_kmh"], t["speed_step_kmh"], "speed")):
        n = (hi - lo) / step
        if abs(n - round(n)) > 1e-9:
            raise ConfigError(f"{src}: 'tables.{name}_step' must divide the {name} range evenly")
    k = t["power_min"] / t["power_step"]
    if abs(k - round(k)) > 1e-9:
        raise ConfigError(f"{src}: 'tables.power_min' must be a multiple of 'tables.power_step' "
                          f"(the axis must contain 0 W)")
    for name in ("ecms", "aecms"):
        s = data["strategies"][name]
        if not s["factor_min"] < s["factor_max"]:
            raise ConfigError(f"{src}: 'strategies.{name}.factor_min' must be below 'strategies.{name}.factor_max'")
    return SolverConfig(data=data, source=src)


def config_hash(vehicle: VehicleConfig, solver: SolverConfig, extra: dict | None = None) -> str:
    """SHA-256 over the parsed vehicle config, the map files' bytes and the table grids."""
    h = hashlib.sha256()
    payload = {"vehicle": vehicle.data, "tables": solver.data["tables"],
               "time_step": solver.data["time_step"], "energy_step": solver.data["energy_step"],
               "extra": extra or {}}
    h.update(json.dumps(payload, sort_keys=True).encode())
    for which in ("engine", "motor"):
        h.update(vehicle.map_path(which).read_bytes())
    if vehicle["transmission"]["losses"] == "table":
        h.update(vehicle.transmission_table_path().read_bytes())
    if vehicle.inverter_model == "table":
        h.update(vehicle.inverter_table_path().read_bytes())
    if vehicle["battery"]["model"] == "table":
        h.update(vehicle.battery_table_path().read_bytes())
    return h.hexdigest()
