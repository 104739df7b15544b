# Every target creates .venv and installs the project into it when needed, so each works alone on a
# clean clone. PYTHON may name another interpreter (>= 3.10).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: demo test test-sitl-real lint format typecheck bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/apf-companion demo --out demo-out

# Flights run in real time and mostly wait: TEST_WORKERS pytest-xdist workers fly them side by
# side (tests/helpers.py gives each worker ports of its own); a module's shared flight stays on
# one worker (xdist_group). TEST_WORKERS=0 runs the suite in this process, one test at a time.
TEST_WORKERS ?= 4

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/pytest -n $(TEST_WORKERS) --dist loadgroup

# The real-autopilot tier (tests/sitl_real): needs APF_ARDUCOPTER_SITL and/or APF_PX4_SITL (README,
# "Real autopilots"); without them its tests skip and say how to get the binaries.
test-sitl-real: $(STAMP)
	$(BIN)/pytest -m sitl_real tests/sitl_real

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

typecheck: $(STAMP)
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/planner_step.py

clean:
	rm -rf $(VENV) demo-out .pytest_cache .ruff_cache .mypy_cache
