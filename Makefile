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
.PHONY: help venv test test-slow test-browser test-gpu test-all train-airplanes train-chairs train-tables train-cars \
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

test: $(STAMP) ## Run the default test suite (fast tests)
	$(PY) -m pytest -q

test-slow: $(STAMP) ## Run the slow tests only
	$(PY) -m pytest -q -m slow

test-browser: $(STAMP) ## Run the browser end-to-end tests only (needs Debian's chromium)
	$(PY) -m pytest -q -m browser

test-gpu: $(STAMP) ## Run the CUDA tests only (the tiny pipeline on the GPU, bf16; they skip without CUDA)
	$(PY) -m pytest -q -rs -m gpu

config-docs: $(STAMP) ## Regenerate docs/config.md, the reference of every config key
	$(PY) -m experiments.config_reference

editor: $(STAMP) ## Start the browser editor on a run (RUN=runs/airplanes)
	$(PY) -m experiments.cli editor $(or $(RUN),runs/airplanes) $(ARGS)

test-all: $(STAMP) ## Run every test, slow ones included
	$(PY) -m pytest -q -m ""

prepare-airplanes: $(STAMP) ## Prepare the procedural airplane samples (cache only)
	$(PY) -m experiments.cli prepare experiments/airplanes.yaml $(ARGS)

train-airplanes: $(STAMP) ## Whole pipeline on procedural airplanes, cpu preset (ARGS="key=value ...")
	$(PY) -m experiments.cli train experiments/airplanes.yaml $(ARGS)

# Chairs' thin legs grow with autoencoder steps (AMD: leg IoU 0.48 / 0.50 at 1496 / 1969 steps on one set of stages
# 1-4, docs/experiments/train-chairs-cpu.md), so the cpu run gives the autoencoder 26 minutes instead of 13 (the YAML stays
# preset-neutral).
train-chairs: $(STAMP) ## Whole pipeline on procedural chairs (autoencoder 26 minutes)
	$(PY) -m experiments.cli train experiments/chairs.yaml autoencoder.max_minutes=26 $(ARGS)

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

# ---- analysis: ablations, sweeps, report (experiments/ablations.py, experiments/sweep.py, experiments/report.py)
.PHONY: ablations-airplanes ablations-paper-decoder sweep-airplanes report
REPORT_RUNS ?= runs/airplanes
REPORT_OUT ?= runs/report.md

# The paper ablates its complete loss: the cpu preset plus L_d (in its relative form, which keeps the style
# alive) weighted as L_ind, as the paper weights them alike (at a tenth of that, L_d is ~1% of the loss and the
# failures it drives, no residual's and no style penalty's, do not show: docs/experiments/ablations-airplanes.md), each run 1100 autoencoder
# steps whatever its speed, so the ablation that drops a costly loss does not win steps. Stages 1-4 come from
# runs/airplanes when `make train-airplanes` made it; the no_d run is the cpu preset's own loss at the same
# steps.
# Each named failure's test gets the draws to tell it from the spread: 128 random shifts re-encoded, 16 x 16
# small handle steps checked for topology changes, 16 shapes swapped in pairs, the 45 held-out shapes warped with
# their handles 4 times each (does the style stay?), all paired with the complete loss's.
# The studies' tables were measured with the re-projection's 20-step handle fit (the cpu preset's before it took
# 10): kept, so `make ablations-*` reproduces and reuses them.
ABLATION_DRAWS ?= evaluation.n_edit_trials=128 evaluation.ablation_topology_shapes=16 \
	evaluation.ablation_topology_steps=16 evaluation.ablation_swap_shapes=16 evaluation.ablation_style_shapes=45 \
	network.encode_fit_steps=20
RELATIVE_L_D = losses.use_d=true losses.d_relative=true
COMPLETE_LOSS ?= $(RELATIVE_L_D) losses.lambda_d=10
ABLATION_STUDY ?= name=airplanes-all_losses shared_run=runs/airplanes $(COMPLETE_LOSS) \
	autoencoder.max_steps=1100 autoencoder.max_minutes=null autoencoder.milestones_time_fraction=null $(ABLATION_DRAWS)

ablations-airplanes: $(STAMP) ## The complete loss + the paper's 4 ablations on airplanes (5 runs, stages 1-4 shared)
	$(PY) -m experiments.cli ablations experiments/airplanes.yaml $(ABLATION_STUDY) $(ARGS)

# The same study on the paper's decoder (the MLP reads the handles, no warp), where the named failures can show:
# 800 steps per run, the lr drop and the weight average from step 600, protocol 1b left out, L_d at 1 as its
# table in docs/experiments/ablations-paper-decoder.md was measured.
ABLATION_PAPER_DECODER ?= name=airplanes-paper_decoder shared_run=runs/airplanes $(RELATIVE_L_D) losses.lambda_d=1 \
	autoencoder.max_steps=800 autoencoder.max_minutes=null autoencoder.milestones_time_fraction=null \
	autoencoder.optim.lr_drop_epoch=600 autoencoder.ema_start_step=600 \
	network.decoder_handle_warp=false network.decoder_handle_input=true evaluation.uniqueness_group=0 $(ABLATION_DRAWS)

ablations-paper-decoder: $(STAMP) ## The ablation study on the paper's decoder (5 runs of 800 steps, stages 1-4 shared)
	$(PY) -m experiments.cli ablations experiments/airplanes.yaml $(ABLATION_PAPER_DECODER) $(ARGS)

sweep-airplanes: $(STAMP) ## Small lambda sweep on airplanes (4 trials, stages 1-4 shared; about an hour)
	$(PY) -m experiments.cli sweep experiments/sweeps/airplanes_lambdas.yaml $(ARGS)

report: $(STAMP) ## Markdown/PNG comparison report of REPORT_RUNS (default runs/airplanes) into REPORT_OUT
	$(PY) -m experiments.cli report $(REPORT_RUNS) --out $(REPORT_OUT) $(ARGS)
