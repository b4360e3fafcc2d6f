"""ament_python package of ems_dp. `ems_dp/` links to the repository's src/ems_dp (one copy of the code)."""
import os
from glob import glob

from setuptools import find_packages, setup

here = os.path.dirname(os.path.abspath(__file__))
repo = os.path.normpath(os.path.join(here, "..", "..", ".."))


def files(pattern):
    return [os.path.relpath(p, here) for p in sorted(glob(os.path.join(repo, pattern)))]


setup(
    name="ems_dp",
    version="0.1.0",
    packages=find_packages(include=["ems_dp", "ems_dp.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/ems_dp"]),
        ("share/ems_dp", ["package.xml"]),
        ("share/ems_dp/config", files("config/*.yaml")),
        ("share/ems_dp/config/maps", files("config/maps/*")),
        ("share/ems_dp/config/presets", files("config/presets/*.yaml")),
        ("share/ems_dp/config/vehicles/phev_1900_6spd", files("config/vehicles/phev_1900_6spd/*")),
        ("share/ems_dp/launch", files("launch/*.launch.py")),
        ("share/ems_dp/data/cycles", files("data/cycles/*.csv")),
        ("share/ems_dp/data", files("data/PROVENANCE.md")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="ems_dp developers",
    description="LT-DP energy management nodes for plug-in hybrids",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "planner = ems_dp.ros.planner_node:main",
            "powertrain_sim = ems_dp.ros.powertrain_sim_node:main",
            "route_provider = ems_dp.ros.route_provider_node:main",
            "recorder = ems_dp.ros.recorder_node:main",
            "ems-dp = ems_dp.cli:main",
        ],
    },
)
