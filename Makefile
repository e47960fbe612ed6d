# Latent shape editing: `make help` lists the targets.
# On first use every target bootstraps a local virtual environment in .venv.
# CUDA users: make train-airplanes TORCH="torch==2.13.0 --index-url <your CUDA wheel index>"

SHELL := /bin/bash
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH ?= torch==2.13.0
ARGS ?=
STAMP := $(VENV)/.installed

export WANDB_MODE ?= offline
export WANDB_SILENT ?= true

.DEFAULT_GOAL := help
.PHONY: help venv test test-slow test-browser test-gpu test-all lint format train-airplanes train-chairs train-tables train-cars \
        train-airplanes-paper train-chairs-paper \
        prepare-airplanes bench bench-prepare editor config-docs clean

help: ## List the targets
	@awk 'BEGIN {FS = ":.*## "} /^[a-zA-Z0-9_-]+:.*## / {printf "  \033[36m%-18s\033[0m %s\n", $$1, $$2}' $(MAKEFILE_LIST)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH)
	$(PY) -m pip install --quiet -e ".[test,editor]"
	@touch $(STAMP)

venv: $(STAMP) ## Create .venv and install the project (torch pinned by TORCH)

# pytest's options (pyproject.toml) deselect the slow tests and list every skip with its reason; -q ends with
# the counts (passed, skipped, deselected).
test: $(STAMP) ## Run the fast test suite (every test but the slow ones)
	$(PY) -m pytest -q

test-slow: $(STAMP) ## Run the slow tests only (two-process DDP, SIGKILL resume, concurrent prepares, deep fuzzing)
	$(PY) -m pytest -q -m slow

test-browser: $(STAMP) ## Run the browser end-to-end tests only (needs Debian's chromium: fails without it)
	SHAPE_EDIT_REQUIRE_BROWSER=1 $(PY) -m pytest -q -m browser

test-gpu: $(STAMP) ## Run the CUDA tests only (the tiny pipeline on the GPU, bf16; they skip without CUDA)
	$(PY) -m pytest -q -m gpu

config-docs: $(STAMP) ## Regenerate docs/config.md, the reference of every config key
	$(PY) -m experiments.config_reference

editor: $(STAMP) ## Start the browser editor on a run (RUN=runs/airplanes)
	$(PY) -m experiments.cli editor $(or $(RUN),runs/airplanes) $(ARGS)

test-all: $(STAMP) ## Run every test, slow ones included
	$(PY) -m pytest -q -m ""

lint: $(STAMP) ## Check lint and format with ruff (changes nothing)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: $(STAMP) ## Apply ruff's safe lint fixes, then format with ruff
	$(PY) -m ruff check --fix .
	$(PY) -m ruff format .

prepare-airplanes: $(STAMP) ## Prepare the procedural airplane samples (cache only)
	$(PY) -m experiments.cli prepare experiments/airplanes.yaml $(ARGS)

train-airplanes: $(STAMP) ## Whole pipeline on procedural airplanes, cpu preset (ARGS="key=value ...")
	$(PY) -m experiments.cli train experiments/airplanes.yaml $(ARGS)

train-chairs: $(STAMP) ## Whole pipeline on procedural chairs, cpu preset (its chairs variant: a 26-minute autoencoder)
	$(PY) -m experiments.cli train experiments/chairs.yaml $(ARGS)

train-airplanes-paper: $(STAMP) ## The paper's method at CPU sizes (preset paper-small) on procedural airplanes
	$(PY) -m experiments.cli train experiments/airplanes.yaml preset=paper-small name=airplanes-paper $(ARGS)

train-chairs-paper: $(STAMP) ## The paper's method at CPU sizes (preset paper-small) on procedural chairs
	$(PY) -m experiments.cli train experiments/chairs.yaml preset=paper-small name=chairs-paper $(ARGS)

train-tables: $(STAMP) ## Whole pipeline on procedural tables
	$(PY) -m experiments.cli train experiments/tables.yaml $(ARGS)

train-cars: $(STAMP) ## Whole pipeline on procedural cars
	$(PY) -m experiments.cli train experiments/cars.yaml $(ARGS)

bench-prepare: $(STAMP) ## Benchmark SDF sample preparation (shapes/s)
	$(PY) bench/bench_prepare.py

BENCH_SITE := .bench-site
$(BENCH_SITE)/.installed:
	$(PY) -m pip install --quiet -e ".[bench]"
	-$(PY) -m pip install --quiet --no-deps --target $(BENCH_SITE) mesh-to-sdf pyrender PyOpenGL freetype-py "pyglet<2"
	@mkdir -p $(BENCH_SITE) && touch $@

bench: $(STAMP) $(BENCH_SITE)/.installed ## Run every benchmark (prints measured ratios side by side)
	$(PY) bench/bench_prepare.py
	$(PY) bench/bench_extraction.py
	$(PY) bench/bench_decoder.py
	$(PY) bench/bench_training.py
	$(PY) bench/bench_sdf.py --extra-site $(BENCH_SITE)

clean: ## Remove runs, caches and the virtual environment
	rm -rf runs data_cache $(VENV) $(BENCH_SITE)

# ---- analysis: the ladder, ablations, sweeps, report, results (studies: experiments/configs/studies/)
.PHONY: ladder-airplanes ablations-airplanes ablations-paper-decoder sweep-airplanes report results
REPORT_RUNS ?= runs/airplanes
REPORT_OUT ?= runs/report.md

ladder-airplanes: $(STAMP) ## From preset paper-small to cpu, one variant per row, same steps and seed (docs/experiments/ladder.md)
	$(PY) -m experiments.cli ladder experiments/airplanes.yaml --doc docs/experiments/ladder.md $(ARGS)

ablations-airplanes: $(STAMP) ## The cpu preset's complete loss + the paper's 4 ablations on airplanes (5 runs, stages 1-4 shared)
	$(PY) -m experiments.cli ablations experiments/airplanes.yaml +studies/ablations-airplanes $(ARGS)

ablations-paper-decoder: $(STAMP) ## The ablation study on the paper's decoder (handles read by the MLP, no warp)
	$(PY) -m experiments.cli ablations experiments/airplanes.yaml +studies/ablations-paper-decoder $(ARGS)

sweep-airplanes: $(STAMP) ## lambda_1..lambda_5 one at a time, x0.3 and x3 (stages 1-4 shared)
	$(PY) -m experiments.cli sweep experiments/sweeps/airplanes_lambdas.yaml $(ARGS)

report: $(STAMP) ## Markdown/PNG comparison report of REPORT_RUNS (default runs/airplanes) into REPORT_OUT
	$(PY) -m experiments.cli report $(REPORT_RUNS) --out $(REPORT_OUT) $(ARGS)

results: $(STAMP) ## Regenerate the README's results table from the runs' metrics.json
	$(PY) -m experiments.cli results $(ARGS)
