# The two commands of the README: `make demo` and `make test`.
# Each creates .venv from pyproject.toml if needed; nothing is installed by hand.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | md5sum | cut -c1-12)

.PHONY: demo test lint bench clean venv

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	@if [ -e results/driving-sumo/summary.json ]; then \
	  echo "results/driving-sumo is finished (see report.md); remove it to run again"; \
	else \
	  $(BIN)/bcirl reproduce driving-sumo --out results/driving-sumo; \
	fi

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/bcirl bench

clean:
	rm -rf $(VENV) results build *.egg-info
