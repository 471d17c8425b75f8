"""Architecture limits, checked on the source by an AST walk (no import of the package).

* every module of ``jaxavoid/`` has at most ``MAX_MODULE_LINES`` lines;
* every function of ``jaxavoid/`` has at most ``MAX_FUNCTION_LINES`` lines (``def`` line to its
  last line, nested functions included), except those in ``LONG_FUNCTIONS``;
* no module of ``jaxavoid/`` or ``tests/`` imports a private name of another module: neither
  ``from m import _x`` nor ``m._x`` on a name bound by an import (dunder names are allowed);
* every public function of ``jaxavoid/`` annotates all its parameters (``self``/``cls`` of a
  method excepted) and its return. Public: a module-level function or a method of a
  module-level class, whose own name and whose class's name do not start with ``_``, in a
  module whose name does not start with ``_`` (``__init__`` counts as public).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "jaxavoid"
TESTS = ROOT / "tests"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
LONG_FUNCTIONS = {"jaxavoid/solver/interior.py:step"}
"""``path:qualified name`` of the functions allowed over ``MAX_FUNCTION_LINES``."""


def modules(root: Path) -> list[Path]:
    """Every ``.py`` file under ``root``, sorted."""
    return sorted(root.rglob("*.py"))


def relative(path: Path) -> str:
    """``path`` relative to the repository root, with forward slashes."""
    return path.relative_to(ROOT).as_posix()


def parse(path: Path) -> ast.Module:
    """The syntax tree of one source file."""
    return ast.parse(path.read_text(), filename=str(path))


def is_private(name: str) -> bool:
    """``_x`` is private; ``__x__`` (dunder) and ``x`` are not."""
    dunder = name.startswith("__") and name.endswith("__")
    return name.startswith("_") and not dunder


Function = ast.FunctionDef | ast.AsyncFunctionDef


def functions(tree: ast.Module) -> Iterator[tuple[str, Function]]:
    """``(qualified name, node)`` of every function and method, nested ones included."""
    def walk(node: ast.AST, prefix: str) -> Iterator[tuple[str, Function]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, Function):
                yield prefix + child.name, child
                yield from walk(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                yield from walk(child, f"{prefix}{child.name}.")
            else:
                yield from walk(child, prefix)

    yield from walk(tree, "")


def public_functions(tree: ast.Module) -> Iterator[tuple[str, Function, bool]]:
    """``(qualified name, node, is_method)`` of the public functions of a module's tree."""
    def walk(body: list[ast.stmt], prefix: str, in_class: bool):
        for node in body:
            if isinstance(node, Function) and not node.name.startswith("_"):
                yield prefix + node.name, node, in_class
            elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                yield from walk(node.body, f"{prefix}{node.name}.", True)
            elif isinstance(node, ast.If | ast.Try):
                for block in (node.body, node.orelse, *[h.body for h in
                                                        getattr(node, "handlers", [])]):
                    yield from walk(block, prefix, in_class)

    yield from walk(tree.body, "", False)


def missing_annotations(node: Function, is_method: bool) -> list[str]:
    """Names of the unannotated parameters of ``node``, and ``"return"`` if that is missing."""
    args = node.args
    positional = args.posonlyargs + args.args
    static = any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in node.decorator_list)
    if is_method and not static and positional and positional[0].arg in ("self", "cls"):
        positional = positional[1:]
    params = positional + args.kwonlyargs + [a for a in (args.vararg, args.kwarg) if a]
    missing = [a.arg for a in params if a.annotation is None]
    if node.returns is None:
        missing.append("return")
    return missing


def imported_names(tree: ast.Module) -> set[str]:
    """Names bound anywhere in the module by ``import`` or ``from ... import``."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                names.add(alias.asname or alias.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            names.update(alias.asname or alias.name for alias in node.names)
    return names


def root_name(node: ast.expr) -> str | None:
    """``a`` for an expression ``a.b.c``; None when it is not a chain of attributes."""
    while isinstance(node, ast.Attribute):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def private_imports(tree: ast.Module) -> list[str]:
    """``line: text`` of every private name taken from another module."""
    found = []
    imported = imported_names(tree)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            found += [f"{node.lineno}: from {node.module or '.'} import {a.name}"
                      for a in node.names if is_private(a.name)]
        elif (isinstance(node, ast.Attribute) and is_private(node.attr)
              and root_name(node.value) in imported):
            found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


@pytest.mark.parametrize("path", modules(PACKAGE), ids=relative)
def test_module_is_at_most_600_lines(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f"{relative(path)} has {lines} lines"


@pytest.mark.parametrize("path", modules(PACKAGE), ids=relative)
def test_functions_are_at_most_80_lines(path):
    long = {
        name: node.end_lineno - node.lineno + 1
        for name, node in functions(parse(path))
        if node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
        and f"{relative(path)}:{name}" not in LONG_FUNCTIONS
    }
    assert not long, f"{relative(path)}: functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_the_long_function_exemptions_still_exist():
    for entry in LONG_FUNCTIONS:
        path, name = entry.split(":")
        assert name in dict(functions(parse(ROOT / path))), entry


@pytest.mark.parametrize("path", modules(PACKAGE) + modules(TESTS), ids=relative)
def test_no_private_name_of_another_module(path):
    found = private_imports(parse(path))
    assert not found, f"{relative(path)} uses private names: {found}"


def unannotated(path: Path) -> dict[str, list[str]]:
    """Qualified name -> missing annotations, for the public functions of one module."""
    if is_private(path.stem):
        return {}
    return {
        name: missing
        for name, node, is_method in public_functions(parse(path))
        if (missing := missing_annotations(node, is_method))
    }


@pytest.mark.parametrize("path", modules(PACKAGE), ids=relative)
def test_public_functions_are_annotated(path):
    missing = unannotated(path)
    assert not missing, f"{relative(path)}: missing annotations {missing}"


def test_the_checks_see_what_they_should():
    tree = ast.parse(
        "import argparse\nfrom m import _hidden, shown\nfrom . import pkg\n"
        "x = argparse._SubParsersAction\ny = pkg.sub._inner\nz = local._fine\n"
        "w = argparse.__name__\n"
        "def f(a, *, b: int): ...\n"
        "class C:\n    def g(self, c: int) -> int: ...\n    def _h(self, d): ...\n"
        "class _D:\n    def e(self, e): ...\n"
    )
    assert private_imports(tree) == ["2: from m import _hidden", "4: argparse._SubParsersAction",
                                     "5: pkg.sub._inner"]
    public = {name: missing_annotations(node, m) for name, node, m in public_functions(tree)}
    assert public == {"f": ["a", "return"], "C.g": []}
