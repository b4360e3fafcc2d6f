# ems_dp developer entry points. `make test` and `make demo` do all set-up themselves.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.setup-done

.PHONY: setup test demo bench clean

setup: $(STAMP)

$(STAMP): requirements.txt pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 10), "Python >= 3.10 required"'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || \
	  { echo "python venv module missing: on Debian run 'apt-get install python3-venv'"; exit 1; }
	$(BIN)/pip install -q --disable-pip-version-check "pip>=23" "setuptools<80" wheel
	$(BIN)/pip install -q --disable-pip-version-check -r requirements.txt
	$(BIN)/pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	@touch $@

test: setup
	$(BIN)/python -m pytest -q

demo: setup
	$(BIN)/ems-dp compare --duration 1903 --soc-initial 0.9 --soc-final 0.3

bench: setup
	$(BIN)/python benchmarks/bench_solvers.py

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache
