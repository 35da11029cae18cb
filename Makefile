# Development entry points for rattle_sim on a machine without a system ROS 2.
# Everything runs from the pinned virtual environment in .venv.

PYTHON3 ?= python3
VENV := .venv
VPY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# Reuse numba's JIT cache across processes and runs.
export NUMBA_CACHE_DIR := $(CURDIR)/.numba_cache
# Keep DDS discovery on the loopback interface (tests and the demo talk only to localhost).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST

.PHONY: venv demo test check lint docs clean

venv: $(STAMP)

$(VPY):
	$(PYTHON3) -m venv $(VENV)
	$(VPY) -m pip install --upgrade pip

# Reinstall whenever the pinned requirements or the package metadata change.
$(STAMP): $(VPY) requirements.txt setup.py setup.cfg
	$(VPY) -m pip install -r requirements.txt
	$(VPY) -m pip install -e .
	$(VENV)/bin/sim_node --warm-up
	touch $@

demo: $(STAMP)
	$(VENV)/bin/rattle-sim demo

# Regenerate the docs: the reference pages from the code (docs/reference), then the blocks
# of real output (<!-- real-output --> in README.md and docs/**/*.md) by running them.
docs: $(STAMP)
	$(VPY) -m rattle_sim.docs.reference
	$(VPY) -m rattle_sim.docs.real_output README.md $(sort $(shell find docs -name '*.md'))

lint: $(STAMP)
	$(VPY) -m flake8 rattle_sim test launch scripts/sim_node examples

# The fast lane while working: lint and the unit tier (about a minute).
check: $(STAMP)
	$(VPY) -m flake8 rattle_sim test launch scripts/sim_node examples
	$(VPY) -m pytest -q test/unit

# Test processes side by side (pytest-xdist); each test's node has a ROS domain of its own
# (rattle_sim.ros.domains), so they never meet.  TEST_JOBS=0 runs them in this process.
TEST_JOBS ?= 2

# Everything: lint, the unit, node and system tiers, and the example package's tests.
test: $(STAMP)
	$(VPY) -m flake8 rattle_sim test launch scripts/sim_node examples
	$(VPY) -m pytest -q -n $(TEST_JOBS) --dist worksteal --durations=15 \
		test examples/tip_out_shaper/test

clean:
	rm -rf build install log $(VENV) .numba_cache .pytest_cache .ruff_cache *.egg-info
	find . -path ./.git -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +
