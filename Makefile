# ftgn — run `make` (or `make help`) for the list of targets.
SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEMO ?= demo
DEMO_SCENES ?= 10000
DEMO_WORKERS ?= 2
# TWO_STAGE=1: the paper's two-stage recipe for ablate/table1 targets (row 1 first, then the
# rows with a temporal graph start from its VectorNet); their runs go to <folder>-two-stage.
TWO_STAGE ?= 0
STAGED := $(if $(filter 1,$(TWO_STAGE)),-two-stage)
STAGE_FLAG := $(if $(STAGED),--two-stage)

.PHONY: help setup links docs demo ablate table1 table1-dense table1-two-stage bench-kernels test test-fast check lint typecheck format bench bench-growth gpu-check clean

help: ## Show this help.
	@grep -E '^[a-zA-Z0-9_-]+:.*?## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*?## "}; {printf "  \033[36m%-16s\033[0m %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# The CPU build of torch first: an unpinned torch would pull a multi-GB CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev,docs,ray,av2-conformance]'
	# av2 (Argoverse 2's reader and evaluator) is the reference of the AV2 conformance tests only:
	# its light imports come with the extra above, the package itself without its heavy deps.
	$(BIN)/python -m pip install -q --no-deps av2==0.3.6
	@touch $(STAMP)

setup: $(STAMP) ## Create .venv and install ftgn with its dev tools.

$(DEMO)/raw/.complete: | $(STAMP)
	$(BIN)/ftgn-prep synth $(DEMO)/raw --scenes $(DEMO_SCENES) --seed 0 --workers $(DEMO_WORKERS)
	@touch $@

demo: $(STAMP) $(DEMO)/raw/.complete ## Synthesize demo data, build + verify the cache, train FTGN (tg_residual) 200 steps on CPU, evaluate, render.
	$(BIN)/ftgn-prep build-cache $(DEMO)/raw --maps $(DEMO)/raw/map_files --cache $(DEMO)/cache --workers $(DEMO_WORKERS) --augment-variants 4
	$(BIN)/ftgn-prep stats --cache $(DEMO)/cache --png $(DEMO)/stats.png
	$(BIN)/ftgn-prep verify --cache $(DEMO)/cache
	$(BIN)/ftgn-prep render --cache $(DEMO)/cache --split val --scene 0 --out $(DEMO)/scene.png
	# A fixed number of steps (configs/demo.json: 200, 2 threads, float64), not minutes: the same
	# model, and the same table below, on any machine and CPU kind, however busy.
	$(BIN)/ftgn train --cache $(DEMO)/cache --out $(DEMO)/run --config configs/demo.json --val-max-scenes 500 --workers 0 --overwrite
	$(BIN)/ftgn eval --checkpoint $(DEMO)/run/last.pt --cache $(DEMO)/cache --split val
	$(BIN)/ftgn render --checkpoint $(DEMO)/run/last.pt --cache $(DEMO)/cache --scene 0 --out $(DEMO)/predictions.png
	@echo "demo: cache $(DEMO)/cache, scene $(DEMO)/scene.png, histograms $(DEMO)/stats.png, predictions $(DEMO)/predictions.png"

ablate: $(STAMP) ## Train and score the paper's Table 1 rows on the demo cache (run make demo first).
	$(BIN)/ftgn ablate --cache $(DEMO)/cache --out $(DEMO)/ablate$(STAGED) --config configs/ablate.json --max-steps 200 --workers 0 $(STAGE_FLAG)

DENSE ?= dense
DENSE_SCENES ?= 4000
RESULTS := results

table1: $(STAMP) ## Table 1 rows 1, 7 and 7-residual, 3 seeds each, 500 steps (configs/table1.json) on the demo cache, with intervals (run make demo first): results/table1_demo.json.
	$(BIN)/ftgn ablate --cache $(DEMO)/cache --out $(DEMO)/table1$(STAGED) --rows 1,7,7-residual --seeds 3 --reference 1 --config configs/table1.json --workers 0 $(STAGE_FLAG) --results $(RESULTS)/table1_demo$(STAGED).json

