# The checks .ci/run makes before the tests, as pre-commit hooks (`pre-commit install`), with the
# tools of the project's own environment (`language: system`: the lock's ruff and mypy, no download).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check
        language: system
        types: [python]
      - id: mypy
        name: mypy (the package, as configured in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
