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

.PHONY: run test test-slow install install-test lint bench clean lerobot-check train-check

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

# `make test` is the quick suite (under 15 minutes on a 2-core 2 GHz VM); the tests marked slow
# (headless runs, walks, the browser, video) run in `make test-slow`; CI (.ci/run) runs both.
test: install-test
	$(BIN)/python -m pytest -m "not slow" $(PYTEST_ARGS)

test-slow: install-test
	$(BIN)/python -m pytest -m slow $(PYTEST_ARGS)

# ruff over everything, then mypy over the packages in pyproject's [tool.mypy] `files`.
lint: install-test
	$(BIN)/ruff check controller sim policies server console recordings tests
	$(BIN)/mypy

bench: install
	$(BIN)/extremcontrol bench mapping --json -

# LeRobot's own code on the project's exports (tests/lerobot_check/): a venv of its own, because
# LeRobot 0.6.1 needs Python >= 3.12 and torch < 2.12 while the project runs on 3.11 with torch
# 2.13. The install (~5.4 GB: LeRobot brings a CUDA torch from PyPI) is redone only when the
# pinned requirement changes; a missing Python >= 3.12 is a one-line error (LEROBOT_PYTHON=...
# picks one by hand).
LEROBOT_VENV := .venv-lerobot
LEROBOT_REQ := tests/lerobot_check/requirements.txt

$(LEROBOT_VENV)/.installed: $(LEROBOT_REQ)
	@py=$$(bash tests/lerobot_check/find_python.sh) || { echo "make lerobot-check: cannot create $(LEROBOT_VENV)" >&2; exit 1; }; \
	if [ ! -x $(LEROBOT_VENV)/bin/python ]; then echo "creating $(LEROBOT_VENV) with $$py"; $$py -m venv $(LEROBOT_VENV); fi
	$(LEROBOT_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LEROBOT_VENV)/bin/python -m pip install --quiet -r $(LEROBOT_REQ)
	touch $@

lerobot-check: install-test $(LEROBOT_VENV)/.installed
	$(BIN)/python tests/lerobot_check/run_check.py --lerobot-python $(LEROBOT_VENV)/bin/python

# The learned policy's training pipeline end to end, the CI variant (docs/training.md): DAgger
# from the loco-ik expert continuing the shipped student for under 3 minutes, then a 10 s run of
# it in the loop that must stay up. Exits 1 when it falls.
train-check: install-test
	$(BIN)/extremcontrol train student --quick

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
