# The two Quick-start targets (run, test) bootstrap .venv on first use.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# Two stamps: what running needs (the package), and that plus the test tools (the dev extra).
# A dev install satisfies run too; a run-only install does not satisfy test.
RUN_STAMP := $(VENV)/.installed-run
STAMP := $(VENV)/.installed-dev
DEPS := pyproject.toml setup.py tracer/native/kernel.c tracer/native/embree4.h tracer/native/scan.c \
	tracer/native/trace.c tracer/native/camera.c tracer/native/shade.c tracer/native/kernel.h \
	tracer/native/trace.h
OUT ?= out

.PHONY: run test lint browser bench clean fuzz

# pip install -e also compiles the hits stage (setup.py: tracer/native/kernel.c -> _kernel.so, in
# place; it fails naming the fix where there is no C compiler), so a kernel.c edit reinstalls.
# pip shows what it installs (no --quiet: a first install takes minutes, it should not look hung).
$(RUN_STAMP): $(DEPS)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	@echo "installing rayfarm and what it needs to run into $(VENV) (no test tools)..."
	$(BIN)/python -m pip install -e .
	touch $(RUN_STAMP)

$(STAMP): $(DEPS)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	@echo "installing rayfarm with its test tools (the dev extra) into $(VENV)..."
	$(BIN)/python -m pip install -e '.[dev]'
	touch $(STAMP) $(RUN_STAMP)

# The farm on this machine (embedded Redis, API + dashboard, one worker per core); submits the
# demo scene through the API, downloads the image, keeps serving until Ctrl-C.
# `make run RUN_FLAGS=--exit-when-done` stops once the job is done (for scripts).
run: $(RUN_STAMP)
	@mkdir -p $(OUT)
	$(BIN)/rayfarm up --data $(OUT)/farm --submit scenes/demo.json -o $(OUT)/demo.png $(RUN_FLAGS)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Debian's Chromium for the dashboard's browser tests (tests/service/dashboard/test_dashboard.py drives it with
# playwright-python from the dev extra; never `playwright install`). Installs it when root (CI).
browser:
	@if [ "$$(id -u)" = 0 ]; then \
		command -v chromium >/dev/null || (apt-get update && apt-get install -y chromium); \
	elif ! command -v chromium >/dev/null; then \
		echo "note: no chromium, so the dashboard's browser tests will be skipped;" \
		     "install it with: sudo apt-get install -y chromium (or run make test as root)"; \
	fi

test: lint browser
	$(BIN)/python -m pytest -q

# Longer fuzzing than make test's: the scene, NFF and upload parsers (hypothesis) and the API
# against its own /openapi.json (schemathesis). FUZZ_EXAMPLES per parser test; requests in all.
FUZZ_EXAMPLES ?= 20000
fuzz: $(STAMP)
	RAYFARM_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) SCHEMATHESIS_EXAMPLES=$(FUZZ_EXAMPLES) \
		$(BIN)/python -m pytest -q tests/tracer/test_fuzz_loaders.py \
		tests/service/test_fuzz_uploads.py tests/service/test_schemathesis.py

# Speed figures, each measured side by side in one run (results: docs/benchmarks.md)
bench: $(STAMP)
	$(BIN)/python bench/run.py
	$(BIN)/python bench/farm_bench.py
	$(BIN)/python bench/queue_bench.py

# SPD's seven classic scenes, rayfarm and POV-Ray side by side (bench/spd.py; docs/benchmarks.md).
.PHONY: bench-spd
bench-spd: $(STAMP)
	$(BIN)/python bench/spd.py

# Big worlds (issue 13): 600k spheres, 262k-524k triangles, a 1.1M-triangle mesh, 100k inline
# spheres, rayfarm and POV-Ray side by side (bench/scale.py; docs/benchmarks.md). Long: not part
# of make test. RAYFARM_BENCH_10M=1 adds the 10M-triangle bunny (one run each, minutes).
.PHONY: bench-scale
bench-scale: $(STAMP)
	$(BIN)/python bench/scale.py

# The farm past two cores, on paper (issue 15): 100, 300 and 1000 simulated workers (the real
# worker loop, tiles "rendered" as sleeps drawn from bench/data/seeds_tile_seconds.json) drive one
# private redis-server; Redis CPU and commands per tile, makespan against the ideal, and how many
# workers one Redis serves (bench/farm_sim.py; docs/benchmarks.md, docs/deploy.md). ~5 minutes.
# Time to image (issue 15): a progressive job against the plain one (the whole frame's time,
# bit-identity), and the cost probe's schedule and ETA against row order (docs/benchmarks.md).
.PHONY: bench-time
bench-time: $(STAMP)
	$(BIN)/python bench/progressive.py --full --rounds 2
	$(BIN)/python bench/schedule.py --width 1280 --height 960 --tile 64

.PHONY: bench-sim
bench-sim: $(STAMP)
	$(BIN)/python bench/farm_sim.py --json bench/results/farm_sim.json

# Many jobs through a real farm, all deleted: Redis must return to its baseline (bench/soak.py).
.PHONY: soak
soak: $(STAMP)
	$(BIN)/python bench/soak.py

clean:
	rm -rf $(OUT) .pytest_cache
