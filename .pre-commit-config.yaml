# Lint and format checks before each commit (the same ruff rules as `make lint`, from pyproject.toml).
# Set up once: .venv/bin/pre-commit install   (pre-commit is a dev dependency; `make` installs it)
# Run on everything: .venv/bin/pre-commit run --all-files
# The hooks are local so that pre-commit installs ruff from PyPI at the pinned version instead of
# cloning a hook repository; keep the pin at the ruff version `make lint` uses.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check (fixes what it can)
        entry: ruff check --fix --force-exclude
        language: python
        additional_dependencies: ["ruff==0.17.7"]
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: python
        additional_dependencies: ["ruff==0.17.7"]
        types_or: [python, pyi]
        require_serial: true
