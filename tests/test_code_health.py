"""The house rules of docs/architecture.md that a linter does not check, enforced on every module
of the five packages: no module over MAX_MODULE_LINES lines, no function over MAX_FUNCTION_LINES
lines unless its docstring says why it is kept whole (a line starting "Kept whole:"), and every
public function annotated (each parameter but self/cls, and its return). Each rule is shown to
catch a violation on a small source text."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("controller", "plant", "fmus", "verification", "reports")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80
KEPT_WHOLE = "Kept whole:"


def sources() -> list[Path]:
    return [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]


def _functions(tree: ast.AST):
    """(function, is_public) for every def, public meaning reachable by a public name: not
    nested in a function, not under a private class, not itself private (``__init__`` counts)."""

    def visit(node, public):
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef)):
                named = not ch.name.startswith("_") or ch.name == "__init__"
                yield ch, public and named
                yield from ((f, False) for f, _ in visit(ch, False))
            elif isinstance(ch, ast.ClassDef):
                yield from visit(ch, public and not ch.name.startswith("_"))
            else:
                yield from visit(ch, public)

    yield from visit(tree, True)


def unannotated(source: str) -> list[str]:
    """``name: what is missing`` for every public function of ``source`` missing an annotation."""
    out = []
    for fn, public in _functions(ast.parse(source)):
        if not public:
            continue
        a = fn.args
        missing = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs
                   if x.annotation is None and x.arg not in ("self", "cls")]
        missing += [f"*{x.arg}" for x in (a.vararg, a.kwarg) if x is not None and x.annotation is None]
        if fn.returns is None and fn.name != "__init__":
            missing.append("return")
        if missing:
            out.append(f"{fn.name} (line {fn.lineno}): {', '.join(missing)}")
    return out


def too_long(source: str) -> list[str]:
    """``name: N lines`` for every function over MAX_FUNCTION_LINES without a "Kept whole:" reason."""
    out = []
    for fn, _ in _functions(ast.parse(source)):
        n = fn.end_lineno - fn.lineno + 1
        doc = ast.get_docstring(fn) or ""
        if n > MAX_FUNCTION_LINES and KEPT_WHOLE not in doc:
            out.append(f"{fn.name} (line {fn.lineno}): {n} lines")
    return out


@pytest.mark.parametrize("path", sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_are_short_functions_short_and_public_api_annotated(path):
    text = path.read_text()
    lines = text.count("\n")
    assert lines <= MAX_MODULE_LINES, f"{path.relative_to(ROOT)} has {lines} lines (at most {MAX_MODULE_LINES})"
    assert not too_long(text), f"{path.relative_to(ROOT)}: {too_long(text)}"
    assert not unannotated(text), f"{path.relative_to(ROOT)}: {unannotated(text)}"


def test_the_rules_catch_a_violation():
    bad = "def f(x, *args):\n    return x\n\nclass C:\n    def m(self, y) -> int:\n        return 1\n"
    assert unannotated(bad) == ["f (line 1): x, *args, return", "m (line 5): y"]
    ok = ("def _private(x):\n    return x\n\nclass _Hidden:\n    def m(self, y):\n        return y\n\n"
          "def g(x: int) -> int:\n    def inner(z):\n        return z\n    return inner(x)\n")
    assert unannotated(ok) == []
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    assert too_long(f"def f() -> None:\n{body}") == [f"f (line 1): {MAX_FUNCTION_LINES + 1} lines"]
    assert too_long(f'def f() -> None:\n    """{KEPT_WHOLE} one table."""\n{body}') == []
