# lmsel developer commands. Everything runs inside $(VENV), made by `make install`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
LMSEL := $(VENV)/bin/lmsel
JOBS ?= 2

.PHONY: install test lint format run baselines bench bench-episode bench-update clean

install:  ## create the virtual environment and install lmsel with its dev tools
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"

test:  ## the default test run (CI runs exactly this)
	$(PY) -m pytest -n $(JOBS) -q

lint:  ## ruff lint and format check
	$(VENV)/bin/ruff check lmsel tests benchmarks scripts
	$(VENV)/bin/ruff format --check lmsel tests benchmarks scripts

format:
	$(VENV)/bin/ruff check --fix lmsel tests benchmarks scripts
	$(VENV)/bin/ruff format lmsel tests benchmarks scripts

run:  ## the main job on built-in defaults: the heuristic baselines, paired
	$(LMSEL) evaluate --policy none,m-first,equidistant,random,all --episodes 200 --jobs $(JOBS)

baselines:  ## the README's baseline tables: 1000 episodes per task, N=50, M=10
	$(LMSEL) evaluate --task single-goal --policy none,all,m-first,equidistant,random \
		--landmarks 50 --capacity 10 --episodes 1000 --seed 0 --jobs $(JOBS) --out results/baselines.json
	$(LMSEL) evaluate --task round-trip --policy none,all,m-first,equidistant,random \
		--landmarks 50 --capacity 10 --episodes 1000 --seed 0 --jobs $(JOBS) \
		--out results/baselines-round-trip.json

bench: bench-episode bench-update

bench-episode:  ## median wall time of one single-goal episode, one core
	$(PY) benchmarks/bench_episode.py

bench-update:  ## observation-update cost against capacity, and filterpy's full-state UKF
	$(PY) benchmarks/bench_update.py

clean:
	rm -rf build dist *.egg-info .pytest_cache .ruff_cache
