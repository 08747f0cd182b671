# One entry point: `make demo` and `make test` set up everything they need in .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo test test-fast lint report bench counts soak clean simulation-interfaces browser

# The editable install in compat mode is a path entry, not an import hook, so a clone folder named
# particle_sim in the working directory (a namespace package) cannot shadow the package.
$(STAMP): requirements-ros.txt requirements-dev.txt constraints.txt setup.py Makefile
	@$(PYTHON) -c 'import sys; assert (3, 10) <= sys.version_info[:2] <= (3, 13), "Python 3.10-3.13 needed"'
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -r requirements-ros.txt -r requirements-dev.txt
	$(PY) -m pip install -q --disable-pip-version-check -c constraints.txt -e . --config-settings editable_mode=compat
	touch $@

venv: $(STAMP)

# simulation_interfaces is not on PyPI: generated here from third_party/ with the rosidl wheels (about 2 min).
INTERFACES := .build/simulation_interfaces/install/setup.sh
$(INTERFACES): $(STAMP) requirements-interfaces.txt tools/build_simulation_interfaces.py third_party/simulation_interfaces/CMakeLists.txt
	@command -v cmake >/dev/null && command -v c++ >/dev/null || { [ "$$(id -u)" = 0 ] && \
		apt-get install -y -q cmake g++ python3-dev; } || \
		{ echo "make: simulation-interfaces needs cmake, g++ and the Python headers: sudo apt install cmake g++ python3-dev"; exit 1; }
	$(PY) -m pip install -q --disable-pip-version-check -r requirements-interfaces.txt
	$(PY) tools/build_simulation_interfaces.py

simulation-interfaces: $(INTERFACES)

# The viewer's browser test drives headless Chromium (Debian's package; WebGL in software).
browser:
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && \
		{ apt-get install -y -q chromium || { apt-get update -q && apt-get install -y -q chromium; }; }; } || \
		{ echo "make: the viewer's browser test needs Chromium: sudo apt install chromium"; exit 1; }

demo: $(STAMP)
	$(PY) -m particle_sim.demo

lint: $(STAMP)
	$(VENV)/bin/ruff check .  # the whole repository (ruff.toml leaves out third_party/ and build folders)
	$(VENV)/bin/mypy  # setup.cfg: all of particle_sim
	$(PY) tools/check_words.py  # no words of how the project was made (also a pre-commit hook)

test: lint $(INTERFACES) browser
	$(PY) -m pytest -q test

test-fast: lint  # the edit-run loop: everything but the process, colcon and long tests
	$(PY) -m pytest -q -m "not slow" test


soak: $(STAMP)
	$(PY) -m particle_sim.soak --minutes $(or $(MINUTES),10)

report: $(STAMP)
	$(PY) -m particle_sim.bench.report

# C_CODE=path of EDMD's Single/mdSingle.c times the C code in the same run (github.com/FSmallenburg/EDMD; gcc)
bench: $(STAMP) browser  # all benchmark scripts (the viewer's with headless Chromium); writes docs/benchmarks.md from what they print (~15 min)
	$(PY) -m particle_sim.bench $(if $(C_CODE),--c-code $(C_CODE))

# Instructions and cache misses per collision under valgrind's cachegrind, ours against C_CODE where given (~5 min)
counts: $(STAMP)
	@command -v valgrind >/dev/null || { [ "$$(id -u)" = 0 ] && \
		{ apt-get install -y -q valgrind || { apt-get update -q && apt-get install -y -q valgrind; }; }; } || \
		{ echo "make: counts needs valgrind: sudo apt install valgrind"; exit 1; }
	$(PY) -m particle_sim.bench.counts $(if $(C_CODE),--c-code $(C_CODE))

clean:
	rm -rf $(VENV) build install log out .build
