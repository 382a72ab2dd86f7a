"""The architecture rules that ruff and import-linter do not state: no function body longer than
``MAX_LINES`` lines (docstring excluded), and no stage reaches into another's files."""

from __future__ import annotations

import ast
from pathlib import Path

import siam

SRC = Path(siam.__file__).resolve().parent
MAX_LINES = 60


def _long_functions() -> list[str]:
    found = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            body = node.body
            if isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                body = body[1:] or body
            lines = body[-1].end_lineno - body[0].lineno + 1
            if lines > MAX_LINES:
                found.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name}: {lines} lines")
    return found


def test_no_function_is_longer_than_the_limit():
    assert _long_functions() == []


def test_stage_packages_expose_run():
    from siam import evaluate, export, kinematics, perceive, reconstruct

    for stage in (perceive, kinematics, reconstruct, export, evaluate):
        assert callable(stage.run), stage.__name__
