# RoadAhead: set-up, tests and the demo. `make test` and `make demo` work on a fresh clone.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv test demo bench accuracy clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found (Python 3.11 is required)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	@touch $(STAMP)

test: venv
	$(BIN)/python -m pytest -q

# The offline demo of the estimator until the service lands (issue 3): simulate a fleet's
# drives over roads of several classes, then classify them with `roadahead process`.
demo: venv
	@mkdir -p out/demo
	$(BIN)/roadahead example-model out/demo/model.json
	@for c in B C D; do \
	  $(BIN)/roadahead simulate out/demo/drive-$$c.npz --class $$c --speed-mps 20 --sample-rate-hz 500 --length-m 1500 --seed 1 >/dev/null && \
	  echo "== simulated class $$c road, estimated:" && \
	  $(BIN)/roadahead process --model out/demo/model.json out/demo/drive-$$c.npz | head -6; \
	done

bench: venv
	$(BIN)/python benchmarks/bench_chain.py

accuracy: venv
	$(BIN)/python benchmarks/accuracy_table.py

clean:
	rm -rf $(VENV) out .pytest_cache
