# pre-commit hooks (https://pre-commit.com): `pip install pre-commit && pre-commit install`.
# Local hooks run the project's own ruff from .venv (`make venv` first), so the
# hook and `make test` check exactly the same rules, offline.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check (the rules `make test` enforces)
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
