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
	$(BIN)/python -m pip install -q -e ".[dev,dask,pandapower,parquet]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/lvmg-design analyze problems/paper_test_microgrid.yaml
	$(BIN)/lvmg-design check problems/parametric_two_dg.yaml
	$(BIN)/lvmg-design sweep problems/parametric_two_dg.yaml --param 'dgs.*.coupling.Z' --from 0.05 --to 1 --steps 40 --log --report default
	$(BIN)/lvmg-design analyze problems/paper_test_microgrid.yaml --model network-dynamic
	$(BIN)/lvmg-design check problems/paper_detailed.yaml --model detailed
	$(BIN)/lvmg-design check problems/fleet_1000_classes.yaml --model network-dynamic
	$(BIN)/lvmg-design study problems/paper_tolerance_study.yaml --samples 10000 --seed 1
	$(BIN)/lvmg-design min-Z problems/paper_min_z.yaml --report default

lint: $(STAMP)
	$(BIN)/ruff check lvmg_design tests benchmarks

test: $(STAMP) lint
	MPLBACKEND=Agg $(BIN)/python -m pytest

bench: $(STAMP)
	@for f in benchmarks/bench_*.py; do echo "== $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
