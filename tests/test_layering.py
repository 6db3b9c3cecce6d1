"""The estimator is usable on its own: it imports nothing from app (architecture.md)."""

import ast
from pathlib import Path

ESTIMATOR = Path(__file__).resolve().parents[1] / "estimator"


def test_estimator_imports_nothing_from_app():
    offenders = []
    for path in ESTIMATOR.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            offenders += [f"{path.name}: {n}" for n in names if n == "app" or n.startswith("app.")]
    assert not offenders
    assert len(list(ESTIMATOR.glob("*.py"))) >= 10
