# The fast half of `make check`, before each commit: `make venv`, then `.venv/bin/pre-commit
# install`. Local hooks only: they run the pinned tools of .venv, nothing is fetched.
# (The types and the tests are the slow half: `make typecheck test`, or `make check`.)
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
      - id: import-contracts
        name: import contracts (lint-imports)
        entry: .venv/bin/lint-imports
        language: system
        types: [python]
        pass_filenames: false
