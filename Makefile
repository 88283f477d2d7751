# Two entry points (see README): `make demo` runs the main job, `make test` the whole suite.
# Both create a local virtual environment in .venv and install the package into it.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= out

# Loopback-only discovery for everything these targets start (tests, demo, benchmarks).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: demo demo-satellite test bench venv clean

venv: $(VENV)/.installed

$(VENV)/.installed: setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@

demo: venv
	$(BIN)/fdi-monitor demo dfim --out $(OUT)/demo-dfim

demo-satellite: venv
	$(BIN)/fdi-monitor demo satellite --out $(OUT)/demo-satellite

test: venv
	$(BIN)/python -m pytest -q test

bench: venv
	for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info $(OUT)
