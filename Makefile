# Two commands for a newcomer: `make run` (the main job) and `make test`. Both set up .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench lint clean

# constraints.txt pins torch to the CPU build that lies on this project's machines (PyPI's default is CUDA).
$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]' -c constraints.txt
	$(BIN)/python -m advdrive.warmup  # numba's kernels, compiled once here, not by every process at its first step
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/advdrive reproduce

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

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