$(DENSE)/raw/.complete: | $(STAMP)
	$(BIN)/ftgn-prep synth $(DENSE)/raw --profile dense --scenes $(DENSE_SCENES) --seed 0 --workers $(DEMO_WORKERS)
	@touch $@

table1-dense: $(STAMP) $(DENSE)/raw/.complete ## make table1's runs (reused, or trained) scored on a dense-profile val split (synth --profile dense, 4,000 scenes): results/table1_dense.json.
	$(BIN)/ftgn-prep build-cache $(DENSE)/raw --maps $(DENSE)/raw/map_files --cache $(DENSE)/cache --workers $(DEMO_WORKERS) --augment-variants 4
	$(BIN)/ftgn ablate --cache $(DEMO)/cache --val-cache $(DENSE)/cache --out $(DEMO)/table1$(STAGED) --rows 1,7,7-residual --seeds 3 --reference 1 --config configs/table1.json --workers 0 $(STAGE_FLAG) --results $(RESULTS)/table1_dense$(STAGED).json

table1-two-stage: $(STAMP) ## make table1 with TWO_STAGE=1: the paper's pretrained-VectorNet recipe.
	$(MAKE) table1 TWO_STAGE=1

bench-kernels: $(STAMP) ## make demo's train + eval under every kernel setting of this machine, the cache rebuilt with every kernel lowered, the fp64 cost (run make demo first; ~60 min): results/demo_kernels.json.
	$(BIN)/python -m bench.demo_kernels --demo $(DEMO) --cost-steps 60 --train-on-rebuilt

test: $(STAMP) ## Run the whole test suite (what CI runs).
	$(BIN)/pytest -q

test-fast: $(STAMP) ## Unit tests only, about a minute: the suite without the tests marked slow.
	$(BIN)/pytest -q -m "not slow"

lint: $(STAMP) typecheck ## ruff lint and format check, mypy --strict, the import contracts (pyproject's importlinter).
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	cd .typecheck && PYTHONPATH=. ../$(BIN)/lint-imports ../pyproject.toml

# mypy cannot follow setuptools' package-dir mapping (pipeline/ -> ftgn.pipeline, ...), so it
# checks a tree of links laid out as the installed namespace.
TYPECHECK := .typecheck/ftgn
links:
	@mkdir -p $(TYPECHECK)
	@for d in pipeline modeling cli schemas; do ln -sfn ../../$$d $(TYPECHECK)/$$d; done
	@for f in ftgn/*.py; do ln -sfn ../../$$f $(TYPECHECK)/$$(basename $$f); done

typecheck: $(STAMP) links ## mypy --strict on every package (pipeline, modeling, cli, schemas) and the tests.
	MYPYPATH=.typecheck $(BIN)/mypy --config-file pyproject.toml $(TYPECHECK) tests

docs: $(STAMP) links ## Build the documentation site into site/ (mkdocs, warnings are errors); open site/index.html.
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

format: $(STAMP) ## Apply ruff formatting and safe fixes.
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

check: lint test ## Lint, then test.

bench: $(STAMP) ## Benchmarks (speed, size, memory) on generated demo data; prints tables.
	$(BIN)/python -m bench.run

bench-growth: $(STAMP) ## How cost grows with the data: ftgn-prep build-cache (1, 2 workers), verify, index, loader, views over 1k/10k/50k dense scenes, per scene (data kept in .bench/growth/; a rerun measures only what is missing): results/growth_dense.json.
	$(BIN)/python -m bench.growth_bench

# No $(STAMP): a GPU machine brings its own CUDA build of torch (setup installs the CPU one);
# GPU_PYTHON=python3 make gpu-check runs it with another interpreter.
GPU_PYTHON ?= $(BIN)/python
gpu-check: ## On a CUDA GPU, < 8 min: CUDA = CPU outputs at batch 1, one NCCL DDP step, steps/s + peak memory at batch 64/128 in fp32 and bf16, loader workers that keep it fed: results/gpu_check.json. Skips (exit 0) without a GPU.
	$(GPU_PYTHON) -m bench.gpu_check

clean: ## Remove demo outputs and caches (keeps .venv).
	rm -rf $(DEMO) .pytest_cache .ruff_cache .hypothesis
