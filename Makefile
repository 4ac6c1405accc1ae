# The two commands a newcomer runs: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
LOCK := requirements.lock
PIP_TOOLS := pip-tools==7.7.0
export MUJOCO_GL ?= egl

# Everything installed comes from the lock, at its versions and hashes; --no-deps so that
# a lock that lacks a package fails here (pip check) instead of pulling an unlocked one.
$(BIN)/landsite: pyproject.toml $(LOCK)
	$(PYTHON) -m venv --clear $(VENV)
	$(BIN)/pip install -q --require-hashes --no-deps -r $(LOCK)
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	$(BIN)/pip check
	# Compile the numba kernels now (about 2.5 min of CPU once, cached beside the sources), not inside a run.
	$(BIN)/python -m sim.mission.warmup
	touch $@

define LATEST_VS_LOCK
import re, sys
lock = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", open("$(LOCK)").read(), re.M))
norm = lambda n: re.sub(r"[-_.]+", "-", n).lower()
lock = {norm(k): v for k, v in lock.items()}
rows = [l.strip().split("==") for l in sys.stdin if "==" in l]
print(f"make test-latest: {len(rows)} packages, the newest that pyproject.toml allows")
for name, ver in sorted(rows, key=lambda r: norm(r[0])):
    was = lock.get(norm(name))
    print(f"  {name}=={ver}" + ("" if was == ver else f"  (lock: {was or 'not in the lock'})"))
endef
export LATEST_VS_LOCK

.PHONY: setup demo test test-latest lock clean
setup: $(BIN)/landsite

demo: setup
	$(BIN)/landsite run scenarios/demo.toml --out runs/demo --video

test: setup
	$(BIN)/python -m pytest -q

# The tests in a throw-away environment with the newest releases pyproject.toml's ranges
# allow, so that a release that breaks the project is seen on purpose (not in CI).
# It prints every version, with the locked one where it differs, compiles the kernels (as
# setup does: the tests time subprocess runs that would otherwise compile them) and runs the
# whole suite; the environment (.latest-venv, with its own numba cache, an absolute path since
# those subprocesses run in other folders) is kept after a failure.
test-latest:
	rm -rf .latest-venv
	$(PYTHON) -m venv .latest-venv
	.latest-venv/bin/pip install -q --upgrade pip
	.latest-venv/bin/pip install -q --upgrade --upgrade-strategy eager -e '.[test]'
	.latest-venv/bin/pip check
	@.latest-venv/bin/pip list --format=freeze --exclude-editable | $(PYTHON) -c "$$LATEST_VS_LOCK"
	NUMBA_CACHE_DIR=$(CURDIR)/.latest-venv/numba-cache .latest-venv/bin/python -m sim.mission.warmup
	NUMBA_CACHE_DIR=$(CURDIR)/.latest-venv/numba-cache .latest-venv/bin/python -m pytest -q
	rm -rf .latest-venv

# Regenerate the lock from pyproject.toml's ranges (Python 3.11, Linux x86_64). Pins that
# still fit are kept; `make lock LOCK_FLAGS=--upgrade` moves everything to the newest,
# `LOCK_FLAGS='--upgrade-package numpy'` one package.
LOCK_FLAGS ?=
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/pip install -q '$(PIP_TOOLS)'
	.lock-venv/bin/pip-compile -q --generate-hashes --allow-unsafe --extra test --build-deps-for editable --strip-extras \
	    --no-emit-index-url --no-emit-find-links $(LOCK_FLAGS) -o $(LOCK) pyproject.toml
	rm -rf .lock-venv

clean:
	rm -rf $(VENV) runs
