# The checks of `make test` before each commit: `pip install pre-commit && pre-commit install`.
# Local hooks run the tools of the project's own environment (.venv, made by `make test`), so the
# versions are the ones CI uses.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: .venv/bin/mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: layers
        name: layer contracts (tests/test_layers.py)
        entry: .venv/bin/python -m pytest -q -p no:cacheprovider tests/test_layers.py
        language: system
        types: [python]
        pass_filenames: false
