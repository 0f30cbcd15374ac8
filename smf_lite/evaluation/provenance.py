"""Which code made a result: a version of the code that trains and scores, and a check
that a table does not mix versions.

A table of methods compares rows; a row trained before a change of the model or the
loss and a row trained after it compare two things at once. :func:`code_version` is a
short hash of the code that decides the numbers (every module of ``smf_lite`` except its
``viz`` and ``cli`` layers, and ``data_tools``, which builds the data), read as Python
syntax trees without docstrings, so a comment or a docstring edit does not change it
and any change of code does. It needs no git: a pip-installed copy has a version too.
:func:`recipe_id` hashes what a row was trained with (its configuration and budgets).
``benchmarks/ablation_table.py`` records both in every checkpoint and result it writes,
retrains a row whose record differs from the current code and recipe, and refuses
(:func:`check_one_version`) to rank rows of different versions.
"""
from __future__ import annotations

import ast
import hashlib
import json
from collections.abc import Iterable, Mapping
from pathlib import Path

__all__ = ["check_one_version", "code_version", "recipe_id"]

PACKAGE = Path(__file__).resolve().parents[1]
ROOTS = (PACKAGE, PACKAGE.parent / "data_tools")
EXCLUDED = ("viz", "cli")  # layers of smf_lite that change no number


def _without_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(
                    getattr(body[0], "value", None), ast.Constant) and isinstance(
                    body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


def _files(roots: Iterable[Path]) -> list[tuple[str, Path]]:
    out = []
    for root in roots:
        root = Path(root)
        for path in sorted(root.rglob("*.py")):
            rel = path.relative_to(root)
            if root == PACKAGE and rel.parts[0] in EXCLUDED:
                continue
            out.append((f"{root.name}/{rel.as_posix()}", path))
    return out


def code_version(roots: Iterable[Path] | None = None) -> str:
    """12 hex digits: the hash of the syntax trees (docstrings removed, comments and
    formatting ignored) of every module under ``roots`` (default: ``smf_lite`` without
    ``viz`` and ``cli``, and ``data_tools``), in path order."""
    files = _files(ROOTS if roots is None else roots)
    if not files:
        raise ValueError(f"no Python files under {[str(r) for r in (roots or ROOTS)]}")
    h = hashlib.sha256()
    for name, path in files:
        tree = _without_docstrings(ast.parse(path.read_text(encoding="utf-8"), str(path)))
        h.update(name.encode())
        h.update(ast.dump(tree, include_attributes=False).encode())
    return h.hexdigest()[:12]


def recipe_id(recipe: Mapping) -> str:
    """12 hex digits of a JSON-able recipe (a configuration's and a budget's fields)."""
    text = json.dumps(recipe, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def check_one_version(versions: Mapping[str, str | None], what: str = "rows") -> str:
    """The one code version of ``versions`` ({row: version}), or a ValueError naming the
    rows of each version (None: a row that recorded none)."""
    if not versions:
        raise ValueError(f"no {what} to check")
    groups: dict = {}
    for row, version in versions.items():
        groups.setdefault(version, []).append(row)
    if len(groups) > 1:
        listed = "; ".join(f"{v or 'unrecorded'}: {', '.join(sorted(r))}"
                           for v, r in sorted(groups.items(), key=lambda kv: str(kv[0])))
        raise ValueError(f"the {what} come from {len(groups)} code versions ({listed}); "
                         "retrain the stale ones on one version")
    (version,) = groups
    if version is None:
        raise ValueError(f"the {what} recorded no code version; retrain them")
    return version
