# Two commands do all the set-up on a fresh machine:
#   make run         -- the main job: `mobman reproduce` (the paper end to end -> results/paper/)
#   make test        -- the test suite
# Both create .venv (Python >= 3.11), install the C++ toolchain when it is missing (g++, cmake,
# ninja: apt-get, else cmake and ninja from pip), and install the package with its pinned ranges.
# The install is editable (scikit-build-core's redirect mode): Python files are used from the
# source tree, and the compiled extension mobman_pin._core from .venv (built in build/editable;
# editing a file under src/ or CMakeLists.txt rebuilds it on the next make, incrementally).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
BUILD_DIR := build/editable
CXX_SOURCES := $(wildcard src/*.cpp src/*.in src/mobman/*.cpp src/mobman/*.hpp)

.PHONY: run test lint bench browser clean toolchain wheel-check notebook docs results

# g++, cmake and ninja for the extension; apt-get first, pip's cmake and ninja as a fallback
toolchain:
	@missing=""; for t in g++ cmake ninja; do command -v $$t >/dev/null || missing="$$missing $$t"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing the C++ toolchain (missing:$$missing)"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq g++ cmake ninja-build >/dev/null) \
	  || echo "warning: apt-get could not install g++ cmake ninja-build"; \
	fi

$(STAMP): pyproject.toml CMakeLists.txt $(CXX_SOURCES)
	@$(MAKE) --no-print-directory toolchain
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	@# the build requirements, installed here so that the editable build reuses them
	$(BIN)/python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['build-system']['requires']))" > $(VENV)/build-requires.txt
	$(BIN)/pip install -q -r $(VENV)/build-requires.txt
	@command -v cmake >/dev/null && command -v ninja >/dev/null || $(BIN)/pip install -q cmake ninja
	@command -v g++ >/dev/null || command -v c++ >/dev/null || \
	  echo "warning: no C++ compiler: mobman_pin installs without its compiled engine (the python engine runs)"
	PATH="$(abspath $(BIN)):$$PATH" $(BIN)/pip install -q --no-build-isolation \
	  -C build-dir=$(BUILD_DIR) -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/mobman reproduce --out results/paper

# JupyterLab on notebooks/ (the [notebook] extra's packages, installed into .venv on first use);
# e.g. make notebook JUPYTER_ARGS="--no-browser --port 8890" on a remote machine
notebook: $(STAMP)
	@$(BIN)/python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['notebook']))" > $(VENV)/notebook-requires.txt
	$(BIN)/pip install -q -r $(VENV)/notebook-requires.txt
	$(BIN)/jupyter lab notebooks $$([ "$$(id -u)" = 0 ] && echo --allow-root) $(JUPYTER_ARGS)

# chromium + chromedriver for the browser tests; waits for a busy apt/dpkg (tests/install_browser.sh)
browser:
	@bash tests/install_browser.sh || true

# pytest on two worker processes (pytest-xdist); the modules whose tests share expensive module
# fixtures, or the browser, are pinned to one worker each (their xdist_group marks).
# TEST_WORKERS=0 runs the suite in one process.
TEST_WORKERS ?= 2
test: $(STAMP) browser
	$(BIN)/ruff check mobman_pin controllers tests benchmarks tools
	$(BIN)/mypy
	$(BIN)/python -m pytest tests -n $(TEST_WORKERS) --dist loadgroup

# the documentation site (mkdocs.yml: the guide from docs/, the API reference from the
# docstrings) into site/, every warning an error; open site/index.html in a browser
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# every stored result and generated block of README.md and docs/ made anew from the committed
# code (tools/make_results.py: the robustness campaign in full, ~10 min; the realism study; the
# campaign benchmark; the docs' blocks and tables; the README's pictures), each stored record
# with the commit, a clean flag, the machine and its load. A working tree with changes is refused:
# RESULTS_ARGS="--allow-dirty" runs anyway (recorded "clean": false); "--skip campaign" or
# "--only realism statements" choose steps.
results: $(STAMP)
	$(BIN)/python tools/make_results.py $(RESULTS_ARGS)

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_engines.py
	$(BIN)/python benchmarks/bench_model.py
	$(BIN)/python benchmarks/bench_compiled.py
	$(BIN)/python benchmarks/bench_controller.py
	$(BIN)/python benchmarks/bench_simulation.py
	$(BIN)/python benchmarks/bench_stepping.py
	$(BIN)/python benchmarks/bench_gym.py
	$(BIN)/python benchmarks/bench_campaign.py
	$(BIN)/python benchmarks/bench_erd.py

# the wheel as a user gets it: built with build isolation, installed in a fresh venv, run from
# outside the repository (what CI runs: .ci/wheel.sh)
wheel-check:
	bash .ci/wheel.sh

clean:
	rm -rf $(VENV) results build dist site
