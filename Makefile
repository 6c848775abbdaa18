# The two Quick-start targets (run, test) bootstrap .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= out

.PHONY: run test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The farm on this machine (embedded Redis, API + dashboard, one worker per core); submits the
# demo scene through the API, downloads the image, keeps serving until Ctrl-C.
# `make run RUN_FLAGS=--exit-when-done` stops once the job is done (for scripts).
run: $(STAMP)
	@mkdir -p $(OUT)
	$(BIN)/rayfarm up --data $(OUT)/farm --submit scenes/demo.json -o $(OUT)/demo.png $(RUN_FLAGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest -q

# Speed figures, each measured side by side in one run (results: docs/benchmarks.md)
bench: $(STAMP)
	$(BIN)/python bench/run.py
	$(BIN)/python bench/farm_bench.py
	$(BIN)/python bench/queue_bench.py

clean:
	rm -rf $(OUT) .pytest_cache
