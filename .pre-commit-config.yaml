# pip install -e ".[dev]" && pre-commit install   (then on every commit; or: pre-commit run -a)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7  # the same ruff as the `lint` extra in pyproject.toml, which CI runs
    hooks:
      - id: ruff
        args: [--fix]
      - id: ruff-format
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v5.0.0
    hooks:
      - id: end-of-file-fixer
        exclude: ^benchmarks/results/  # written by the benchmarks, as json.dump leaves them
      - id: trailing-whitespace
        args: [--markdown-linebreak-ext=md]
      - id: check-yaml
      - id: check-toml
