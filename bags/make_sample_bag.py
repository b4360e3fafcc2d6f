"""Regenerate the shipped sample bag: the closed loop on the first 1903 s of the Vail-Golden drive.

Usage: python bags/make_sample_bag.py   (or `make bag`). Writes bags/vail_to_golden_1903s/ (~0.7 MB).
"""
import shutil
import subprocess
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
out = here / "vail_to_golden_1903s"
logs = Path("/tmp") / "ems_dp_sample_bag_logs"
shutil.rmtree(out, ignore_errors=True)
shutil.rmtree(logs, ignore_errors=True)
exe = Path(sys.executable).parent / "ems-dp"
sys.exit(subprocess.call([str(exe), "loop", "--duration", "1903", "--soc-initial", "0.9", "--soc-final", "0.3",
                          "--bag", str(out), "--log-dir", str(logs)]))
