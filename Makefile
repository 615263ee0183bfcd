# pinmpc developer entry points. Both targets create .venv when missing and reuse
# what is already built (the CMake build tree lives in build/).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
# Pinned build requirements: the bridge must be built against the runtime pin/casadi.
BUILD_REQS := scikit-build-core==1.1.2 nanobind==3.1.0 cmeel cmeel-eigen==3.4.1 pin==4.1.0 casadi==3.8.2
SOURCES := $(shell find toolkit mpc pinmpc src urdf -type f -not -name '*.pyc' -not -name '_bridge*.so' -not -name '_sigint*.so' -not -name '_hpipm*.so' 2>/dev/null) pyproject.toml CMakeLists.txt
STAMP := $(VENV)/.pinmpc-installed
# At most 2 compiler processes (up to 4.5 GB each).
export CMAKE_BUILD_PARALLEL_LEVEL ?= 2
export MPLBACKEND ?= Agg

.PHONY: test demo install venv chromium clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

$(VENV)/.build-reqs: | $(PY)
	$(PIP) install --quiet $(BUILD_REQS)
	touch $@

$(STAMP): $(SOURCES) | $(VENV)/.build-reqs
	$(PIP) install --quiet --no-build-isolation -C build-dir=build/dev '.[test]'
	$(PY) -m ipykernel install --sys-prefix --name pinmpc --display-name "pinmpc (.venv)" >/dev/null
	touch $@

install: $(STAMP)

# Headless browser for the HTML animation test (Debian's chromium).
chromium:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	  else echo "chromium missing and not root: the browser test will be skipped"; fi; }

test: $(STAMP) chromium
	cd tests && ../$(VENV)/bin/pytest -q --durations=25

# Seed 001's rest-to-rest problem: summary, PNG plots, HTML animation in out/.
demo: $(STAMP)
	$(VENV)/bin/pinmpc solve rest-to-rest --objective tracking --integrator rk4 --steps 100 \
	  --json out/rest_to_rest.json --plot out/rest_to_rest.png --html out/rest_to_rest.html

clean:
	rm -rf build out
