# make demo: set up .venv and run the main jobs on problems/
# make test: set up .venv and run ruff and the whole test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/lvmg-design analyze problems/paper_test_microgrid.yaml
	$(BIN)/lvmg-design min-Z problems/paper_min_z.yaml

lint: $(STAMP)
	$(BIN)/ruff check lvmg_design tests benchmarks

test: $(STAMP) lint
	MPLBACKEND=Agg $(BIN)/python -m pytest

bench: $(STAMP)
	@for f in benchmarks/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
