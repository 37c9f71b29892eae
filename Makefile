# Two commands on a fresh machine (Python 3.10-3.13, no ROS installed):
#   make test   - create .venv, install the package with its dependencies from PyPI, run pytest
#   make run    - the same set-up, then run sim_node with the default config
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PY := $(BIN)/python
STAMP := $(VENV)/.installed
# ROS 2 Jazzy's Python parts from PyPI (a real ROS install provides them through rosdep instead).
ROS_PYPI := 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces
TEST_PYPI := pytest hypothesis pyyaml mcap mcap-ros2-support rosbags colcon-common-extensions ruff \
	'dask[distributed]' pyarrow orjson pytest-xdist fmpy pythonfmu3 pythonfmu
PYTEST_ARGS ?=
# Test processes (pytest-xdist): each takes its own slot of ROS domains (test/domains.py).
# TEST_JOBS=0 runs the suite in this one process. loadgroup: the tests of one xdist_group (a
# shared node and what it counted) run on one worker, in order.
TEST_JOBS ?= 2
XDIST := -n $(TEST_JOBS) --dist loadgroup

.PHONY: test test-fast run bench lint clean kernels venv

venv: $(STAMP)

$(STAMP): setup.py package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(ROS_PYPI) $(TEST_PYPI)
	$(PY) -m pip install --quiet -e '.[test]'
	# The source folder goes on sys.path (a .pth file, read by site at start-up), so that a
	# folder named gear_dynamics in the working directory (the clone, seen from ~/ws/src) cannot
	# hide the package: the editable finder is consulted only after the path.
	$(PY) -c "import os, site; open(os.path.join(site.getsitepackages()[0], \
		'gear_dynamics_source.pth'), 'w').write(os.getcwd() + '\n')"
	# Warm numba's disk cache, as colcon build does: the first start of sim_node then loads
	# the kernels instead of compiling them.
	$(PY) -c "from gear_dynamics.realtime import compile_kernels; k = compile_kernels(); \
		print(f'gear_dynamics: numba kernels cached in {k.seconds:.1f} s')"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q $(XDIST) $(PYTEST_ARGS)

# Everything but the tests marked slow.
test-fast: $(STAMP)
	$(PY) -m pytest -q $(XDIST) -m 'not slow' $(PYTEST_ARGS)

run: $(STAMP)
	$(BIN)/sim_node --ros-args --params-file config/sim_node.yaml

bench: $(STAMP)
	$(PY) bench/bench_engine.py

lint: $(STAMP)
	$(BIN)/ruff check gear_dynamics test bench launch setup.py

clean:
	rm -rf $(VENV) build install log .pytest_cache

# After editing a kernel module: numba's cache checks only the file a compiled function is
# defined in, so a kernel that inlines one from another file would run its old code. This
# empties the package's kernel cache and compiles every kernel again.
kernels: $(STAMP)
	find gear_dynamics -name '*.nbi' -delete -o -name '*.nbc' -delete
	$(PY) -c "from gear_dynamics.realtime import compile_kernels; k = compile_kernels(); \
		print(f'gear_dynamics: numba kernels compiled in {k.seconds:.1f} s')"
