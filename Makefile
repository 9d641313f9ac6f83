# Every target creates .venv and installs the project into it when missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# A CPU wheel of this version lies on this machine's disk; on a GPU machine pick a CUDA
# build, e.g. make TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
TORCH ?= torch==2.13.0
STAMP := $(VENV)/.installed

.PHONY: demo test system lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install --quiet $(TORCH)
	$(PY) -m pip install --quiet -e ".[dev,vizdoom,causalworld,robosuite]"
	$(PY) -m pip install --quiet --no-deps causal_world==1.2 robosuite==1.5.2
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/comet train --config configs/demo/object_goal.yaml --out runs/demo --overwrite
	$(VENV)/bin/comet viz --run runs/demo --episodes 2
	$(VENV)/bin/comet report runs/demo --out runs/demo/report

# Debian packages the tests need (as root, as CI runs): Chromium for the report tests,
# Mesa's EGL for MuJoCo's off-screen rendering (Block Lifting)
SYSTEM_PACKAGES := chromium libegl1 libegl-mesa0 libgl1-mesa-dri
system:
	@missing=$$(for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -q && \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$missing; \
	  else echo "missing Debian packages ($$missing) and this is not root: their tests skip"; fi; fi

test: $(STAMP) system
	$(VENV)/bin/ruff check comet tests benchmarks
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) benchmarks/env_speed.py

clean:
	rm -rf $(VENV) runs
