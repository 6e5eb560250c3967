# sb3-vib: `make demo` and `make test` create .venv if absent and install the package into it.
# torch is pinned once, in requirements/torch-cpu.txt (the CPU build, installed before anything asks for torch).

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml requirements/torch-cpu.txt
	$(BIN)/pip install --quiet -r requirements/torch-cpu.txt
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/python examples/quickstart.py

test: $(STAMP)
	$(BIN)/python -m pytest -q tests

lint: $(STAMP)
	$(BIN)/ruff check sb3_vib tests examples benchmarks
	$(BIN)/ruff format --check sb3_vib tests examples benchmarks

clean:
	rm -rf $(VENV) demo_output
