# ems_dp developer entry points. `make test` and `make demo` do all set-up themselves.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.setup-done
ROS    := ros2_ws/install/.built
PYSRC  := $(shell find src/ems_dp -name '*.py')

.PHONY: setup test demo bench bag clean

setup: $(STAMP) $(ROS)

$(STAMP): requirements.txt requirements-ros.txt pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 10), "Python >= 3.10 required"'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || \
	  { echo "python venv module missing: on Debian run 'apt-get install python3-venv'"; exit 1; }
	$(BIN)/pip install -q --disable-pip-version-check "pip>=23" "setuptools<80" wheel
	$(BIN)/pip install -q --disable-pip-version-check -r requirements.txt -r requirements-ros.txt
	$(BIN)/pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

# colcon workspace: the interface package and the ament_python package (a copy of src/ems_dp)
$(ROS): $(STAMP) ros2_ws/build.sh $(wildcard msg/*.msg) $(wildcard ros2_ws/src/*/package.xml) \
        ros2_ws/src/ems_dp_msgs/CMakeLists.txt ros2_ws/src/ems_dp/setup.py $(PYSRC) $(wildcard config/*.yaml config/presets/*.yaml launch/*.py)
	ros2_ws/build.sh $(VENV)
	@touch $@

test: setup
	$(BIN)/python -m pytest -q --all

demo: setup
	$(BIN)/ems-dp loop --duration 1903 --soc-initial 0.9 --soc-final 0.3

bench: setup
	$(BIN)/python benchmarks/bench_solvers.py

bag: setup
	$(BIN)/python bags/make_sample_bag.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache ros2_ws/build ros2_ws/install ros2_ws/log
