# The two entry points of the README: `make reproduce` and `make test`. Both build .venv first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: reproduce test lint typecheck venv bench imitation-venv bench-imitation clean

venv: $(STAMP)

# EXTRAS: the optional dependencies installed with the tests' (CI adds ray, for the Ray cluster test).
EXTRAS ?= dev

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[$(EXTRAS)]"
	touch $(STAMP)

reproduce: $(STAMP)
	$(BIN)/irldrive reproduce

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

typecheck: $(STAMP)
	$(BIN)/pyrefly check --python-interpreter-path $(BIN)/python

test: lint typecheck
	$(BIN)/python -m pytest -n 2 --dist loadfile

# The peers of the benchmarks (highway-env, EnvPool, Stable-Baselines3 with a CPU PyTorch).
bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[dev,bench]"
	$(BIN)/python benchmarks/sim_speed.py

# The imitation peer (benchmarks/imitation_peer.py) in its own environment: imitation 1.0 pins
# gymnasium 0.29 and Stable-Baselines3 2.2. BENCH_ARGS: the script's options (e.g. --quick).
IMITATION_VENV := .venv-imitation
IMITATION_STAMP := $(IMITATION_VENV)/.installed
BENCH_ARGS ?=

$(IMITATION_STAMP): pyproject.toml benchmarks/requirements-imitation.txt
	$(PYTHON) -m venv $(IMITATION_VENV)
	$(IMITATION_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(IMITATION_VENV)/bin/python -m pip install --quiet -r benchmarks/requirements-imitation.txt -e .
	# gymnasium[classic-control] brings pygame, whose files are also pygame-ce's (irldrive's): keep pygame-ce.
	$(IMITATION_VENV)/bin/python -m pip uninstall --quiet --yes pygame
	$(IMITATION_VENV)/bin/python -m pip install --quiet --force-reinstall --no-deps "pygame-ce>=2.5,<2.6"
	touch $(IMITATION_STAMP)

imitation-venv: $(IMITATION_STAMP)

bench-imitation: $(IMITATION_STAMP)
	IRLDRIVE_CPU_THREADS=1 OMP_NUM_THREADS=1 $(IMITATION_VENV)/bin/python benchmarks/imitation_peer.py $(BENCH_ARGS)

clean:
	rm -rf $(VENV) $(IMITATION_VENV) .pytest_cache .mypy_cache .ruff_cache
