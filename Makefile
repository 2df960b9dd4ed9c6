# Two entry points, both self-contained on a machine with only Python:
#   make demo  - create .venv, install, run the main job on the built-in default
#   make test  - create .venv, install (with test extras), run the tests
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint venv bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

venv: $(STAMP)

# reports/demo/ holds only the demo's own outputs, so each `make demo` regenerates it
# (`workbench demo` itself refuses to overwrite without --force).
demo: $(STAMP)
	$(BIN)/workbench demo --force $(DEMO_ARGS)

test: lint
	$(BIN)/python -m pytest -n 2 -q

# the static checks (configured in pyproject.toml), run first by `make test`
lint: $(STAMP)
	$(BIN)/ruff check workbench tests benchmarks
	$(BIN)/mypy

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info
