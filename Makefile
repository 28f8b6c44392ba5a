# The README's contract: `make reproduce` and `make test`. Both build .venv from
# pyproject.toml when it is missing or older than pyproject.toml.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
OUT    ?= report
ARGS   ?=
# pytest-xdist workers for `make test` (CI has 2 cores).
TEST_WORKERS ?= 2

.PHONY: reproduce reproduce-quick test test-slow bench venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,cluster]'
	touch $(STAMP)

reproduce: $(STAMP)
	$(VENV)/bin/workbench reproduce --out $(OUT) $(ARGS)

reproduce-quick: $(STAMP)
	$(VENV)/bin/workbench reproduce --out $(OUT) --quick $(ARGS)

test: $(STAMP)
	$(PY) -m pytest -n $(TEST_WORKERS) $(ARGS)

test-slow: $(STAMP)
	$(PY) -m pytest -m slow $(ARGS)

bench: $(STAMP)
	$(PY) -m benchmarks $(ARGS)

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .hypothesis
