# The two quick-start commands (see README.md):
#   make demo   install windgraph and reproduce the paper's Section 4 into paper-results/
#   make test   install windgraph with its test tools and run the test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= paper-results

.PHONY: demo test lint bench bench-quick fuzz clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

demo: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[plot,fast,refine]"
	$(BIN)/windgraph reproduce --out $(OUT)

# the suite in one process a core (pytest-xdist): on the 2-core machine 2 min 26 s to
# 2 min 53 s, and 3 min 24 s to 4 min 39 s from a fresh clone (numba compiles its kernels in each
# process, the flight loop about 50 s), against 5.5 to 10 min in one process
test: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[test,plot,fast,distributed,refine,geo]"
	$(BIN)/python -m pytest -q -n auto

lint: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[dev]"
	$(BIN)/ruff check src tests bench
	$(BIN)/mypy

# The clean-outcome fuzzer, long run (tests/test_fuzz.py runs it briefly in the suite):
#   make fuzz [FUZZ_EXAMPLES=2000]   prints JSON: inputs tried, outcomes, violations found
FUZZ_EXAMPLES ?= 1000
fuzz: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[test,fast]"
	$(BIN)/python bench/fuzz.py --examples $(FUZZ_EXAMPLES)

bench: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[test,plot,fast,distributed,geo]"
	$(BIN)/python bench/run.py

bench-quick: $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[test,plot,fast,distributed,geo]"
	$(BIN)/python bench/run.py --quick

clean:
	rm -rf $(VENV) $(OUT) build dist src/*.egg-info .pytest_cache
