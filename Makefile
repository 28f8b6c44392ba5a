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

.PHONY: reproduce reproduce-quick check-report check-docs test test-slow lint format format-check bench docs \
        venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,cluster,docs]'
	touch $(DOCS_STAMP)

# Every problem, the report in $(OUT)/, then where the time went.
reproduce: $(STAMP)
	$(VENV)/bin/workbench reproduce --out $(OUT) $(ARGS)
	@$(PY) -m workbench.reporting.timings $(OUT)

reproduce-quick: $(STAMP)
	$(VENV)/bin/workbench reproduce --out $(OUT) --quick $(ARGS)
	@$(PY) -m workbench.reporting.timings $(OUT)

# Render $(OUT)/index.html in headless Chromium (Debian: apt-get install chromium); fails on a
# broken image or a console error, and leaves a screenshot in $(OUT)/screenshot.png.
check-report: $(STAMP)
	$(PY) -m workbench.reporting.browser_check $(OUT)/index.html --screenshot $(OUT)/screenshot.png

# Lint first (seconds), then the tests, the docstring examples and the gallery.
test: $(STAMP) lint
	$(PY) -m pytest -n $(TEST_WORKERS) $(ARGS)

test-slow: $(STAMP)
	$(PY) -m pytest -m slow $(ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# Format the tree the way `make lint` checks it (code, then import order).
format: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --select I --fix .

format-check: $(STAMP)
	$(VENV)/bin/ruff format --check .

bench: $(STAMP)
	$(PY) -m benchmarks $(ARGS)

# API reference + gallery (Sphinx, numpydoc, sphinx-gallery), warnings are errors.  The build
# also fails when a page it wrote needs the network or (with Chromium) shows a formula untypeset.
docs: $(DOCS_STAMP)
	$(VENV)/bin/sphinx-build -W --keep-going -q -b html docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

# The same render check over every page in docs/_build/html (Chromium needed).
check-docs: $(DOCS_STAMP)
	$(PY) -m workbench.reporting.browser_check --docs docs/_build/html

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .hypothesis docs/_build docs/auto_examples docs/api/generated
