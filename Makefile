# The two commands a newcomer runs: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

$(BIN)/landsite: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	# Compile the numba kernels now (20-30 s once, cached beside the sources), not inside the first run.
	$(BIN)/python -m sim.mission.warmup
	touch $@

.PHONY: setup demo test clean
setup: $(BIN)/landsite

demo: setup
	$(BIN)/landsite run scenarios/demo.toml --out runs/demo --video

test: setup
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) runs
