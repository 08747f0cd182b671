# `pre-commit install` once (pip install pre-commit), then these run on every commit. All hooks are local: they
# use the tools of .venv (make venv), at the versions constraints.txt pins, and need no network.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (the whole repository)
        entry: .venv/bin/ruff check .
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy (all of particle_sim, setup.cfg)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
      - id: process-words
        name: no words of how the project was made (tools/check_words.py)
        entry: .venv/bin/python tools/check_words.py
        language: system
        pass_filenames: false
