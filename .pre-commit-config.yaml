# Optional: `pip install pre-commit && pre-commit install` runs these on every commit. The rev is the ruff that
# pyproject.toml's test extra pins (`make lint` and CI use that one).
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
