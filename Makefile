# One-command setup, main job and tests. `make repro` and `make test` accept qiBullet's
# mesh EULA on your behalf (QIBULLET_ACCEPT_LICENSE=1); read it first: see README, "qiBullet meshes".
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cat requirements.txt requirements.lock pyproject.toml | cksum | cut -d' ' -f1)
PYTEST_ARGS ?= --durations=25

.PHONY: setup venv meshes repro test test-scaleout bench profile clean-venv

setup: venv meshes

venv: $(STAMP)

# The packages' .pyc files are needed: this image sets PYTHONDONTWRITEBYTECODE=1, so without them every
# stage process compiles TensorFlow and torch from source again (measured: no .pyc made `make test` 1184 s
# instead of 741 s). pip compiles them one file at a time; compileall does it on every core (-j 0). Its
# exit status is 1 when a file does not compile (some wheels ship templates), which pip ignores too.
$(STAMP): requirements.txt requirements.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip==25.3
	$(PY) -m pip install --quiet --no-compile -r requirements.txt -c requirements.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	$(PY) -m compileall -qq -j 0 $(VENV)/lib || true
	rm -f $(VENV)/.installed-*
	touch $@

meshes: venv
	QIBULLET_ACCEPT_LICENSE=1 $(PY) -m pepperlift.sim.meshes install

# Stage commands call `python`: put the venv first on PATH so they run inside it.
repro: setup
	PATH="$(abspath $(VENV))/bin:$$PATH" dvc repro

# pytest exits 5 when it collects no test: treat that as a failure too. Two workers (pytest-xdist), one
# file each at a time, in the order tests/conftest.py sets (--no-loadscope-reorder): the smoke pipeline's
# `dvc repro` and tests/test_pipeline.py first on one core, the unit tests beside them on the other, and
# tests/test_pipeline_faults.py (on its own copy of that smoke run) last on whichever is free.
test: setup
	$(PY) -m pytest -n 2 --dist loadfile --no-loadscope-reorder -m "not scaleout" $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests" >&2; exit 1; fi; exit $$rc

# The smoke pipeline through a local Ray cluster against a sequential `dvc repro` (two smoke pipelines).
test-scaleout: setup
	$(PY) -m pytest -m scaleout $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests" >&2; exit 1; fi; exit $$rc

bench: setup
	$(PY) benchmarks/sim_bench.py

profile: venv
	$(PY) stages/use_profile.py $(P)

clean-venv:
	rm -rf $(VENV)
