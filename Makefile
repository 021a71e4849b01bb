# The two commands the README promises: `make run` and `make test`. Both create or refresh .venv.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip

# Machines without internet use the local copy of the G1 model files beside the project.
SHARED_MENAGERIE := $(abspath ../shared/menagerie)
ifneq ($(wildcard $(SHARED_MENAGERIE)/unitree_g1),)
export MENAGERIE_ROOT ?= $(SHARED_MENAGERIE)
endif
# Offscreen rendering (video export, screenshots) without a display.
export MUJOCO_GL ?= egl

RUN_ARGS ?=

.PHONY: run test install install-test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

# Reinstall only when the install inputs change, so repeated runs start fast.
# holosoma-inference ships the G1 locomotion networks that `loco-ik` runs; only its model files
# and metadata are used, so it goes in without its own dependencies (wandb, pinocchio, zmq, evdev,
# ROS helpers...: heavy, and none of them is used here).
$(VENV)/.installed: $(BIN)/python pyproject.toml constraints.txt
	$(PIP) install --quiet -c constraints.txt -e .
	$(PIP) install --quiet --no-deps holosoma-inference==0.1.3
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP) install --quiet -c constraints.txt -e '.[test]'
	touch $@

install: $(VENV)/.installed
install-test: $(VENV)/.installed-test

# The server with the web console and the synthetic operator; `extremcontrol stand` still runs
# the headless standing job.
run: install
	@echo "Starting the ExtremControl server: open http://127.0.0.1:8080 (the console; Ctrl-C stops)"
	$(BIN)/extremcontrol serve $(RUN_ARGS)

test: install-test
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# ruff over everything, then mypy over the packages in pyproject's [tool.mypy] `files`.
lint: install-test
	$(BIN)/ruff check controller sim policies server console recordings tests
	$(BIN)/mypy

bench: install
	$(BIN)/extremcontrol bench mapping --json -

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
