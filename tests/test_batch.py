"""`ems-dp batch`: the manifest's checks and cases, identical rows in this process, on a LocalCluster and on
a real multi-process Dask cluster, failures recorded, resume after SIGKILL, and the batch report."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import CYCLES

from ems_dp.app.batch import (
    STATUS_FAILED,
    STATUS_OK,
    ManifestError,
    finished_ids,
    load_manifest,
    read_rows,
    run_batch,
    vs_dp_pct,
)
from ems_dp.app.batch_report import make_batch_report

TIMING = {"solve_s", "solve_s_per_step", "case_s", "worker"}    # the only columns that may differ by run
EMS_DP = str(Path(sys.executable).with_name("ems-dp"))
DASK = str(Path(sys.executable).with_name("dask"))


def write_manifest(tmp_path, **over) -> Path:
    m = {"drives": [{"path": str(CYCLES / "udds.csv"), "window_s": 300}, str(CYCLES / "hwfet.csv")],
         "soc_pairs": [[0.6, 0.55]],
         "variants": [{"name": "4kWh"}, {"name": "8kWh", "overrides": {"battery": {"capacity_kwh": 8.0}}}],
         "strategies": ["ltdp", "cdcs"]}
    m.update(over)
    p = tmp_path / "manifest.yaml"
    p.write_text(yaml.safe_dump(m))
    return p


def same_rows(a, b):
    assert [r["case_id"] for r in a] == [r["case_id"] for r in b]
    for x, y in zip(a, b):
        assert {k: v for k, v in x.items() if k not in TIMING} == {k: v for k, v in y.items() if k not in TIMING}


@pytest.mark.parametrize("edit, needle", [
    (lambda m: m.update(colour="red"), "unknown field 'manifest.colour'"),
    (lambda m: m.pop("drives"), "missing field 'drives'"),
    (lambda m: m.update(strategies=["ltdp", "mpc"]), "'strategies[1]' = 'mpc' is unknown"),
    (lambda m: m.update(soc_pairs=[[0.6, 0.05]]), "'soc_pairs[0]' for variant '4kWh': final SOC target 0.05 is "
                                                  "outside the usable window"),
    (lambda m: m.update(soc_pairs=[[0.6]]), "'soc_pairs[0]' must be [initial, final]"),
    (lambda m: m["drives"][0].update(window_s=-5), "'drives[0].window_s' must be a number"),
    (lambda m: m["drives"][0].update(path="nowhere/*.csv"), "'drives[0].path' = 'nowhere/*.csv' matches no file"),
    (lambda m: m["drives"][0].update(stride=60), "unknown field 'drives[0].stride'"),
    (lambda m: m["variants"][1]["overrides"]["battery"].update(capacity=8), "unknown field 'battery.capacity'"),
    (lambda m: m["variants"][1]["overrides"]["battery"].update(capacity_kwh=-1),
     "'battery.capacity_kwh' = -1 is out of range"),
    (lambda m: m["variants"][1].update(name="4kWh"), "'variants[1].name' must be a unique"),
])
def test_manifest_errors_name_the_field(tmp_path, edit, needle):
    m = yaml.safe_load(write_manifest(tmp_path).read_text())
    edit(m)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(m))
    with pytest.raises(ManifestError) as exc:
        load_manifest(p)
    assert needle in str(exc.value) and str(p) in str(exc.value)


def test_manifest_cases(tmp_path):
    m = load_manifest(write_manifest(tmp_path))
    # UDDS 1369 s in 300 s windows: 0, 300, 600, 900 (1200 + 169 s is shorter than a window); HWFET whole
    windows = sorted({(c.drive, c.window_start, c.window) for c in m.cases})
    assert windows == [("hwfet", 0.0, 765.0)] + [("udds", s, 300.0) for s in (0.0, 300.0, 600.0, 900.0)]
    assert len(m.cases) == 5 * 1 * 2 * 2 and len({c.case_id for c in m.cases}) == len(m.cases)
    assert load_manifest(write_manifest(tmp_path)).cases == m.cases          # ids are stable
    # a changed variant changes its cases' ids only; a relative path and a glob name the same files
    over = [{"name": "4kWh"}, {"name": "8kWh", "overrides": {"battery": {"capacity_kwh": 9.0}}}]
    m2 = load_manifest(write_manifest(tmp_path, variants=over))
    same = {c.case_id for c in m.cases} & {c.case_id for c in m2.cases}
    assert same == {c.case_id for c in m.cases if c.variant == "4kWh"}
    (tmp_path / "d").mkdir()
    for name in ("udds.csv", "hwfet.csv"):
        (tmp_path / "d" / name).write_bytes((CYCLES / name).read_bytes())
    m3 = load_manifest(write_manifest(tmp_path, drives=[{"path": "d/udds*", "window_s": 300}, "d/hwfet.csv"]))
    assert {c.case_id for c in m3.cases} == {c.case_id for c in m.cases}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small batch in this process (--scheduler none), with a standard DP case and a failing one."""
    d = tmp_path_factory.mktemp("batch")
    p = write_manifest(d, strategies=["ltdp", "cdcs"])
    ref = run_batch(load_manifest(p), d / "none", scheduler="none")
    return p, d, ref, read_rows(d / "none")


