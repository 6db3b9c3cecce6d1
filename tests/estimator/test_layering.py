"""The estimator is usable on its own: it imports nothing from app, nor the simulator (architecture.md).

The simulator (``roadahead_sim``) is the optional extra ``[sim]``: of the shipped packages only its
``dynamics`` module imports numba, so that everything else imports without the extra.
"""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ESTIMATOR = Path(__file__).resolve().parents[2] / "estimator"
ROOT = ESTIMATOR.parent
SIMULATOR = ROOT / "roadahead_sim"
#: The packages the wheel ships (pyproject.toml [tool.setuptools.packages.find]).
SHIPPED = ("app", "estimator", "roadahead_sim", "migrations")


def _absolute_imports(path: Path) -> list[str]:
    """Every module an import statement of ``path`` names absolutely (at module level or inside a function)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.append(node.module or "")
    return names


def _top(name: str) -> str:
    return name.split(".")[0]


def test_estimator_imports_nothing_from_app():
    offenders = [f"{path.name}: {n}" for path in ESTIMATOR.rglob("*.py") for n in _absolute_imports(path)
                 if _top(n) == "app"]
    assert not offenders
    assert len(list(ESTIMATOR.glob("*.py"))) >= 10


def test_estimator_imports_nothing_from_the_simulator():
    """The arrow points one way: roadahead_sim uses estimator (the car, the ISO 8608 table, the pipeline)."""
    offenders = [f"{path.name}: {n}" for path in ESTIMATOR.rglob("*.py") for n in _absolute_imports(path)
                 if _top(n) == "roadahead_sim"]
    assert not offenders
    # not vacuous: the simulator is there and does import the estimator
    assert any(_top(n) == "estimator" for path in SIMULATOR.glob("*.py") for n in _absolute_imports(path))


def test_the_simulator_imports_of_app_only_the_contract():
    """roadahead_sim writes v1 batches with the contract's names and rules, and needs no other part of the service."""
    app_imports = [(path.name, n) for path in SIMULATOR.glob("*.py") for n in _absolute_imports(path)
                   if _top(n) == "app"]
    offenders = [f"{name}: {n}" for name, n in app_imports if n != "app.contract" and not n.startswith("app.contract.")]
    assert not offenders, offenders
    assert ("writer.py", "app.contract.constants") in app_imports  # not vacuous: the writer takes the contract's


def test_only_the_simulators_dynamics_imports_numba():
    importers = sorted(str(path.relative_to(ROOT)) for package in SHIPPED for path in (ROOT / package).rglob("*.py")
                       if any(_top(n) == "numba" for n in _absolute_imports(path)))
    assert importers == ["roadahead_sim/dynamics.py"]


def test_estimator_imports_no_command_line_library():
    """The offline readers (estimator/io.py) raise their own error; the CLI turns it into its message."""
    offenders = [f"{path.name}: {n}" for path in ESTIMATOR.rglob("*.py") for n in _absolute_imports(path)
                 if _top(n) in ("typer", "click", "rich")]
    assert not offenders


# --------------------------------------------------------------------------- the CLI package
CLI = ESTIMATOR.parent / "app" / "cli"


def _cli_modules() -> dict[str, Path]:
    return {("app.cli" if p.stem == "__init__" else f"app.cli.{p.stem}"): p for p in sorted(CLI.glob("*.py"))}


def _cli_import_graph() -> dict[str, set[str]]:
    """Which app.cli module imports which (any import statement, at module level or inside a function)."""
    modules = _cli_modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.stem == "__init__" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                graph[name] |= {a.name for a in node.names if a.name in modules}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the module's package, one level up per extra dot
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
                for a in node.names:
                    target = f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                    if target in modules:
                        graph[name].add(target)
    return graph


def test_cli_modules_import_each_other_without_a_cycle():
    graph = _cli_import_graph()
    # the composition this test guards (not vacuous): the app is made of the two sets of commands
    assert {"app.cli.estimator_commands", "app.cli.service_commands"} <= graph["app.cli"]
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        for nxt in sorted(graph[node]):
            if nxt in path:
                cycles.append(" -> ".join(path[path.index(nxt):] + [nxt]))
            else:
                visit(nxt, path + [nxt])

    for start in graph:
        visit(start, [start])
    assert not cycles, cycles


@pytest.mark.parametrize("module", sorted(_cli_modules()))
def test_each_cli_module_imports_in_a_fresh_interpreter(module):
    root = ESTIMATOR.parent
    out = subprocess.run([sys.executable, "-c", f"import {module}"], cwd=root, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(root)), timeout=120, check=False)
    assert out.returncode == 0, out.stderr


# --------------------------------------------------------------------------- the v1 contract
CONTRACT = ESTIMATOR.parent / "app" / "contract"
#: What app/contract may import from the project: itself, the storable-input helpers and the estimator's supported
#: sample rates (no domain, no database).
CONTRACT_MAY_IMPORT = ("app.contract", "app.inputs", "estimator.limits")


def test_contract_imports_no_domain_nor_the_database():
    offenders = []
    for path in sorted(CONTRACT.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                # relative imports stay inside app.contract; absolute ones are checked by name
                names = [] if node.level else [node.module or ""]
            top = ("app", "estimator", "sqlalchemy", "alembic", "fastapi", "celery")
            offenders += [f"{path.name}: {n}" for n in names
                          if n.split(".")[0] in top and not any(n == m or n.startswith(m + ".")
                                                                for m in CONTRACT_MAY_IMPORT)]
    assert len(list(CONTRACT.glob("*.py"))) >= 3  # not vacuous: the package is there
    assert not offenders, offenders
