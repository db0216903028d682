# wheelchair_control: the two Quick start commands are `make demo` and `make test`.
# Both create .venv, install the pinned dependencies and the package, then run.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# DDS stays on this machine; every run gets its own domain so that two runs do not talk.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell $(PYTHON) -c 'import random; print(random.randint(1, 100))')
export RMW_IMPLEMENTATION ?= rmw_fastrtps_cpp

.PHONY: all venv demo test test-fast bench faults lint colcon clean

all: test

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	mkdir -p out
	$(BIN)/wheelchair-sim --scenario paper-table1 --seeds 20 --json out/paper-table1.json --plot out/paper-table1.png

# The suite runs once; if tests failed and every one is marked realtime (real DDS, bus or
# wall-clock timing on a shared machine), those run once more on their own; any other failure
# fails at once. The closing summary names each flake (see .ci/run_tests.py).
test: $(STAMP)
	$(PY) .ci/run_tests.py $(PYTEST_ARGS)

test-fast: $(STAMP)
	$(PY) -m pytest -q -o cache_dir=.pytest_cache -m 'not slow'

bench: $(STAMP)
	$(PY) bench/run_all.py

# The fault campaign over the whole simulated chain (issue 9): every class, 10 injections each,
# two classes at once (each in its own process and ROS domain);
# the table goes into RELIABILITY.md, the plot beside it, the JSON and the bags into out/.
faults: $(STAMP)
	mkdir -p out
	$(PY) -m wheelchair_control.cli.faults --injections 10 --seed 0 --jobs 2 --json out/faults.json \
	  --report RELIABILITY.md --out out/faults

# the linters colcon test runs, with ament's own settings (test/test_flake8.py, test_pep257.py)
LINT_PATHS := wheelchair_control test bench launch setup.py .ci
lint: $(STAMP)
	$(PY) -m ament_flake8.main $(LINT_PATHS) > /dev/null || $(PY) -m ament_flake8.main $(LINT_PATHS)
	$(PY) -m ament_pep257.main $(LINT_PATHS) > /dev/null || $(PY) -m ament_pep257.main $(LINT_PATHS)
	$(PY) -m mypy wheelchair_control/core

clean:
	rm -rf $(VENV) build install log out *.egg-info
