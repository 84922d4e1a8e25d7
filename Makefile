# One entry point for set-up, tests, runs and benchmarks. Every target creates the environment first
# if it is missing, so `make run` and `make test` each work alone from a fresh clone.
SHELL := /bin/bash
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := $(CURDIR)/.venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PKGS := crs_common crs_robot_sim crs_vision_sim crs_pose_estimation crs_pbvs
# ament_index looks for packages and message definitions under AMENT_PREFIX_PATH; DDS stays on this host.
export AMENT_PREFIX_PATH := $(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PATH := $(BIN):$(PATH)

.PHONY: venv test test-all lint pytest pytest-all bench-cores bench-graph stress soak run figures figures-servo reference-bag bench bench-estimation bench-servo bench-executor bench-recorder bench-sweep bench-bridge bench-latency fault-matrix api clean

venv: $(STAMP)

# Editable installs in compat mode (a path in a .pth file): the default mode's import hooks cost every
# Python start-up ~1 s on a loaded machine, a window in which a Ctrl-C is Python's own KeyboardInterrupt.
# The executables' console scripts are then rewritten (python -S, signal handlers before `site`; see
# crs_common/ros/entry_points.py), which closes the rest of that window.
$(STAMP): requirements.txt $(foreach p,$(PKGS),src/$(p)/setup.py src/$(p)/setup.cfg src/$(p)/package.xml)
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.txt
	$(BIN)/python -m pip install --quiet --no-deps --config-settings editable_mode=compat $(foreach p,$(PKGS),-e src/$(p))
	$(BIN)/python -m crs_common.ros.entry_points $(BIN)
	@touch $@

lint: venv
	$(BIN)/ruff check src test scripts conftest.py
	$(BIN)/mypy

pytest: venv
	$(BIN)/python -m pytest -m "not slow" --durations=15

pytest-all: venv
	$(BIN)/python -m pytest --durations=25

# The test command of the README: lint, type-check, then every test not marked slow (under 5 minutes on
# two cores from a warm .venv; the slowest are printed). CI runs `make test-all`: the slow multi-process
# and long closed-loop tests as well.
test: lint pytest

test-all: lint pytest-all

# Shutdown stress test, long form: 4 copies x 100 cycles of the eight executables (each copy on a DDS domain of
# its own) stopped by SIGINT/SIGTERM at random moments beside two busy processes (3200 stops; `make test-all`
# runs 10 cycles: 320 stops, or what an 8-minute budget allows). STRESS_SEED picks the signals and moments.
STRESS_CYCLES ?= 100
STRESS_COPIES ?= 4
STRESS_SEED ?= 0
stress: venv
	CRS_STRESS_CYCLES=$(STRESS_CYCLES) CRS_STRESS_COPIES=$(STRESS_COPIES) CRS_STRESS_SEED=$(STRESS_SEED) CRS_STRESS_BUDGET_S=1e9 \
		$(BIN)/python -m pytest test/test_shutdown_stress.py -x -q -s

# Soak: the in-process graph + bag for 1 h of simulated time, then the multi-process graph + recorder for
# 10 min of wall time; memory, descriptors, bag counts and log warnings (figures in the README).
SOAK_ARGS ?= --camera-rate 5 --control-rate 10
soak: venv
	$(BIN)/python scripts/soak.py $(SOAK_ARGS)

# The main job: the paper's servo experiment on the ROS 2 graph, recorded to bags/, with figures and a summary.
# Extra arguments: make run ARGS="--estimator ekf --pixel-noise 1".
run: venv
	$(BIN)/crs-pbvs run $(ARGS)

# The paper's Figures 5-10 (pose estimation along a path) and 11-16 (servo runs), into out/.
figures: venv figures-servo
	$(BIN)/python scripts/figures_estimation.py

figures-servo: venv
	$(BIN)/python scripts/figures_servo.py --all

# The small reference bag kept in git (default scenario), used by the player and plot tests.
reference-bag: venv
	rm -rf bags/reference bags/reference_figures
	$(BIN)/crs-pbvs run --out bags --name reference

# Benchmarks: every figure is a ratio against a baseline measured in the same run (tables into out/).
# Estimators' accuracy against the CRLB and their cost per call, then the hot-path cores against their targets
# (the table of bench-cores), so that one target shows every per-call ratio of issue 12.
bench-estimation: venv
	$(BIN)/python scripts/bench_estimation.py
	$(BIN)/python scripts/bench_cores.py

# Servo from random starts per estimator, 1 px noise, and the cost of a control step vs the bare law.
bench-servo: venv
	$(BIN)/python scripts/figures_servo.py --estimators posit posit_refined epnp ekf --random 20

# EventsExecutor against SingleThreadedExecutor on the in-process graph (same messages, wall time).
bench-executor: venv
	$(BIN)/python scripts/bench_executor.py

# Recording overhead: the in-process graph with and without the bag recorder (target below 10 %).
bench-recorder: venv
	$(BIN)/python scripts/bench_recorder.py

# Sweep parallel efficiency on a local Dask cluster of 2 workers, 40 cases (target >= 0.9; table in out/).
bench-sweep: venv
	$(BIN)/python scripts/bench_sweep.py --cases 40 --workers 2

# Live-view overhead with nobody connected: the graph with and without the Foxglove bridge (target below 10 %).
bench-bridge: venv
	$(BIN)/python scripts/bench_bridge.py

# The hot-path cores (kinematics, theta-u, control step, POSIT, EKF, the ROS-free loop) in EPnP units against
# their targets, best of interleaved rounds (table in out/cores_benchmark.md).
bench-cores: venv
	$(BIN)/python scripts/bench_cores.py

# The in-process graph with and without the bag against the ROS-free loop + a bare-rclpy floor of the same
# traffic (targets: graph <= 1.3 x (floor + loop), bag <= 1.1 x graph; table in out/graph_benchmark.md).
bench-graph: venv
	$(BIN)/python scripts/bench_graph.py

# Multi-process latency: image -> estimate -> command over three processes at 100 Hz, 2000 frames, against a bare
# relay chain of the same hops and types in interleaved blocks (target: p99 <= 1.5 x the relay's, no frame dropped).
bench-latency: venv
	$(BIN)/python scripts/bench_latency.py --out out/latency_benchmark.json $(ARGS)

bench: bench-estimation bench-cores bench-graph bench-servo bench-executor bench-recorder bench-sweep bench-bridge bench-latency

# The fault matrix (issue 14): estimator x camera fault x random starts, the sweep files of sweeps/fault_matrix/
# on the ROS-free loop; table and figure into out/fault_matrix (ARGS="--cli": through crs-pbvs sweep instead).
fault-matrix: venv
	$(BIN)/python scripts/fault_matrix.py $(ARGS)

api: venv
	$(BIN)/python ../shared/tools/check_api.py

clean:
	rm -rf $(VENV) build src/*/build src/*/*.egg-info .pytest_cache .mypy_cache .ruff_cache
