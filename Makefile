# RoadAhead: set-up, tests and the demo. `make test` and `make demo` work on a fresh clone.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv kernels node browser lint lint-js test test-fast demo bench accuracy clean

venv: $(STAMP)

# The estimator's compiled kernels (estimator/_c) rebuilt in place when their sources changed (pip's
# editable install builds them once; setuptools skips what is up to date).
kernels: venv
	$(BIN)/python -W ignore -c "from setuptools import setup; setup()" -q build_ext --inplace

$(STAMP): pyproject.toml
	@$(PYTHON) -c "import sys; sys.exit(sys.version_info < (3, 11))" >/dev/null 2>&1 || \
	  { echo "make: $(PYTHON) not found or older than 3.11 (Python 3.11 or newer is required)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,sim]"
	@touch $(STAMP)

# The map page's browser libraries (Leaflet), from the npm registry as package-lock.json pins them;
# served from node_modules by the app (app/map/router.py), never committed. The devDependencies
# (the JS linter) come along.
NODE_STAMP := node_modules/.installed

node: $(NODE_STAMP)

$(NODE_STAMP): package.json package-lock.json
	@command -v npm >/dev/null 2>&1 || { echo "make: npm not found (Node.js is needed to install the map's Leaflet)"; exit 1; }
	npm ci --ignore-scripts --no-audit --no-fund
	@touch $(NODE_STAMP)

# The Python under ruff (pyproject.toml [tool.ruff]) and mypy ([tool.mypy]: app, estimator, roadahead_sim), from the venv.
lint: venv
	$(BIN)/ruff check .
	$(BIN)/mypy

# The map's JavaScript (app/map/static) under ESLint, as eslint.config.js configures it; no warning passes.
lint-js: node
	node_modules/.bin/eslint --max-warnings 0 .

# A real headless Chromium for the map's browser tests (Debian's package; Playwright drives it).
browser:
	@test -x /usr/bin/chromium || { SUDO=$$(test "$$(id -u)" = 0 || echo sudo); \
	  $$SUDO apt-get update && $$SUDO apt-get install -y chromium; }

test: venv kernels node browser
	$(BIN)/python -m pytest -q

# Unit and contract tests only (no live servers, brokers, browser or long accuracy runs), e.g. on
# another Python: make test-fast PYTHON=python3.13 VENV=.venv-py3.13
test-fast: venv kernels node
	$(BIN)/python -m pytest -q -m "not slow and not integration"

# The embedded service on 127.0.0.1:8000 with a simulated fleet driven through it over HTTP;
# prints the map URL and a viewer token, and keeps serving until Ctrl-C.
demo: venv kernels node
	$(BIN)/roadahead demo --host 127.0.0.1 --port 8000

bench: venv kernels
	$(BIN)/python benchmarks/bench_chain.py

accuracy: venv kernels
	$(BIN)/python benchmarks/accuracy_table.py

clean:
	rm -rf $(VENV) out .pytest_cache node_modules
