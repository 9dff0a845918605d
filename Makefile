# Two commands do everything on a fresh machine with Python >= 3.11 (a robot's computer needs
# only the core package, Python >= 3.10: docs/install.md):
#   make run    set up, then the main job: fleet eval on the paper's scenarios, then the live
#               fleet (router, sim, bridge, one agent per robot) on paper-test5
#   make test   set up, then run the whole test suite (ruff, mypy --strict, pytest)
#   make test-fast   the quick inner loop: pytest -m "not live" (no processes started)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup run test test-fast lint bench mutants clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,dev]'
	touch $(STAMP)

setup: $(STAMP)

run: $(STAMP)
	$(BIN)/fleet eval deploy/scenarios/paper-*.toml --out out/eval
	$(BIN)/fleet eval deploy/scenarios/paper-test4.toml deploy/scenarios/paper-test5.toml \
		--method center --out out/eval-center
	$(BIN)/fleet up deploy/scenarios/paper-test5.toml --out out/up

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy                      # as Python 3.10 (pyproject): no newer stdlib API
	$(BIN)/mypy --python-version 3.12  # where the zenoh stubs' typing.Self keeps its type

# pytest-xdist: WORKERS workers, each test file with a fixture wider than a test's (a fleet
# started once for the file) whole on one worker (tests/conftest.py: xdist_group).
WORKERS ?= 2
XDIST   := -n $(WORKERS) --dist loadgroup

test: lint
	$(BIN)/python -m pytest -q $(XDIST) --durations=30

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q $(XDIST) -m "not live"

bench: $(STAMP)
	$(BIN)/fleet bench control

# Mutation testing of the safety-critical code ([tool.mutmut] in pyproject.toml; a bench, not
# CI: it takes long). The property tests draw CI's examples, so every mutant meets the same ones.
mutants: $(STAMP)
	FLEET_HYPOTHESIS_PROFILE=ci $(BIN)/mutmut run
	$(BIN)/mutmut results

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache .hypothesis mutants
