# Every target creates .venv and installs the project into it when missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# A CPU wheel of this version lies on this machine's disk; on a GPU machine pick a CUDA
# build, e.g. make TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128"
TORCH ?= torch==2.13.0
STAMP := $(VENV)/.installed
# the test suite runs in this many processes, one per core of a 2-core CI machine; test
# files stay whole in one process (--dist loadfile): their fixtures and servers are shared
TEST_WORKERS ?= 2

.PHONY: demo test system lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install --quiet $(TORCH)
	$(PY) -m pip install --quiet -e ".[dev,vizdoom,causalworld,robosuite,maniskill]"
	$(PY) -m pip install --quiet --no-deps causal_world==1.2 robosuite==1.5.2
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/comet train --config configs/demo/object_goal.yaml --out runs/demo --overwrite
	$(VENV)/bin/comet viz --run runs/demo --episodes 2
	$(VENV)/bin/comet report runs/demo --out runs/demo/report

# Debian packages the tests need (as root, as CI runs): Chromium for the report tests,
# Mesa's EGL for MuJoCo's off-screen rendering (Block Lifting), and Mesa's Vulkan
# (lavapipe) for ManiSkill (Cube Pushing), which needs Mesa >= 25: on Debian 12 from
# bookworm-backports (its own Mesa 22 lavapipe is refused); a C++ compiler for
# torch.compile on a CPU (compile=true: the compiled-search test, the 2D sweep's runs)
SYSTEM_PACKAGES := chromium libegl1 libegl-mesa0 libgl1-mesa-dri g++
APT := DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends
system:
	@missing=$$(for p in $(SYSTEM_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	mesa=$$(dpkg-query -W -f='$${Version}' mesa-vulkan-drivers 2>/dev/null | cut -d. -f1); \
	if [ -z "$$missing" ] && [ "$${mesa:-0}" -ge 25 ]; then exit 0; fi; \
	if [ "$$(id -u)" != 0 ]; then \
	  echo "missing Debian packages ($$missing; Mesa Vulkan >= 25) and this is not root"; exit 0; fi; \
	if [ "$${mesa:-0}" -lt 25 ] && grep -q bookworm /etc/os-release; then \
	  echo "deb http://deb.debian.org/debian bookworm-backports main" \
	    > /etc/apt/sources.list.d/bookworm-backports.list; fi; \
	apt-get update -q && { [ -z "$$missing" ] || $(APT) $$missing; } && \
	{ [ "$${mesa:-0}" -ge 25 ] || $(APT) -t bookworm-backports mesa-vulkan-drivers libvulkan1; }

test: $(STAMP) system
	$(VENV)/bin/ruff check comet tests benchmarks
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=15  # the slowest: the suite stays under 15 min

bench: $(STAMP)
	$(PY) benchmarks/env_speed.py

clean:
	rm -rf $(VENV) runs
