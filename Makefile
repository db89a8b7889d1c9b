# Two commands on a fresh machine:  make demo  and  make test
PYTHON ?= python3
VENV ?= .venv
BIN = $(VENV)/bin

.PHONY: demo test lint bench validate docs

$(BIN)/emps: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

# The built-in default case (2D dam break, Martin & Moyce geometry), its
# snapshot and its surge front against the experiment.
demo: $(BIN)/emps
	$(BIN)/emps run
	$(BIN)/python experiments/dam_break/plot_run.py runs/dam_break_2d/run.h5

test: $(BIN)/emps
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=15

lint: $(BIN)/emps
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

validate: $(BIN)/emps
	$(BIN)/python experiments/dam_break/validate.py
	$(BIN)/python experiments/hydrostatic/hydrostatic.py

bench: $(BIN)/emps
	$(BIN)/python experiments/bench/bench.py

# the documentation site into site/ (warnings are errors)
docs: $(BIN)/emps
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict
