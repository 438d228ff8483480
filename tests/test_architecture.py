"""The import rules of docs/architecture.md, enforced on every module (top-level and deferred
imports alike): controller never imports plant/dartpy/fmpy/pythonfmu; plant never pinocchio or
controller; reports never the simulation packages (but the printed values and the SO(3) helpers
of controller.paper and controller.frames); inside verification/, a floor imports only the
floors below it."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("controller", "plant", "fmus", "verification", "reports")
STDLIB = set(sys.stdlib_module_names) | {"__future__"}
#: third-party roots each package may import (besides the standard library and the project's own
#: packages allowed below)
THIRD_PARTY = {
    "controller": {"numpy", "scipy", "pinocchio", "osqp"},
    "plant": {"numpy", "dartpy"},
    "fmus": {"numpy", "pythonfmu", "fmpy"},  # fmpy: build.py reads fmpy's FMI headers at build time
    "reports": {"numpy", "plotly", "foxglove", "mcap"},
}
PROJECT = {
    "controller": {"controller"},
    "plant": {"plant"},
    "fmus": {"fmus", "controller", "plant", "reports.atomic"},
    "reports": {"reports", "controller.paper", "controller.frames"},
    "verification": {"verification", "controller", "plant", "fmus", "reports"},
}
#: verification/'s floors, from the bottom (docs/architecture.md)
FLOORS = ("robot", "loops", "lemma1", "requirements", "search", "pipeline", "cli")


def modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield pkg, path


def imported(path: Path) -> list[str]:
    """Absolute names of every module imported anywhere in ``path`` (relative imports resolved)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
                names += [f"{mod}.{a.name}" if not node.module else mod for a in node.names]
            else:
                names.append(node.module)
    return names


def _allowed(pkg: str, name: str) -> bool:
    root = name.split(".")[0]
    if root in STDLIB:
        return True
    if root in PACKAGES:
        return any(name == p or name.startswith(p + ".") for p in PROJECT[pkg])
    return pkg == "verification" or root in THIRD_PARTY[pkg]


def floor(path_or_name) -> int | None:
    parts = path_or_name.split(".") if isinstance(path_or_name, str) else list(path_or_name.parts)
    if len(parts) < 2 or parts[0] != "verification":
        return None
    sub = parts[1].removesuffix(".py")
    sub = "cli" if sub.startswith("cli_") else sub  # the command line's parts: verification/cli_*.py
    return FLOORS.index(sub) if sub in FLOORS else None


@pytest.mark.parametrize("pkg,path", list(modules()),
                         ids=lambda x: str(x.relative_to(ROOT)) if isinstance(x, Path) else x)
def test_imports_follow_the_architecture(pkg, path):
    bad = [n for n in imported(path) if not _allowed(pkg, n)]
    assert not bad, f"{path.relative_to(ROOT)} imports {bad} (docs/architecture.md)"
    own = floor(path.relative_to(ROOT))
    if own is not None:
        up = [n for n in imported(path) if (floor(n) or 0) > own]
        assert not up, f"{path.relative_to(ROOT)} (floor {FLOORS[own]}) imports upward: {up}"


def test_every_verification_module_sits_on_a_floor():
    stray = [p.relative_to(ROOT) for p in (ROOT / "verification").glob("*.py")
             if p.stem != "__init__" and floor(p.relative_to(ROOT)) is None]
    assert not stray, f"modules outside verification's floors: {stray}"


def test_the_rules_catch_a_violation():
    assert not _allowed("controller", "plant.dart_plant") and not _allowed("plant", "pinocchio")
    assert not _allowed("reports", "controller.laws") and _allowed("reports", "controller.paper")
    assert floor("verification.pipeline.verify") > floor("verification.loops.closed_loop")
