"""Every numeric field of vehicle.yaml and solver.yaml at the edges of its declared range (and its middle),
one at a time, through the tables, both solvers, the plan check and a short closed loop: each value must
either work or be refused where it is loaded, with the field named. Anything else (an exception that is not
a refusal, a plan with a violation, NaN) is a finding.

Usage: python benchmarks/config_sweep.py [section.field ...]    (all fields by default; ~10 min)
Prints one line per value and, at the end, the findings; exit status 1 if there are any.
"""
import math
import sys
import tempfile
import traceback
from pathlib import Path

import numpy as np
import yaml

from ems_dp.config import SOLVER_SCHEMA, VEHICLE_SCHEMA, default_config_dir, load_solver_config, load_vehicle_config
from ems_dp.errors import EmsDpError, InfeasibleError
from ems_dp.runtime.closed_loop import run_inprocess
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.tables import build_tables
from ems_dp.solvers.plan_check import check_plan
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.params import build_params
from ems_dp.vehicle.route import load_drive

ROOT = Path(__file__).resolve().parents[1]
DRIVE = load_drive(ROOT / "data" / "cycles" / "vail_to_golden_i70.csv").segment(0.0, 120.0)
# a small table grid, so that a value costs a second, not five
SMALL = {"power_min": -60000.0, "power_max": 60000.0, "power_step": 5000.0, "speed_max_kmh": 160.0,
         "speed_step_kmh": 5.0}


SCHEMAS = {"vehicle": VEHICLE_SCHEMA, "solver": SOLVER_SCHEMA}


def fields(schema, prefix=""):
    for name, spec in schema.items():
        if isinstance(spec, dict):
            yield from fields(spec, f"{prefix}{name}.")
        elif spec[0] == "float":
            yield f"{prefix}{name}", spec[1], spec[2]


def set_field(data, path, value):
    d = data
    *head, last = path.split(".")
    for h in head:
        d = d[h]
    d[last] = value


def run_one(kind, path, value, tmp):
    """'ok', 'refused: ...' or 'FINDING: ...' for one value of one field."""
    vdata = yaml.safe_load((default_config_dir() / "vehicle.yaml").read_text())
    sdata = yaml.safe_load((default_config_dir() / "solver.yaml").read_text())
    sdata["tables"].update(SMALL)
    sdata["dp"]["energy_step"] = 2000.0
    set_field(vdata if kind == "vehicle" else sdata, path, value)
    if path == "battery.temperature":       # (read by the battery table only)
        vdata["battery"]["model"] = "table"
    vfile, sfile = tmp / "vehicle.yaml", tmp / "solver.yaml"
    for section, key in (("engine", "map"), ("motor", "map"), ("transmission", "loss_table"),
                         ("inverter", "loss_table"), ("battery", "cell_table")):
        vdata[section][key] = str(default_config_dir() / vdata[section][key])
    vfile.write_text(yaml.safe_dump(vdata))
    sfile.write_text(yaml.safe_dump(sdata))
    try:
        vehicle, solver = load_vehicle_config(vfile), load_solver_config(sfile)
        params = build_params(vehicle)
    except EmsDpError as exc:
        return f"refused at load: {exc}"
    except Exception:  # noqa: BLE001 - a finding
        return "FINDING at load: " + traceback.format_exc().strip().splitlines()[-1]
    try:
        tables = build_tables(params, solver)
        lookup = LookupDP.from_config(tables, params, solver)
        dem = drive_demand(DRIVE, params)
        lo, hi = params.e_min / params.e_cap, params.e_max / params.e_cap
        s0, s1 = lo + 0.3 * (hi - lo), lo + 0.3 * (hi - lo) + 0.005    # a target above the start: the engine
                                                                          # runs and charges
        plan = lookup.solve(dem, s0, s1, on_unreachable="nearest")
        c = check_plan(params, dem, plan)
        if c.n_violations:
            return f"FINDING: LT-DP plan violates limits: {c.describe_violations()}"
        if not np.isfinite(plan.fuel).all() or not np.isfinite(plan.soc).all():
            return "FINDING: LT-DP plan has NaN"
        try:    # (the reference has no best effort: a drive the car cannot do is refused, by step)
            dp = StandardDP.from_config(params, solver).solve(dem, s0, s1)
            dp_fuel = f"{np.sum(dp.fuel) * 1e3:.1f} g"
        except InfeasibleError as exc:
            dp_fuel = f"refused ({exc})"
        else:
            if not math.isfinite(float(np.sum(dp.fuel))):
                return "FINDING: standard DP fuel is not finite"
        loop = run_inprocess(lookup, DRIVE.segment(0.0, 60.0), s0)
        if not math.isfinite(loop.fuel_g):
            return "FINDING: loop fuel is not finite"
        return (f"ok (LT-DP {np.sum(plan.fuel) * 1e3:.1f} g, DP {dp_fuel}, status "
                f"{plan.status}, loop unmet {loop.unmet_traction_steps})")
    except EmsDpError as exc:
        # LT-DP plans best effort: it refuses only a drive the car cannot move on at all; the planner
        # refuses a route of another time step than its tables', naming it
        return f"refused in use: {type(exc).__name__}: {exc}"
    except Exception:  # noqa: BLE001 - a finding
        return "FINDING: " + traceback.format_exc().strip().splitlines()[-1]


def main(only):
    findings = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for kind, schema in (("vehicle", VEHICLE_SCHEMA), ("solver", SOLVER_SCHEMA)):
            for path, lo, hi in fields(schema):
                if only and path not in only:
                    continue
                for value in sorted({lo, hi, 0.5 * (lo + hi)}):
                    out = run_one(kind, path, value, tmp)
                    print(f"{kind}.yaml {path} = {value:g}: {out}", flush=True)
                    if out.startswith("FINDING"):
                        findings.append(f"{kind}.yaml {path} = {value:g}: {out}")
    print(f"\n{len(findings)} findings")
    for f in findings:
        print("  " + f)
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
