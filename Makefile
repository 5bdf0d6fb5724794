# hexapod: the two commands are `make demo` and `make test` (plus `make bench`, `make calibrate-demo`).
# Everything a fresh machine needs is installed by `make setup`, which the others call first.

SHELL := /bin/bash
PYTHON_BASE := $(shell scripts/find-python)
VENV := .venv
PY := $(VENV)/bin/python
COLCON_VENV := .venv-colcon
PYVER := $(shell $(PYTHON_BASE) -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")' 2>/dev/null)
PACKAGES := src/hexapod_kinematics src/hexapod_sim src/hexapod_control
STAMP := $(VENV)/.installed
COLCON_STAMP := $(COLCON_VENV)/.installed
PYTEST_ARGS ?=

.PHONY: setup setup-colcon test unit system lint format demo calibrate-demo bench bench-quick fuzz colcon \
        clean lock

setup: $(STAMP)

# Idempotent: the stamp is newer than every input, so a second `make setup` does nothing.
$(STAMP): requirements.txt constraints.txt $(foreach p,$(PACKAGES),$(p)/setup.py $(p)/package.xml)
	@test -n "$(PYTHON_BASE)" || (echo "no python3.12/3.11 found" >&2; exit 1)
	@test -x $(PY) || $(PYTHON_BASE) -m venv $(VENV)
	$(PY) -m pip install --quiet -r requirements.txt -c constraints.txt
	$(PY) -m pip install --quiet --no-build-isolation --no-deps $(foreach p,$(PACKAGES),-e $(p))
	@touch $@

setup-colcon: $(COLCON_STAMP)

$(COLCON_STAMP): requirements-colcon.txt
	@test -x $(COLCON_VENV)/bin/python || $(PYTHON_BASE) -m venv $(COLCON_VENV)
	$(COLCON_VENV)/bin/pip install --quiet -r requirements-colcon.txt
	@touch $@

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# Lint, then every unit and system test. pytest's exit code 5 (nothing collected) fails the run.
test: setup setup-colcon lint
	$(PY) -m pytest $(PYTEST_ARGS)

unit: setup
	$(PY) -m pytest src $(PYTEST_ARGS)

system: setup setup-colcon
	$(PY) -m pytest tests $(PYTEST_ARGS)

# colcon runs on the runtime interpreter (so the installed executables' shebang is .venv's python)
# with colcon itself, and the setuptools it wants, taken from .venv-colcon.
colcon: setup setup-colcon
	cd ros2_ws && PYTHONPATH=$(CURDIR)/$(COLCON_VENV)/lib/python$(PYVER)/site-packages \
	  $(CURDIR)/$(PY) -c 'import sys; from colcon_core.command import main; sys.exit(main())' \
	  build --base-paths src

demo: setup
	$(PY) -m hexapod_control.demo

# Calibrate a seeded machine (±0.5 mm joints, ±1 mm leg offsets) from its own log, then run the
# demo trajectory with the nominal and the calibrated preset (README "Calibrating a machine").
calibrate-demo: setup
	$(PY) -m hexapod_sim.calibration.demo

bench: setup
	$(PY) bench/run_all.py

bench-quick: setup
	$(PY) bench/run_all.py --quick

# The seeded fuzzer against the running graph, 1,000 messages per input (make test: 200).
fuzz: setup
	$(PY) bench/fuzz_graph.py --per-input 1000

lock:
	@echo "Regenerate constraints.txt from a fresh venv built with requirements.txt:"
	@echo "  $(PYTHON_BASE) -m venv /tmp/lockvenv && /tmp/lockvenv/bin/pip install -r requirements.txt"
	@echo "  then list its .dist-info distributions (see the header of constraints.txt)."

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log .pytest_cache .ruff_cache
