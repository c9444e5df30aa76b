# Two commands do all the set-up on a fresh machine:
#   make demo   build .venv, install, run the simulated comparison (all scenarios x controllers)
#   make test   build .venv if needed, run the whole test suite
# `make venv` builds the environment alone.

PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEMO_OUT ?= out/demo-$(shell date +%Y%m%d-%H%M%S)

# DDS stays on this machine, on a domain of its own (tests pick their own domain ids).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 57
export MPLBACKEND := Agg

.PHONY: venv demo test test-fast lint bench clean

venv: $(STAMP)

# A sourced system ROS 2 (rclpy importable) is used through --system-site-packages;
# otherwise the Jazzy wheels come from requirements-ros.txt.
# (a new package directory: its __init__.py is newer than the stamp, and the editable install learns of it)
$(STAMP): requirements.txt requirements-ros.txt requirements-dev.txt setup.py package.xml $(wildcard */__init__.py)
	@if $(PYTHON) -c "import rclpy" >/dev/null 2>&1; then \
		echo "rclpy found: using the system ROS 2"; \
		$(PYTHON) -m venv --system-site-packages $(VENV); \
		$(PY) -m pip install -q --upgrade pip; \
	else \
		$(PYTHON) -m venv $(VENV); \
		$(PY) -m pip install -q --upgrade pip; \
		$(PY) -m pip install -q -r requirements-ros.txt; \
	fi
	$(PY) -m pip install -q -r requirements.txt -r requirements-dev.txt
	$(PY) -m pip install -q --no-deps -e .
	@touch $(STAMP)

# Table 1 as printed, then the shipped tuned sets (config/controller_tuned.yaml, tuned on the rig
# family) on the nominal plant and on the same rig simulated by MuJoCo (config/rig_mujoco.yaml:
# not model.py's equations); then, on plant variants no tuner saw (family seed 1), the tuned set
# against the set tuned on the package plant's own family (controller_nominal.yaml) and the
# retuned set: around the package plant, and over the stated rig ranges.
HELD_OUT := --scenarios experiment --duration 20 --variants 16 --family-seed 1 --format markdown
HELD_OUT_RIG := --family rig --hold 2 --statistic cvar --variants 24 --family-seed 1 --format markdown
demo: $(STAMP)
	$(VENV)/bin/cdam-sim --out $(DEMO_OUT)
	$(VENV)/bin/cdam-sim --params controller_tuned.yaml --out $(DEMO_OUT)/tuned
	@echo "the same gains on the MuJoCo rig:"
	$(VENV)/bin/cdam-sim --params controller_tuned.yaml --engine mujoco --no-bags --out $(DEMO_OUT)/mujoco
	@for f in controller_tuned.yaml controller_nominal.yaml controller_retuned.yaml; do \
		echo "held-out plant variants about the package plant, $$f:"; \
		$(VENV)/bin/cdam-tune --evaluate $$f $(HELD_OUT) || exit 1; done
	@for f in controller_tuned.yaml controller_nominal.yaml; do \
		echo "held-out plant variants over the rig ranges, $$f:"; \
		$(VENV)/bin/cdam-tune --evaluate $$f $(HELD_OUT_RIG) || exit 1; done

test: $(STAMP)
	$(PY) -m pytest -q

# The pure tests (no DDS, no servers, no subprocesses): seconds.
test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not ros and not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/python -m mypy

bench: $(STAMP)
	$(PY) bench/bench_controllers.py

clean:
	rm -rf build install log out .pytest_cache
