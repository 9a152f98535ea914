# Two commands do all the set-up on a fresh machine:
#   make run         -- the main job: `mobman reproduce` (the paper end to end -> results/paper/)
#   make test        -- the test suite
# Both create .venv (Python >= 3.11) and install the package with its pinned ranges.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test lint bench browser clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/mobman reproduce --out results/paper

browser:
	@if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null) \
	  || echo "warning: could not install chromium; browser tests will be skipped"; \
	fi

test: $(STAMP) browser
	$(BIN)/ruff check mobman_pin controllers tests benchmarks
	$(BIN)/python -m pytest tests

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_model.py
	$(BIN)/python benchmarks/bench_simulation.py

clean:
	rm -rf $(VENV) results