def test_rows_and_summary(reference):
    p, d, ref, rows = reference
    assert ref.total == ref.ran == len(rows) == 20 and ref.skipped == 0 and ref.failed == 0
    assert all(r["status"] == STATUS_OK and r["fuel_g"] >= 0 and r["distance_km"] > 0 for r in rows)
    assert all(r["gear_shifts"] >= 0 and r["engine_starts"] >= 0 for r in rows)      # drivability, every row
    assert sum(r["gear_shifts"] > 0 for r in rows) >= 4
    assert sum(r["fuel_g"] > 0 for r in rows) >= 4       # some windows need the engine
    assert all(abs(r["soc_final"] - 0.55) < 0.05 for r in rows)
    assert ref.summary["ltdp"]["ok"] == ref.summary["cdcs"]["ok"] == 10
    # the results file holds the same rows
    import pyarrow.parquet as pq
    assert sorted(pq.read_table(ref.results).to_pylist(), key=lambda r: r["case_id"]) == rows


def test_rows_equal_the_compare_job_run_here(reference, tmp_path):
    """Every row holds what `compare` gives for its drive window, SOCs, vehicle and strategy, run here
    without the batch (the 8 kWh variant from a copy of the vehicle file with that capacity)."""
    import shutil

    from conftest import CONFIG

    from ems_dp.app import Setup, compare
    _p, _d, _ref, rows = reference
    shutil.copytree(CONFIG / "maps", tmp_path / "maps")
    data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
    data["battery"]["capacity_kwh"] = 8.0
    (tmp_path / "vehicle.yaml").write_text(yaml.safe_dump(data))
    setups = {"4kWh": Setup.load(), "8kWh": Setup.load(vehicle_config=tmp_path / "vehicle.yaml")}
    assert setups["8kWh"].params.e_cap == pytest.approx(2 * setups["4kWh"].params.e_cap)
    for r in rows:
        setup = setups[r["variant"]]
        drive = setup.drive(r["drive_file"], r["window_start_s"], r["window_s"])
        d = compare(setup, drive, r["soc_initial"], r["soc_final_target"],
                    strategies=(r["strategy"],)).runs[r["strategy"]].strategy_dict()
        assert (r["fuel_g"], r["soc_final"], r["distance_km"]) == (d["fuel_g"], d["soc_final"],
                                                                  pytest.approx(drive.distance / 1e3)), r


@pytest.mark.cluster
def test_local_cluster_gives_the_same_rows(reference):
    p, d, ref, rows = reference
    res = run_batch(load_manifest(p), d / "local", scheduler="local", workers=2)
    assert res.workers == 2 and res.ran == 20 and res.failed == 0
    got = read_rows(d / "local")
    same_rows(rows, got)
    assert len({r["worker"] for r in got}) == 2          # both workers ran cases


