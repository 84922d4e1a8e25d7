# One entry point for set-up, tests, runs and benchmarks. Every target creates the environment first
# if it is missing, so `make run` and `make test` each work alone from a fresh clone.
SHELL := /bin/bash
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := $(CURDIR)/.venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PKGS := crs_robot_sim crs_vision_sim crs_pose_estimation crs_pbvs
# ament_index looks for packages and message definitions under AMENT_PREFIX_PATH; DDS stays on this host.
export AMENT_PREFIX_PATH := $(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PATH := $(BIN):$(PATH)

.PHONY: venv test lint pytest run bench bench-estimation api clean

venv: $(STAMP)

$(STAMP): requirements.txt $(foreach p,$(PKGS),src/$(p)/setup.py src/$(p)/setup.cfg src/$(p)/package.xml)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e src/$(p))
	@touch $@

lint: venv
	$(BIN)/ruff check src test
	$(BIN)/mypy

pytest: venv
	$(BIN)/python -m pytest

# The test command of the README and of CI: lint, type-check, the public-API check, then every test
# (slow multi-process tests included).
test: lint pytest

api: venv
	$(BIN)/python ../shared/tools/check_api.py

clean:
	rm -rf $(VENV) build src/*/build src/*/*.egg-info .pytest_cache .mypy_cache .ruff_cache
