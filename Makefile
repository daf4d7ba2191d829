PYTHON ?= python
# Extra quickstart flags for train-ip, e.g. make train-ip QUICKSTART_ARGS="--verbose 1"
QUICKSTART_ARGS ?=

.PHONY: install test lint format train-ip wheel-test constraints docs

install:
	$(PYTHON) -m pip install -e ".[tests]"

test: install
	$(PYTHON) -m pytest -q tests

lint:
	ruff check sb3_criticpi2 tests benchmarks

format:
	ruff format sb3_criticpi2 tests benchmarks

train-ip: install
	$(PYTHON) -m sb3_criticpi2.quickstart --env InvertedPendulum-v5 --n-timesteps 10000 --output runs/quickstart $(QUICKSTART_ARGS)

# Build the wheel, install it in a fresh venv and run quickstart and train from an empty folder.
wheel-test:
	PYTHON=$(PYTHON) bash .ci/wheel-test

# The versions of the environment the suite passed in (run after make test and make docs).
constraints:
	( echo "# The versions the test suite last passed with ($$(date -u +%F), $$($(PYTHON) --version))."; \
	  echo "# Reproduce the published figures: pip install torch==2.13.0 && pip install -c constraints.txt -e \".[tests,docs,ray]\""; \
	  $(PYTHON) -m pip freeze --exclude-editable | grep -v '^sb3-criticpi2' ) > constraints.txt

# The documentation site (Sphinx, warnings as errors) in docs/_build/html.
docs:
	$(PYTHON) -m pip install -e ".[docs]"
	$(PYTHON) -m sphinx -W --keep-going -b html docs docs/_build/html
