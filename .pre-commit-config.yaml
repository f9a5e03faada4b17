# pre-commit hooks (https://pre-commit.com): `pip install pre-commit && pre-commit install` in the
# project's virtual environment (.venv, made by ./test); see docs/development.md.
# Every hook is local: it runs the tools of the active environment (the versions pinned by the
# dev extra and constraints.txt, the same as CI's), so nothing is downloaded at commit time.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (the whole package, as CI)
        entry: mypy
        language: system
        types: [python]
        files: ^cartpole_lab/
        pass_filenames: false
      - id: trailing-whitespace
        name: no trailing whitespace
        entry: '[ \t]+$'
        language: pygrep
        types: [text]
        exclude: ^(report/|benchmarks/RESULTS\.md$)
      - id: merge-conflict-markers
        name: no merge-conflict markers
        entry: '^(<<<<<<< |=======$|>>>>>>> )'
        language: pygrep
        types: [text]
