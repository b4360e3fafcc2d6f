"""Config and map validation: every bad field is refused with a message naming it."""
import shutil

import pytest
import yaml
from conftest import CONFIG

from ems_dp.config import load_solver_config, load_vehicle_config
from ems_dp.errors import ConfigError
from ems_dp.maps import load_engine_map, load_motor_map, read_map_csv


def _write_vehicle(tmp_path, mutate):
    data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
    mutate(data)
    shutil.copytree(CONFIG / "maps", tmp_path / "maps")
    p = tmp_path / "vehicle.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_shipped_configs_load(vehicle, solver_cfg):
    assert vehicle["body"]["mass"] == 1450.0
    assert len(vehicle["transmission"]["gear_ratios"]) == 7
    assert solver_cfg["energy_step"] == 1000.0


@pytest.mark.parametrize("mutate, needle", [
    (lambda d: d["body"].pop("mass"), "missing field 'body.mass'"),
    (lambda d: d["body"].__setitem__("mass", -3.0), "'body.mass' = -3 is out of range"),
    (lambda d: d["body"].__setitem__("mass", "heavy"), "'body.mass' must be a number"),
    (lambda d: d["body"].__setitem__("masss", 1.0), "unknown field 'body.masss'"),
    (lambda d: d["battery"].__setitem__("soc_min", 0.99), "'battery.soc_min'"),
    (lambda d: d["transmission"]["final_drive"].pop(), "'transmission.final_drive' has 6 entries"),
    (lambda d: d["engine"].__setitem__("map", "maps/nope.csv"), "'engine.map' file not found"),
    (lambda d: d.pop("battery"), "missing field 'battery'"),
    (lambda d: d["inverter"].__setitem__("efficiency", float("nan")), "'inverter.efficiency' must be finite"),
    (lambda d: d["inverter"].__setitem__("included_in_motor_map", "yes"),
     "'inverter.included_in_motor_map' must be true or false"),
    (lambda d: d["ambient"].__setitem__("air_density_model", "ISA"),
     "'ambient.air_density_model' must be one of isa, constant"),
    (lambda d: d["ambient"].__setitem__("sea_level_temperature", 15.0), "'ambient.sea_level_temperature' = 15"),
    (lambda d: d["motor"].__setitem__("placeholder_losses", "guess"), "'motor.placeholder_losses' must be one of"),
    (lambda d: d["engine"].__setitem__("start_fuel", 0.5), "'engine.start_fuel' = 0.5 is out of range"),
])
def test_bad_vehicle_config(tmp_path, mutate, needle):
    with pytest.raises(ConfigError, match=None) as ei:
        load_vehicle_config(_write_vehicle(tmp_path, mutate))
    assert needle in str(ei.value)
    assert "\n" not in str(ei.value)


def test_bad_yaml_and_missing_file(tmp_path):
    p = tmp_path / "v.yaml"
    p.write_text("body: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_vehicle_config(p)
    with pytest.raises(ConfigError, match="cannot read config"):
        load_vehicle_config(tmp_path / "absent.yaml")


def test_bad_solver_config(tmp_path):
    data = yaml.safe_load((CONFIG / "solver.yaml").read_text())
    data["tables"]["power_min"] = -120500.0
    data["tables"]["power_max"] = 109500.0
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="multiple of 'tables.power_step'"):
        load_solver_config(p)
    data["tables"]["power_min"] = -120000.0
    data["dp"]["motor_torque_step"] = "fine"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="'dp.motor_torque_step' must be a number"):
        load_solver_config(p)
    data["dp"]["motor_torque_step"] = 1.0
    data["ltdp"]["cost_to_go_mb"] = 0.0
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="'ltdp.cost_to_go_mb' = 0 is out of range"):
        load_solver_config(p)


def test_cost_to_go_budget_from_the_solver_config(tables, params, solver_cfg):
    from ems_dp.solvers.ltdp.solver import LookupDP
    assert LookupDP.from_config(tables, params, solver_cfg).cost_to_go_bytes == \
        solver_cfg["ltdp"]["cost_to_go_mb"] * 1e6 == 16e6


@pytest.mark.parametrize("edit, needle", [
    (lambda rows: rows.__setitem__(6, rows[6].replace("83.7758", "999.0")), "strictly increasing"),
    (lambda rows: rows.__setitem__(7, rows[7].replace("0.1909", "nan")), "NaN or infinite"),
    (lambda rows: rows.__setitem__(7, rows[7] + ",1.0"), "fields, header has"),
    (lambda rows: rows.__setitem__(5, rows[5].replace("fuel_g_per_s@7.5926nm", "fuel@7.59nm")), "is not"),
])
def test_bad_engine_map(tmp_path, edit, needle):
    rows = (CONFIG / "maps" / "engine_honda_insight_1l0_fuel.csv").read_text().splitlines()
    edit(rows)
    p = tmp_path / "m.csv"
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(ConfigError) as ei:
        read_map_csv(p, "fuel_g_per_s")
    assert needle in str(ei.value)


def test_map_scaling_and_assumptions(vehicle):
    e = load_engine_map(vehicle)
    assert e.torque[0] == 0.0
    assert e.torque[-1] == pytest.approx(110.0, abs=0.01)       # scaled to the paper's 110 N m
    # Willans extrapolation: the 0 N m column continues the first two columns' straight line
    slope = (e.fuel_rate[:, 2] - e.fuel_rate[:, 1]) / (e.torque[2] - e.torque[1])
    assert e.fuel_rate[:, 0] == pytest.approx(e.fuel_rate[:, 1] - slope * e.torque[1], rel=1e-9)
    m = load_motor_map(vehicle)
    assert m.speed[-1] == pytest.approx(628.3185, abs=1e-3)      # speed axis x1.5 -> 6000 rpm
    assert (m.loss >= 0).all()
    # placeholders replaced: the zero-speed row has copper losses that grow with torque
    assert m.loss[0, -1] > m.loss[0, 1] > 0


def test_earlier_section_names_still_load(tmp_path):
    """solver.yaml written before the rename (`lookup_dp`, `standard_dp`) loads as `ltdp`, `dp`, with a
    DeprecationWarning; both spellings of one section is an error naming them."""
    data = yaml.safe_load((CONFIG / "solver.yaml").read_text())
    old = {("lookup_dp" if k == "ltdp" else "standard_dp" if k == "dp" else k): v for k, v in data.items()}
    old["standard_dp"]["energy_step"] = 250.0
    p = tmp_path / "old.yaml"
    p.write_text(yaml.safe_dump(old))
    with pytest.warns(DeprecationWarning) as seen:
        cfg = load_solver_config(p)
    assert {str(w.message).split(": ", 1)[1] for w in seen} == {"section 'lookup_dp' is deprecated, call it 'ltdp'",
                                                                "section 'standard_dp' is deprecated, call it 'dp'"}
    assert cfg["dp"]["energy_step"] == 250.0 and cfg["ltdp"] == data["ltdp"]
    p.write_text(yaml.safe_dump({**old, "dp": data["dp"]}))
    with pytest.warns(DeprecationWarning), pytest.raises(ConfigError, match="sections 'standard_dp' and 'dp' are"):
        load_solver_config(p)
