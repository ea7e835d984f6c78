# Two commands for a fresh machine (see README.md):
#   make demo   - set up on first use, then run the main job
#   make test   - set up on first use, then run the test suite
# Every step leaves a stamp in .venv/.stamps, so a second run starts in seconds.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMPS := $(VENV)/.stamps
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

SOURCES := $(shell find symlearn_ros sim_bridge robots launch config -type f \( -name '*.py' -o -name '*.urdf' -o -name '*.yaml' -o -name '*.json' -o -name '*.xml' -o -name '*.DAE' -o -name '*.rviz' \) 2>/dev/null) pyproject.toml ros/package.xml
MSGS    := $(shell find msg_defs -path msg_defs/upstream -prune -o -type f -print 2>/dev/null)
UPSTREAM_MSGS := $(shell find msg_defs/upstream -type f 2>/dev/null)

.PHONY: setup demo test bench clean

setup: $(STAMPS)/kernels

$(STAMPS)/deps: requirements.txt requirements.lock
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --disable-pip-version-check -q -r requirements.txt -c requirements.lock
	@mkdir -p $(STAMPS) && touch $@

# Ray (requirements-studies.txt, the `studies` extra): the tests run the studies on a local Ray instance; `make demo` needs no Ray.
$(STAMPS)/studies: $(STAMPS)/deps requirements-studies.txt requirements.lock
	$(BIN)/python -m pip install --disable-pip-version-check -q -r requirements-studies.txt -c requirements.lock
	@touch $@

$(STAMPS)/msgs: $(STAMPS)/deps $(MSGS) scripts/build_msgs.sh
	bash scripts/build_msgs.sh $(VENV) msg_defs
	@touch $@

# tf2_msgs and control_msgs (no wheels): built from their upstream definitions, see msg_defs/upstream/README.md.
$(STAMPS)/upstream-msgs: $(STAMPS)/deps $(UPSTREAM_MSGS) scripts/build_msgs.sh
	bash scripts/build_msgs.sh $(VENV) msg_defs/upstream
	@touch $@

$(STAMPS)/project: $(STAMPS)/msgs $(STAMPS)/upstream-msgs $(SOURCES)
	$(BIN)/python -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation --force-reinstall .
	@rm -rf build symlearn_ros.egg-info
	@touch $@

# The compiled cloth and REPS kernels, cached on disk beside their source (numba recompiles when it changes).
$(STAMPS)/kernels: $(STAMPS)/project sim_bridge/cloth_kernels.py symlearn_ros/reps_kernels.py
	$(BIN)/python -m sim_bridge.cloth_kernels
	$(BIN)/python -m symlearn_ros.reps_kernels
	@touch $@

demo: setup
	$(BIN)/symlearn main --robots 2 --composed

test: setup $(STAMPS)/studies
	$(BIN)/python -m pytest -q --durations=20 tests

# Optional: the benchmarks that finish in minutes (bench_table2.py and bench_soak.py take longer; run them by hand).
bench: setup
	$(BIN)/python -m pip install --disable-pip-version-check -q -r benchmarks/requirements-bench.txt -c requirements.lock
	for b in math robot towel table1 nodes; do PYTHONPATH=. $(BIN)/python benchmarks/bench_$$b.py || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info
