# Everything installs itself: system packages (Mesa 25 lavapipe), a .venv with pinned deps, the light robot meshes.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.hinflow-installed
export HINFLOW_CACHE ?= $(CURDIR)/.cache/hinflow

.PHONY: setup demo test test-slow bench clean

setup: $(STAMP)

$(STAMP): requirements.lock pyproject.toml scripts/setup_system.sh
	bash scripts/setup_system.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q -r requirements.lock
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m hinflow.envs.light_panda >/dev/null
	touch $@

demo: setup
	$(VENV)/bin/hinflow run --preset demo --task maniskill/place-sphere --method hinflow --root runs/demo
	$(VENV)/bin/hinflow show-flows --task maniskill/place-sphere --out runs/demo/place-sphere-flows.mp4

test: setup
	$(PY) -m pytest -q -m "not slow" tests

test-slow: setup
	$(PY) -m pytest -q -m slow tests

bench: setup
	$(PY) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) .cache runs
