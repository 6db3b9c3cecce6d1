# The same checks as `make lint` and `make lint-js` (and .ci/run), before each commit:
#   pip install pre-commit && pre-commit install
# Local hooks on the project's own tools (its .venv and node_modules, from `make venv node`), so that
# pre-commit fetches nothing and the versions are those pinned in pyproject.toml and package-lock.json.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (pyproject.toml [tool.ruff])
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (pyproject.toml [tool.mypy])
        entry: .venv/bin/mypy
        language: system
        types: [python]
        pass_filenames: false
      - id: eslint
        name: eslint (eslint.config.js)
        entry: node_modules/.bin/eslint --max-warnings 0
        language: system
        files: ^app/map/static/.*\.js$