@pytest.mark.cluster
def test_real_dask_cluster_by_address(reference, tmp_path):
    """A `dask scheduler` and two `dask worker` processes on localhost, given by address."""
    p, d, ref, rows = reference
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        end = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < end:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([DASK, "worker", "--scheduler-file", str(sched_file), "--nthreads", "1",
                                           "--no-dashboard", "--no-nanny"], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        res = run_batch(load_manifest(p), tmp_path / "out", scheduler=address)
        assert res.workers == 2 and res.ran == 20 and res.failed == 0
        got = read_rows(tmp_path / "out")
        same_rows(rows, got)
        assert len({r["worker"] for r in got}) == 2
    finally:
        for pr in reversed(procs):
            pr.terminate()
        for pr in procs:
            try:
                pr.wait(20)
            except subprocess.TimeoutExpired:
                pr.kill()


def test_failing_case_is_recorded_and_the_batch_goes_on(tmp_path):
    # 300 s of UDDS cannot charge 4 kWh from 0.3 to 0.95: LT-DP refuses the unreachable target
    p = write_manifest(tmp_path, drives=[{"path": str(CYCLES / "udds.csv"), "window_s": 300}],
                       soc_pairs=[[0.3, 0.95], [0.6, 0.55]], variants=[{"name": "4kWh"}], strategies=["ltdp"])
    res = run_batch(load_manifest(p), tmp_path / "out", scheduler="none")
    rows = read_rows(tmp_path / "out")
    bad = [r for r in rows if r["status"] == STATUS_FAILED]
    assert res.ran == 8 and res.failed == len(bad) == 4
    assert all(r["soc_final_target"] == 0.95 and "unreachable" in r["error"] for r in bad)
    assert all(r["status"] == STATUS_OK for r in rows if r["soc_final_target"] == 0.55)


@pytest.mark.long
def test_resume_after_sigkill(tmp_path):
    """SIGKILL the batch midway; the rerun runs only the rest, and every case is there exactly once."""
    p = write_manifest(tmp_path, drives=[{"path": str(CYCLES / "wltc_class3b.csv"), "window_s": 60}],
                       variants=[{"name": "4kWh"}], strategies=["ltdp", "cdcs", "aecms"])
    total = len(load_manifest(p).cases)
    out = tmp_path / "out"
    proc = subprocess.Popen([EMS_DP, "batch", str(p), "--out", str(out), "--scheduler", "none", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    end = time.monotonic() + 120
    while len(finished_ids(out)) < 10 and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    before = finished_ids(out)
    assert 10 <= len(before) < total, (len(before), total)
    assert not (out / "results.parquet").exists()
    r = subprocess.run([EMS_DP, "batch", str(p), "--out", str(out), "--scheduler", "none", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["skipped"] == len(before) and res["ran"] == total - len(before) and res["total"] == total
    rows = read_rows(out)
    ids = [r["case_id"] for r in rows]
    assert len(ids) == len(set(ids)) == total and set(ids) == {c.case_id for c in load_manifest(p).cases}
    assert not list((out / "cases").glob(".*"))      # no temporary file left behind


@pytest.mark.long
def test_batch_report(tmp_path):
    p = write_manifest(tmp_path, drives=[{"path": str(CYCLES / "hwfet.csv"), "window_s": 120}],
                       soc_pairs=[[0.6, 0.58]], strategies=["dp", "ltdp", "cdcs"])
    run_batch(load_manifest(p), tmp_path / "out", scheduler="none")
    rows = read_rows(tmp_path / "out")
    rep = make_batch_report(tmp_path / "out")
    assert rep.index.is_file() and set(rep.figures) == {"fuel_by_strategy", "fuel_vs_battery", "ltdp_vs_dp_worst"}
    for f in rep.figures.values():
        assert Path(f["path"]).stat().st_size > 10_000
    rel = vs_dp_pct(rows)
    lt = sorted((rel[r["case_id"]] for r in rows if r["strategy"] == "ltdp"), key=abs, reverse=True)
    assert rep.figures["ltdp_vs_dp_worst"]["vs_dp_pct"] == lt[:10]
    assert all(-0.05 < x < 1.0 for x in lt)       # near the optimum (2 min windows: up to +0.7 %, 0.2 g)
    fb = rep.figures["fuel_vs_battery"]["mean_g_per_km"]
    assert set(fb) == {"dp", "ltdp", "cdcs"} and set(fb["dp"]) == {"4", "8"}
    dp4 = [r["fuel_g_shortfall_charged"] / r["distance_km"] for r in rows
           if r["strategy"] == "dp" and r["battery_kwh"] == 4]
    assert fb["dp"]["4"] == pytest.approx(sum(dp4) / len(dp4))
    r = subprocess.run([EMS_DP, "report", "--batch", str(tmp_path / "out"), "--json"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and json.loads(r.stdout)["index"].endswith("index.html")


def test_cli_refuses_a_bad_scheduler(tmp_path):
    p = write_manifest(tmp_path)
    r = subprocess.run([EMS_DP, "batch", str(p), "--out", str(tmp_path / "o"), "--scheduler", "udp://x"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "scheduler must be one of local, none" in r.stderr


def test_one_batch_per_output_directory(tmp_path):
    from ems_dp.app.batch import _lock
    from ems_dp.errors import EmsDpError
    p = write_manifest(tmp_path)
    out = tmp_path / "o"
    (out / "cases").mkdir(parents=True)
    held = _lock(out)
    try:
        with pytest.raises(EmsDpError, match="another batch is writing to this directory"):
            run_batch(load_manifest(p), out, scheduler="none")
    finally:
        held.close()
