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

run: $(STAMP)
	@mkdir -p $(OUT)
	$(BIN)/rayfarm render scenes/demo.json -o $(OUT)/demo.png
	$(BIN)/rayfarm render scenes/demo.json -o $(OUT)/demo.exr --quiet
	@echo "Image written to $(OUT)/demo.png (8-bit sRGB) and $(OUT)/demo.exr (float32 linear)"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python bench/run.py

clean:
	rm -rf $(OUT) .pytest_cache
