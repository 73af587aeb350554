# The two commands of the README: `make demo` and `make test`.
# Each creates .venv from pyproject.toml if needed; nothing is installed by hand.
# `make demo` installs the package alone (what the main job needs); `make test`
# adds the [test] extra (test tools, Ray). Each install has its own stamp, named
# by the hash of pyproject.toml, so that one never undoes or repeats the other.
# The base install also compiles every numba kernel into numba's cache
# (`python -m bcirl.precompile`, about 20 s once), so that no run after it
# compiles.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
HASH := $(shell cat pyproject.toml | md5sum | cut -c1-12)
STAMP := $(VENV)/.installed-base-$(HASH)
TEST_STAMP := $(VENV)/.installed-test-$(HASH)

.PHONY: demo test lint bench bench-peer clean venv

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e .
	$(BIN)/python -m bcirl.precompile
	rm -f $(VENV)/.installed-base-*
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[test]'
	rm -f $(VENV)/.installed-test-*
	touch $(TEST_STAMP)

venv: $(STAMP)

demo: $(STAMP)
	@if [ -e results/driving-sumo/summary.json ]; then \
	  echo "results/driving-sumo is finished (see report.md); remove it to run again"; \
	else \
	  $(BIN)/bcirl reproduce driving-sumo --out results/driving-sumo; \
	fi

test: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q

lint: $(TEST_STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

bench: $(STAMP)
	$(BIN)/bcirl bench

# imitation's MCE functions against the kernels, in .venv-peer: imitation needs
# gymnasium 0.29, highway-env 1.x, so the toolkit goes in without its simulators
PEER := .venv-peer/bin
bench-peer:
	test -x $(PEER)/python || $(PYTHON) -m venv .venv-peer
	$(PEER)/python -m pip install --quiet --upgrade pip
	$(PEER)/python -m pip install --quiet imitation $$($(PEER)/python benchmarks/peer.py --requirements)
	$(PEER)/python -m pip install --quiet --no-deps -e .
	NUMBA_CACHE_DIR=.venv-peer/numba-cache $(PEER)/python benchmarks/peer.py

clean:
	rm -rf $(VENV) .venv-peer results build *.egg-info
