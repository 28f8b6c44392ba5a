# The README's contract: `make reproduce` and `make test`. Both build .venv from
# pyproject.toml when it is missing or older than pyproject.toml.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
DOCS_STAMP := $(VENV)/.docs-stamp
OUT    ?= report
ARGS   ?=
# pytest-xdist workers for `make test` (CI has 2 cores).
TEST_WORKERS ?= 2

.PHONY: reproduce reproduce-quick test test-slow lint format bench docs venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,cluster,docs]'
	touch $(DOCS_STAMP)

reproduce: $(STAMP)
	$(VENV)/bin/workbench reproduce --out $(OUT) $(ARGS)

reproduce-quick: $(STAMP)
	$(VENV)/bin/workbench reproduce --out $(OUT) --quick $(ARGS)

# Lint first (seconds), then the tests, the docstring examples and the gallery.
test: $(STAMP) lint
	$(PY) -m pytest -n $(TEST_WORKERS) $(ARGS)

test-slow: $(STAMP)
	$(PY) -m pytest -m slow $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

# One-time whole-tree formatting: only after the coordination board says FORMAT: go.
format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --select I --fix .

bench: $(STAMP)
	$(PY) -m benchmarks $(ARGS)

# API reference + gallery (Sphinx, numpydoc, sphinx-gallery), warnings are errors.
docs: $(DOCS_STAMP)
	$(VENV)/bin/sphinx-build -W --keep-going -q -b html docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .hypothesis docs/_build docs/auto_examples docs/api/generated
