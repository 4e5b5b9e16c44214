# Two commands for users: `make demo` and `make test`. Everything installs into .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SWEEP_STAMP := $(VENV)/.installed-sweep
# The ROS wheels do not set AMENT_PREFIX_PATH; ament_index lookups need the venv prefix.
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
LINT_PATHS := $(wildcard macn_nav sim_bridge test bench) setup.py

.PHONY: setup test lint unit demo clean

setup: $(STAMP)

# Re-runs only when requirements.txt or setup.py change.
$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --disable-pip-version-check -q -r requirements.txt
	$(BIN)/pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	$(BIN)/python -c 'from macn_nav.model.step_kernels import compile_kernels; compile_kernels()'
	touch $(STAMP)

# Ray, for macn_sweep: installed by `make test` (its tests need it), not by `make demo`.
$(SWEEP_STAMP): requirements-sweep.txt $(STAMP)
	$(BIN)/pip install --disable-pip-version-check -q -r requirements-sweep.txt
	touch $(SWEEP_STAMP)

lint: $(STAMP)
	$(BIN)/ament_flake8 $(LINT_PATHS)
	$(BIN)/ament_pep257 $(LINT_PATHS)

# Two workers, one test module at a time each (a module's tests in order, its module fixtures
# built once); every test process leases its own ROS domain (test/conftest.py).
test: lint $(SWEEP_STAMP)
	$(BIN)/python -m pytest test -n 2 --dist loadfile

# The ROS-free core alone (no DDS, no node processes), on every core: the loop while editing.
unit: $(SWEEP_STAMP)
	$(BIN)/python -m pytest test -m 'not ros' -n auto

# The simulated robot driven by the shipped circuit weights, recorded to an MCAP bag.
demo: $(STAMP)
	rm -rf runs/demo runs/demo_logs
	$(BIN)/macn_bringup --world circuit --episodes 5 --record runs/demo

clean:
	rm -rf $(VENV) build install log .pytest_cache
