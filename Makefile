# Fresh machine: `make demo` flies the full stack in SITL; `make test` runs lint and tests.
PYTHON ?= python3.11
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.codrone-installed
DEMO_ARGS ?=

.PHONY: demo test test-stress lint bench install clean check-extras px4-examples

install: $(STAMP)

# torch goes in first and pinned: with it present, nothing else can pull a CUDA build.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[all,dev,cluster]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/codrone demo --out out/demo --record $(DEMO_ARGS)

# ruff, then the layers of docs/ARCHITECTURE.md (import-linter contracts in pyproject.toml).
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/mypy --strict navcore runtime_kit camera_wire
	$(BIN)/mypy companion edge cloud_tools

# One worker per core: most of the time goes to real-time SITL flights that wait on the clock.
test: $(STAMP) lint
	$(BIN)/python -m pytest -q -p no:cacheprovider -n auto --dist worksteal

# Flake hunt: the slow and real-time tests STRESS_ROUNDS times beside a seeded CPU hog on
# one core, then a table of failures per test. STRESS_ARGS: other pytest arguments.
STRESS_ROUNDS ?= 5
STRESS_ARGS ?=
test-stress: $(STAMP)
	$(BIN)/python tools/stress_tests.py --rounds $(STRESS_ROUNDS) $(if $(STRESS_ARGS),-- $(STRESS_ARGS))

# A fresh venv per machine with only its extra (the drone's companion, the edge).
check-extras:
	PYTHON=$(PYTHON) tools/check-extras.sh

bench: $(STAMP)
	$(BIN)/codrone bench sim

# MAVSDK-Python's official example scripts (gRPC, mavsdk<4, in a venv of their own) against
# `codrone sitl --world straight`, pass/fail per script. The scripts are not shipped here:
# EXAMPLES_DIR=/path/to/MAVSDK-Python/examples (a checkout of github.com/mavlink/MAVSDK-Python).
px4-examples: $(STAMP)
	@test -d "$(EXAMPLES_DIR)" || { echo "set EXAMPLES_DIR to MAVSDK-Python's examples/ folder"; exit 2; }
	PATH="$(abspath $(BIN)):$$PATH" $(BIN)/python tools/run_mavsdk_examples.py \
		--examples-dir "$(EXAMPLES_DIR)" --venv out/mavsdk3-venv --out out/px4-examples

clean:
	rm -rf out .pytest_cache .ruff_cache
