"""The application layer: one function per job, each returning a typed, documented result.

    setup = Setup.load(preset="paper")
    res = compare(setup, setup.drive(start=200, duration=600), soc_initial=0.9, soc_final=0.3)
    res.ltdp.metrics["fuel_g"], res.speedup, res.to_dict()

Jobs: `build_tables`, `plan_drive`, `simulate_plan`, `compare`, `run_loop`, `replay_bag`, `resimulate_bag`,
`make_report`, `bag_info`, `repair_bag`, `load_manifest` + `run_batch` (many cases on Dask),
`make_batch_report` and `run_prediction_case` (strategies in the closed loop under a prediction
error). They use the core (model, tables, solvers, forward simulation, metrics, recordings) and print
nothing; `ems-dp` (cli.py) parses arguments, calls one job and prints its
result. Bad input raises EmsDpError with a message naming what was wrong.
"""
from ems_dp.app.batch import BatchResult, Manifest, load_manifest, run_batch
from ems_dp.app.batch_report import BatchReportResult, make_batch_report
from ems_dp.app.build_tables import TablesResult, build_tables
from ems_dp.app.compare import CompareResult, SolverRun, compare
from ems_dp.app.loop import LoopResult, run_loop
from ems_dp.app.make_report import ReportResult, make_report
from ems_dp.app.plan_drive import PlanResult, SimulationResult, plan_drive, simulate_plan
from ems_dp.app.prediction_study import StudyCase, StudyRun, parse_prediction, run_prediction_case
from ems_dp.app.recorded import (
                                 BagResult,
                                 ReplayResult,
                                 ResimulationResult,
                                 bag_info,
                                 repair_bag,
                                 replay_bag,
                                 resimulate_bag,
)
from ems_dp.app.setup import Setup

__all__ = ["Setup", "TablesResult", "build_tables", "PlanResult", "plan_drive", "SimulationResult", "simulate_plan",
           "SolverRun", "CompareResult", "compare", "LoopResult", "run_loop", "ReplayResult", "replay_bag",
           "ResimulationResult", "resimulate_bag", "ReportResult", "make_report", "BagResult", "bag_info",
           "repair_bag", "Manifest", "load_manifest", "BatchResult", "run_batch", "BatchReportResult",
           "make_batch_report", "StudyCase", "StudyRun", "parse_prediction", "run_prediction_case"]
