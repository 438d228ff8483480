"""The catalog of seeded faults: ``catalog.toml`` next to this module, read, validated and applied.

A :class:`Mutant` is one real mistake as an exact text replacement in one file of the packages
(``controller/``, ``plant/``, ``fmus/``, ``verification/``, ``reports/``). Its ``original`` must
occur exactly once in that file (so the replacement is unambiguous and a refactoring that moves
the code is noticed: :func:`check_catalog` names every entry that no longer applies).
:func:`apply` changes a COPY of the packages, never the working tree.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

CATALOG = Path(__file__).with_name("catalog.toml")
#: the repository root the catalog's ``file`` entries are relative to (this package's grandparents)
SOURCE_ROOT = Path(__file__).resolve().parents[3]
#: the packages a mutant may change (and the runner copies)
PACKAGES = ("controller", "plant", "fmus", "verification", "reports")
GROUPS = ("law algebra", "feed-forward", "model", "bounds", "reference", "plant", "fmu")
PROBE = re.compile(r"^(loop|cosim):(hover|task1|task2|task3|chirp):[0-9.]+$|^reference:(hover|task1|task2|task3|chirp)$"
                   r"|^(fmu-state|fmu-xml|reduced)$")
_NAME = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")
_FIELDS = ("name", "group", "file", "original", "replacement", "models", "probe")


class CatalogError(ValueError):
    """A malformed catalog entry (the message names the entry, the field and what was expected)."""


@dataclass(frozen=True)
class Mutant:
    """One seeded fault: ``name``; ``group`` (GROUPS); ``file`` relative to the repository root;
    ``original`` (occurs exactly once there) replaced by ``replacement``; ``models``: the real
    mistake it stands for; ``probe``: the short run that shows its changed behaviour (probe.py)."""

    name: str
    group: str
    file: str
    original: str
    replacement: str
    models: str
    probe: str

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in _FIELDS}


def parse_catalog(text: str, where: str = "catalog") -> list[Mutant]:
    """The mutants of a catalog text (TOML, ``[[mutant]]`` tables), each field checked; raises
    :class:`CatalogError` listing every problem."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CatalogError(f"{where}: not valid TOML: {exc}") from None
    problems: list[str] = []
    unknown = set(data) - {"mutant"}
    if unknown:
        problems.append(f"{where}: unknown top-level keys {sorted(unknown)}; expected only [[mutant]] tables")
    entries = data.get("mutant", [])
    if not isinstance(entries, list) or not entries:
        raise CatalogError(f"{where}: expected at least one [[mutant]] table")
    out, seen = [], set()
    for i, e in enumerate(entries):
        label = f"{where}: mutant {i + 1} ({e.get('name', '?')!r})"
        missing = [f for f in _FIELDS if f not in e]
        extra = sorted(set(e) - set(_FIELDS))
        if missing or extra:
            problems.append(f"{label}: missing fields {missing}, unknown fields {extra}; "
                            f"expected exactly {list(_FIELDS)}")
            continue
        bad = [f for f in _FIELDS if not isinstance(e[f], str) or (f != "replacement" and not e[f])]
        if bad:
            problems.append(f"{label}: fields {bad} must be non-empty strings")
            continue
        if not _NAME.match(e["name"]):
            problems.append(f"{label}: name must be lower-case words joined by '-'")
        if e["name"] in seen:
            problems.append(f"{label}: the name is used twice")
        seen.add(e["name"])
        if e["group"] not in GROUPS:
            problems.append(f"{label}: group {e['group']!r}; expected one of {GROUPS}")
        if Path(e["file"]).is_absolute() or ".." in Path(e["file"]).parts or Path(e["file"]).parts[0] not in PACKAGES:
            problems.append(f"{label}: file {e['file']!r}; expected a path inside one of {PACKAGES}")
        if e["original"] == e["replacement"]:
            problems.append(f"{label}: the replacement equals the original (no fault)")
        if not PROBE.match(e["probe"]):
            problems.append(f"{label}: probe {e['probe']!r}; expected loop:SCENARIO:SECONDS, cosim:SCENARIO:SECONDS, "
                            "reference:SCENARIO, fmu-state, fmu-xml or reduced")
        out.append(Mutant(**{f: e[f] for f in _FIELDS}))
    if problems:
        raise CatalogError("\n".join(problems))
    return out


def load_catalog(path: str | Path = CATALOG) -> list[Mutant]:
    path = Path(path)
    return parse_catalog(path.read_text(encoding="utf-8"), str(path))


def occurrences(mutant: Mutant, root: str | Path = SOURCE_ROOT) -> int:
    """How often the mutant's original text occurs in its file under ``root`` (0 if no such file)."""
    f = Path(root) / mutant.file
    return f.read_text(encoding="utf-8").count(mutant.original) if f.is_file() else 0


def check_catalog(mutants: list[Mutant], root: str | Path = SOURCE_ROOT) -> list[str]:
    """Problems of applying the catalog to the sources under ``root``: every entry whose original
    text does not occur exactly once in its file (empty list: every mutant applies)."""
    out = []
    for m in mutants:
        n = occurrences(m, root)
        if n != 1:
            where = "no such file" if not (Path(root) / m.file).is_file() else f"found {n} times"
            out.append(f"mutant {m.name}: its original text must occur exactly once in {m.file} ({where})")
    return out


def select(mutants: list[Mutant], only: list[str] | None) -> list[Mutant]:
    """The mutants named in ``only`` (all if None), in catalog order; an unknown name raises
    CatalogError naming it and the known ones."""
    if not only:
        return list(mutants)
    names = {m.name for m in mutants}
    unknown = [n for n in only if n not in names]
    if unknown:
        raise CatalogError(f"--only: unknown mutant(s) {unknown}; the catalog has {sorted(names)}")
    return [m for m in mutants if m.name in set(only)]


def apply(mutant: Mutant, root: str | Path) -> Path:
    """Apply ``mutant`` to the copy of the packages under ``root`` (in place); returns the changed
    file. Raises CatalogError when the original does not occur exactly once there."""
    f = Path(root) / mutant.file
    if not f.is_file():
        raise CatalogError(f"mutant {mutant.name}: {mutant.file} does not exist under {root}")
    text = f.read_text(encoding="utf-8")
    n = text.count(mutant.original)
    if n != 1:
        raise CatalogError(f"mutant {mutant.name}: its original text occurs {n} times in {mutant.file}; expected once")
    f.write_text(text.replace(mutant.original, mutant.replacement), encoding="utf-8")
    return f
