"""The ems-dp command line: compare's JSON contract, and one-line errors for every bad input."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import CONFIG, VAIL

from ems_dp.cli import main
from ems_dp.plan import Plan, Solver


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_compare_json_contract(capsys):
    code, out, err = _run(capsys, "compare", "--cycle", str(VAIL), "--start", "200", "--duration", "240",
                          "--soc-initial", "0.9", "--soc-final", "0.85", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert set(d) >= {"cycle", "dp", "ltdp", "error_pct", "speedup"}
    assert set(d["cycle"]) >= {"name", "duration_s", "distance_km"}
    for s in ("dp", "ltdp"):
        assert set(d[s]) >= {"solve_s", "soc_final", "fuel_g", "fuel_l_per_100km", "battery_kwh_per_100km",
                             "total_energy_mj", "co2_g_per_km", "engine_starts", "gear_shifts"}
        assert d[s]["gear_shifts"] > 0 and d[s]["engine_starts"] >= 0
    assert set(d["error_pct"]) >= {"fuel_l_per_100km", "battery_kwh_per_100km", "total_energy_mj",
                                   "co2_g_per_km"}
    assert d["cycle"]["duration_s"] == 240
    assert abs(d["error_pct"]["fuel_l_per_100km"]) < 0.05
    assert d["speedup"] > 1.0
    assert d["physics"]["preset"] == "physical" and d["physics"]["air_density_model"] == "isa"
    assert err == ""                      # --json: quiet (no progress, no log lines)


def test_compare_says_which_physics(capsys):
    code, out, err = _run(capsys, "compare", "--cycle", str(VAIL), "--duration", "60", "--soc-initial", "0.9",
                          "--soc-final", "0.88", "--preset", "paper", "--quiet")
    assert code == 0, err
    assert "Physics: preset paper (air 1.2 kg/m^3 everywhere; inverter 0.92 on top of the motor map" in out
    with pytest.raises(SystemExit):          # argparse: not one of the presets
        main(["compare", "--duration", "60", "--preset", "nope"])
    assert "invalid choice: 'nope'" in capsys.readouterr().err


def test_plan_then_simulate(tmp_path, capsys):
    out = tmp_path / "plan.json"
    code, _, err = _run(capsys, "plan", "--duration", "120", "--soc-final", "0.85", "--out", str(out), "--quiet")
    assert code == 0, err
    code, o, err = _run(capsys, "simulate", "--duration", "120", "--plan", str(out), "--json")
    assert code == 0, err
    assert json.loads(o)["soc_final"] > 0.8
    code, _, err = _run(capsys, "simulate", "--duration", "100", "--plan", str(out))
    assert code == 2 and "plan has 120 steps" in err
    # the plan file names its solver as the strategies do; a file or a --solver with the earlier
    # spelling still works, with a deprecation note
    assert json.loads(out.read_text())["solver"] == "ltdp"
    old = tmp_path / "old.json"
    old.write_text(out.read_text().replace('"solver": "ltdp"', '"solver": "lookup"'))
    with pytest.warns(DeprecationWarning, match="'lookup' is deprecated: use 'ltdp'"):
        assert Plan.load(old).solver == Solver.LTDP
    code, o, err = _run(capsys, "plan", "--duration", "60", "--soc-final", "0.88", "--solver", "standard", "--json")
    assert code == 0 and json.loads(o)["solver"] == "dp" and "--solver standard is deprecated, use --solver dp" in err


def test_tables_command(capsys):
    code, out, err = _run(capsys, "tables", "--json", "--quiet")
    assert code == 0, err
    info = json.loads(out)
    assert info["shape"][2] > 100 and info["size_mb"] > 1


def _bad(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("args, needle", [
    (["--cycle", "/nonexistent.csv"], "cannot read drive file"),
    (["--cycle", "@bad_header"], "missing column 'speed_mps'"),
    (["--cycle", "@nan"], "row 2: speed_mps is not finite"),
    (["--cycle", "@negative"], "row 3: speed_mps is negative"),
    (["--cycle", "@backwards"], "time_s does not increase"),
    (["--cycle", "@gap"], "time must be uniform"),
    (["--start", "5000", "--duration", "2000"], "beyond the drive"),
    (["--soc-initial", "0.99"], "initial SOC 0.99 is outside the usable window"),
    (["--duration", "60", "--soc-initial", "0.5", "--soc-final", "0.9"], "reachable final SOC is ["),
    (["--config", "@config_missing"], "missing field 'body.mass'"),
    (["--config", "@config_range"], "'battery.internal_resistance' = -1 is out of range"),
])
def test_bad_inputs_one_line_error(tmp_path, capsys, args, needle):
    files = {
        "bad_header": "time_s,v\n0,1\n1,1\n",
        "nan": "time_s,speed_mps\n0,1\n1,nan\n2,1\n",
        "negative": "time_s,speed_mps\n0,1\n1,1\n2,-1\n",
        "backwards": "time_s,speed_mps\n0,1\n2,1\n1,1\n",
        "gap": "time_s,speed_mps\n0,1\n1,1\n3,1\n",
    }
    resolved = []
    for a in args:
        if a.startswith("@config"):
            shutil.copytree(CONFIG / "maps", tmp_path / "maps", dirs_exist_ok=True)
            data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
            if a == "@config_missing":
                data["body"].pop("mass")
            else:
                data["battery"]["internal_resistance"] = -1
            p = tmp_path / "vehicle.yaml"
            p.write_text(yaml.safe_dump(data))
            resolved.append(str(p))
        elif a.startswith("@"):
            resolved.append(_bad(tmp_path, a[1:] + ".csv", files[a[1:]]))
        else:
            resolved.append(a)
    code, out, err = _run(capsys, "plan", "--quiet", *resolved)
    assert code == 2
    assert out == ""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ems-dp: error:")
    assert needle in lines[0]


def test_corrupt_cache_is_rebuilt_not_used(tmp_path, capsys):
    from ems_dp.config import load_solver_config, load_vehicle_config
    from ems_dp.solvers.ltdp.table_cache import cache_path, table_key
    _run(capsys, "tables", "--quiet")                       # the default configuration's cache exists
    valid = cache_path(table_key(load_vehicle_config(), load_solver_config()), Path(os.environ["EMS_DP_CACHE_DIR"]))
    cache = tmp_path / "c"
    cache.mkdir()
    target = cache / valid.name
    target.write_bytes(valid.read_bytes()[:5000])          # truncated copy of a valid cache
    code, out, err = _run(capsys, "tables", "--cache-dir", str(cache), "--check")
    assert code == 2 and "corrupt or truncated" in err
    code, out, err = _run(capsys, "tables", "--cache-dir", str(cache))
    assert code == 0 and "rebuilding" in err


def test_console_script_runs():
    exe = Path(sys.executable).parent / "ems-dp"
    r = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("ems-dp")


def test_compare_under_a_prediction(capsys):
    """`compare --prediction`: the strategies in the closed loop under a navigation-grade prediction,
    against the perfect-knowledge optimum; the car drove the trip in every run."""
    code, out, err = _run(capsys, "compare", "--cycle", str(VAIL), "--start", "200", "--duration", "180",
                          "--soc-initial", "0.9", "--soc-final", "0.85", "--prediction", "nav:300",
                          "--strategies", "ltdp,ltdp-plan,aecms", "--json", "--quiet")
    assert code == 0, err
    d = json.loads(out)
    assert d["prediction"]["profile"] == "segment_mean" and d["prediction"]["segment_length"] == 300.0
    assert set(d["runs"]) == {"ltdp", "ltdp-plan", "aecms"} and d["optimum_g"] > 0
    lt = d["runs"]["ltdp"]
    assert lt["replans_failed"] == 0 and not lt["fell_behind"] and lt["unmet_traction_steps"] == 0
    assert lt["soc_final"] == pytest.approx(0.85, abs=0.01)
    assert lt["decision_p99_ms"] > 0       # reported (its speed is benchmarks/bench_replan's, not a test's)
    assert lt["vs_optimum_pct"] < d["runs"]["ltdp-plan"]["vs_optimum_pct"]


@pytest.mark.parametrize("spec, needle", [("psychic:3", "is none of perfect"), ("noise:abc", "needs a number"),
                                          ("flavour=3", "unknown field 'flavour'"),
                                          ("nav:-5", "segment_length")])
def test_compare_rejects_a_bad_prediction(capsys, spec, needle):
    code, out, err = _run(capsys, "compare", "--duration", "60", "--prediction", spec, "--quiet")
    assert code == 2 and out == "" and needle in err, err
