# Two commands set everything up on a fresh machine:
#   make run   - create .venv, install, run the paper experiment (Tables 2 and 3, plots under runs/)
#   make test  - same set-up, then the whole test suite
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PKGS := pmlsm_msgs_py pmlsm_sim pmlsm_axis pmlsm_identification pmlsm_coordinator
SETUPS := $(foreach p,$(PKGS),src/$(p)/setup.py src/$(p)/setup.cfg src/$(p)/package.xml)
# Every process that may start ROS nodes stays on loopback and keeps its logs out of $HOME.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_LOG_DIR := $(CURDIR)/runs/ros_log
export ROS_HOME := $(CURDIR)/runs/ros_home
export MPLBACKEND := Agg

.PHONY: run test lint bench venv clean

venv: $(STAMP)

$(STAMP): requirements.txt requirements-test.txt $(SETUPS) tools/install_ament_index.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.txt -r requirements-test.txt
	$(PY) -m pip install -q --no-deps $(foreach p,$(PKGS),-e src/$(p))
	$(PY) tools/install_ament_index.py --prefix $(VENV) $(PKGS)
	$(PY) -m pmlsm_sim.commands.precompile
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/pmlsm paper --out runs/paper

# The lint gate (ruff.toml) runs first: the tree must pass it before the tests run.
lint: $(STAMP)
	$(VENV)/bin/ruff check src tests tools
	$(PY) tools/contract_lint.py src
	$(PY) tools/structure_lint.py src
	$(PY) -m mypy

test: lint
	$(PY) -m pytest -q tests

bench: $(STAMP)
	$(PY) tools/benchmark.py

clean:
	rm -rf $(VENV) runs
