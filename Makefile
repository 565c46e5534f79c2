# Two commands for a newcomer: `make run` (the main job) and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-product test-lab bench lint clean constraints

# constraints.txt pins every package of the project's own installs (torch: the CPU build that lies on this project's
# machines; PyPI's default is CUDA), so that every machine and CI install the same; `make constraints` writes it.
# lab/ (the studies' helpers, advdrive_lab) goes in after the package, without dependencies: it needs only advdrive.
$(STAMP): pyproject.toml constraints.txt lab/pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,test]' -c constraints.txt
	$(BIN)/python -m pip install -q --no-deps -e ./lab
	$(BIN)/python -m advdrive.envs.warmup  # numba's kernels, compiled once here, not by every process at its first step
	touch $(STAMP)

# `make constraints`: constraints.txt from what .venv holds now (pip freeze without advdrive and advdrive-lab, pip
# left out, local version labels dropped: torch 2.13.0+cpu is pinned as torch==2.13.0); users keep pyproject's ranges.
# The venv already matches what it writes, so its stamp is renewed rather than reinstalling.
constraints: $(STAMP)
	$(BIN)/python -m pip freeze --all --exclude-editable --exclude pip --exclude advdrive --exclude advdrive-lab \
	  > constraints.txt.new
	{ grep '^#' constraints.txt; sed -E 's/^([^=]+==[^+]+)\+.*$$/\1/' constraints.txt.new; } > constraints.txt.tmp
	mv constraints.txt.tmp constraints.txt
	rm constraints.txt.new
	touch $(STAMP)

# `make run` writes only to outputs/ (ignored: git status stays clean): Table 1 from the shipped models and the
# planners on the models' published test episodes (minutes), then the quick training run that draws Figure 2.
run: $(STAMP)
	@echo "The answer: the confirmatory study's verdicts, rebuilt from its committed cells (results/confirm/issue36):"
	rm -rf outputs/confirm/issue36 && mkdir -p outputs/confirm && cp -R results/confirm/issue36 outputs/confirm/
	$(BIN)/advdrive claims protocols/issue36.json --out outputs/confirm/issue36
	$(BIN)/advdrive reproduce --pretrained
	$(BIN)/advdrive reproduce
	@echo "The paper's full protocol (10,000 training episodes per agent and seed, 1,000 test episodes; hours):"
	@echo "  $(BIN)/advdrive reproduce --full --seeds 10 --preset tuned   # to outputs/full/, runs in runs/"

# `make results` regenerates the committed results: the quick reproduce into results/, and the headline figures
# across the committed reproduce outputs of results/headline/.
.PHONY: results
results: $(STAMP)
	$(BIN)/advdrive reproduce --out results
	$(BIN)/advdrive figures robustness results/headline/interval8-p0 results/headline/interval8-p0.005 \
	  results/headline/interval8-p0.01 results/headline/interval8-p0.02 --out results/headline/robustness-interval8.png
	$(BIN)/advdrive figures robustness results/headline/interval8-p0 results/headline/interval8-p0.005 \
	  results/headline/interval8-p0.01 results/headline/interval8-p0.02 results/headline/interval1-trust-p0 \
	  results/headline/interval1-p0.005 results/headline/interval1-p0.01 results/headline/interval1-p0.02 \
	  --out results/headline/robustness-intervals.png
	$(BIN)/advdrive figures intervals results/headline/interval8-p0.01 results/headline/interval1-p0.01 \
	  --out results/headline/figure2-intervals-p0.01.png
	$(BIN)/advdrive figures intervals results/headline/interval8-p0 results/headline/interval1-trust-p0 \
	  --out results/headline/figure2-intervals-p0.png

# The product's suite first, then the studies' (lab/tests); both must pass.
test: $(STAMP)
	$(MAKE) --no-print-directory test-product
	$(MAKE) --no-print-directory test-lab

test-product: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup tests

test-lab: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 lab/tests

lint: $(STAMP)
	$(BIN)/ruff check .

# Peers (highway-env, EnvPool) get their own venv: highway-env's pygame-ce shadows pygame.
BENCH_VENV := .venv-bench
$(BENCH_VENV)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install -q --upgrade pip
	$(BENCH_VENV)/bin/python -m pip install -q -e '.[bench]' -c constraints.txt
	touch $@

bench: $(BENCH_VENV)/.installed
	$(BENCH_VENV)/bin/python benchmarks/sim_throughput.py

clean:
	rm -rf $(VENV) $(BENCH_VENV)
