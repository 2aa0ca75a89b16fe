# tcp_muscle_control: two commands from a fresh clone.
#   make demo   simulated hand over DDS on localhost
#   make test   the whole test suite (make test-unit: the pure tests alone)
# Every ROS process started from here stays on this host.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_LOCALHOST_ONLY := 1
export PYTHONDONTWRITEBYTECODE := 1
# Tests pick their own ROS_DOMAIN_ID per run; tools get one here unless given.
ROS_DOMAIN_ID ?= $(shell python3 -c 'import os,random; print(random.Random(os.getpid()).randint(10, 99))')
export ROS_DOMAIN_ID

PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo lock test test-random test-loaded test-unit test-dds test-system test-gripper-processes test-two-hosts bench bench-drift bench-actions bench-guardian bench-startup lint colcon-check tune-live thermal-workflow stress-sigint clean

# The install (scripts/install.sh): uv (scripts/uv.sh brings it to the user's cache; pip
# when it cannot) installs requirements.lock, hashes checked; interfaces/ builds the
# interface packages (control_msgs' actions, not on PyPI) into the venv, or copies them from
# the cache of built interfaces; then this package, editable. Each phase is timed, and
# `make demo` and `make test` print the times after their run.
INTERFACES := $(wildcard interfaces/*.sh interfaces/*.py interfaces/*.cmake interfaces/cmake/*/* interfaces/*/CMakeLists.txt interfaces/*/package.xml interfaces/*/msg/* interfaces/*/action/* interfaces/*/srv/*)
$(STAMP): requirements.lock setup.py setup.cfg package.xml scripts/install.sh scripts/uv.sh $(INTERFACES)
	bash scripts/install.sh $(VENV) $(PYTHON)
	$(PY) -m compileall -q tcp_muscle_control
	touch $(STAMP)

# When this make run started: an install older than it is reported as not part of the run.
MAKE_START := $(shell date +%s)
PHASES = $(PY) -m tcp_muscle_control.tools.phases --phases $(VENV)/.phases --since $(MAKE_START)
export TCP_PHASES := $(VENV)/.phases
export TCP_PHASES_SINCE := $(MAKE_START)

# requirements.lock (and constraints.txt, written from it) from requirements.txt: run after
# each change of requirements.txt (UPGRADE=1: every package to its newest allowed release).
lock:
	bash scripts/lock.sh

demo: $(STAMP)
	@$(PHASES) --name demo -- $(PY) -m tcp_muscle_control.tools.demo $(DEMO_ARGS)

# One test file more at a time than the machine has cores (TEST_JOBS=1: all in one process):
# the suite waits on simulated muscles in real time for about half its wall time.
# The package's modules are compiled first: every process a test starts then reads them
# instead of compiling them.
TEST_JOBS ?= $(shell echo $$(( $$(nproc) + 1 )))
XDIST = $(if $(filter-out 0 1,$(TEST_JOBS)),-n $(TEST_JOBS) --dist loadfile,)
test: $(STAMP)
	$(PY) -m compileall -q tcp_muscle_control
	$(PY) -m pytest $(XDIST) --durations=30 $(PYTEST_ARGS)

# The same suite in a random order of files and of tests within each file (the seed is
# printed; RANDOM_ORDER_ARGS=--random-order-seed=N repeats one).
test-random: $(STAMP)
	$(PY) -m compileall -q tcp_muscle_control
	$(PY) -m pytest $(XDIST) --random-order-bucket=global $(RANDOM_ORDER_ARGS) $(PYTEST_ARGS)

# `make test` beside a busy loop pinned to one of the cores for the whole run (LOAD_CPU, the
# last core unless given), which the target starts and stops itself: the suite must not
# depend on having the machine to itself.
LOAD_CPU ?= $(shell echo $$(( $$(nproc) - 1 )))
test-loaded: $(STAMP)
	@taskset -c $(LOAD_CPU) $(PY) -c 'while True: pass' & busy=$$!; \
	trap 'kill $$busy 2>/dev/null' EXIT INT TERM; \
	echo "busy loop (pid $$busy) pinned to cpu $(LOAD_CPU)"; \
	$(MAKE) --no-print-directory test

# One test layer at a time (markers in setup.cfg): pure code; nodes over DDS in the test
# process; the executables as processes and launch.
test-unit: $(STAMP)
	$(PY) -m pytest -m 'unit and not slow' $(PYTEST_ARGS)

test-dds: $(STAMP)
	$(PY) -m pytest -m 'dds and not slow' $(PYTEST_ARGS)

test-system: $(STAMP)
	$(PY) -m pytest -m 'system and not slow' $(PYTEST_ARGS)

bench: $(STAMP)
	$(PY) -m tcp_muscle_control.tools.bench $(BENCH_ARGS)

# The fixed and the adaptive MPC (mpc.adapt) on drifting muscles, in simulated time (minutes).
bench-drift: $(STAMP)
	$(PY) -m tcp_muscle_control.tools.bench drift --no-plots $(BENCH_ARGS)

# Live CMA-ES fine-tuning against the sim hand with a perturbed muscle (about 12 minutes).
tune-live: $(STAMP)
	$(PY) -m pytest test/test_tune_live.py -m slow -s $(PYTEST_ARGS)

# The control_msgs action servers against the launch file's separate processes (about 20 s).
test-gripper-processes: $(STAMP)
	$(PY) -m pytest test/test_gripper_actions.py -m slow $(PYTEST_ARGS)

# Record, identify, tune and switch to MPC on the thermal muscle of the sim hand (minutes).
thermal-workflow: $(STAMP)
	$(PY) -m pytest test/test_thermal_workflow.py -m slow -s $(PYTEST_ARGS)

# The MuJoCo plant (doc/mujoco.md): its tests and demo --plant mujoco with its pictures (a
# minute or two), and its bench (steps with the object held, real-time factor, CPU).
.PHONY: test-mujoco bench-mujoco
test-mujoco: $(STAMP)
	$(PY) -m pytest test/test_mujoco_model.py test/test_mujoco_grasp.py test/test_mujoco_hand.py \
		test/test_demo.py::test_demo_on_the_mujoco_plant_draws_the_grasp -m 'slow or not slow' \
		$(PYTEST_ARGS)

bench-mujoco: $(STAMP)
	$(PY) -m tcp_muscle_control.bench.mujoco $(BENCH_ARGS)

# The action servers: goal accepted -> first DAC word against a setpoint's, and the idle
# hand's CPU with and without them (a few minutes).
bench-actions: $(STAMP)
	$(PY) -m tcp_muscle_control.bench.actions $(BENCH_ARGS)

# SIGKILL each muscle driver (dac, pwm, hand) 20 times; worst time to 0 V on the emulated chip.
REPEATS ?= 20
bench-guardian: $(STAMP)
	$(PY) -m tcp_muscle_control.bench.guardian --repeats $(REPEATS) $(BENCH_ARGS)

# Start-up and late-joiner discovery times of the hand against a plain rclpy pair (20 tries).
# Then the hand and a respawned DAC driver at a quarter of a core against a full one (the
# quarter core needs root: skipped, saying why, without it). Compiled first, as installed.
bench-startup: $(STAMP)
	$(PY) -m compileall -q tcp_muscle_control
	$(PY) -m tcp_muscle_control.bench.startup --tries $(REPEATS) $(BENCH_ARGS)
	$(PY) -m tcp_muscle_control.bench.startup_quota $(QUOTA_ARGS)

# The hand and a planner in two network namespaces, through a 5 s and a 30 s link cut (root).
test-two-hosts: $(STAMP)
	$(PY) -m pytest test/test_two_hosts.py -m 'slow or not slow' -s $(PYTEST_ARGS)

lint: $(STAMP)
	$(PY) -m pytest test/test_lint.py

# Builds the package with colcon, as a ROS install would, and checks the installed tree.
colcon-check: $(STAMP)
	$(PY) -m pytest test/test_colcon.py

# Start/SIGINT cycles of the composed hand (sim backend); not part of `make test`.
CYCLES ?= 300
stress-sigint: $(STAMP)
	$(PY) -m tcp_muscle_control.tools.stress_sigint --cycles $(CYCLES) --out stress_out $(STRESS_ARGS)

clean:
	rm -rf build install log bench_out demo_out stress_out .pytest_cache
