PYTHON ?= python

.PHONY: install test lint format train-ip

install:
	$(PYTHON) -m pip install -e ".[tests]"

test: install
	$(PYTHON) -m pytest -q tests

lint:
	ruff check sb3_criticpi2 tests benchmarks

format:
	ruff format sb3_criticpi2 tests benchmarks

train-ip: install
	$(PYTHON) -m sb3_criticpi2.quickstart --env InvertedPendulum-v5 --n-timesteps 5000 --output runs/quickstart
