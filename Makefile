# dmp_handover: two commands on a fresh machine with Python 3.11 and make.
#   make demo   creates .venv if missing, installs, runs the main job
#   make test   same setup, runs the whole test suite
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# every installed distribution pinned, transitive ones too (`make lock` regenerates them)
LOCK       := constraints/runtime.txt
BENCH_LOCK := constraints/bench.txt
BUILD_LOCK := constraints/build.txt

export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export MPLBACKEND := Agg

.PHONY: demo test lint bench bench-quick bench-deps figures evaluate bags dmp-default colcon stress soak lock clean

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found (need Python 3.11; set PYTHON=...)"; exit 2; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python requirements.txt $(LOCK) setup.py package.xml
	$(BIN)/python -m pip install -c $(LOCK) pip
	$(BIN)/python -m pip install -r requirements.txt -c $(LOCK)
	$(BIN)/python -m pip install --no-deps --no-build-isolation -e .
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/dmp-handover demo

test: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check .

figures: $(STAMP)
	$(BIN)/dmp-handover figures

evaluate: $(STAMP)
	$(BIN)/dmp-handover evaluate

# regenerate the bundled recordings, then the default DMP learned from the demonstration
bags: $(STAMP)
	$(BIN)/dmp-handover make-bags --seed 0 --out bags
	$(MAKE) dmp-default

dmp-default: $(STAMP)
	$(BIN)/dmp-handover learn bags/handover_00 --out dmp_handover/data/dmp_default.yaml
	$(BIN)/dmp-handover learn bags/kth/P1_S1_handover_2 --out dmp_handover/data/dmp_kth.yaml

# benchmark peers (movement_primitives, pydmps) and profilers: not runtime dependencies
BENCH_STAMP := $(VENV)/.installed-bench
$(BENCH_STAMP): $(STAMP) requirements-bench.txt $(BENCH_LOCK) $(BUILD_LOCK)
	$(BIN)/python -m pip install -r requirements-bench.txt -c $(BENCH_LOCK) \
		--build-constraint $(BUILD_LOCK)
	touch $(BENCH_STAMP)

bench-deps: $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/dmp-handover bench

# the short run CI makes (with the peers if `make bench-deps` installed them)
bench-quick: $(STAMP)
	$(BIN)/dmp-handover bench --quick --out out/bench

# robustness: adversarial inputs against the running graph (60 s), and dmp_node
# with lwr_driver at 500 Hz on the wall clock for 10 minutes; each prints its table, exit 1 on
# a failed check. DURATION_S=... (seconds) shortens or lengthens them.
stress: $(STAMP)
	$(BIN)/python tools/stress.py $(if $(DURATION_S),--seconds $(DURATION_S))

soak: $(STAMP)
	$(BIN)/python tools/soak.py $(if $(DURATION_S),--seconds $(DURATION_S))

# the ROS user's path: colcon build into ./build ./install
colcon: $(STAMP)
	. $(BIN)/activate && colcon build --symlink-install

# re-pin constraints/*.txt from requirements*.txt against today's registry (scratch venvs);
# then `make test` in a fresh clone and commit the requirements and constraints together
lock:
	$(PYTHON) tools/lock.py --python $(PYTHON)

clean:
	rm -rf build install log out .pytest_cache
