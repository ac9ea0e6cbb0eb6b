# navd: make demo | make test | make lint | make bench
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint unit bench clean

# (re)create the venv when it is missing or older than pyproject.toml
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,tools]'
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/navd demo

lint: $(STAMP)
	$(BIN)/ruff check navd drivers tests bench
	$(BIN)/mypy

unit: $(STAMP)
	$(BIN)/python -m pytest -q

test: lint unit

# every script that prints a figure the README quotes (bench/dolfyn_golden.py makes test
# oracles in its own venv; bench/_rig.py is a helper)
BENCHES := bench_drivers geodesy_speed flat_vs_ecef seawater_vs_gsw bench_simulate \
	accuracy replay timer_jitter wakeup_cost latency load memory fuzz faults

bench: $(STAMP)
	@for b in $(BENCHES); do echo "== bench/$$b.py"; $(BIN)/python bench/$$b.py || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .mypy_cache .ruff_cache
