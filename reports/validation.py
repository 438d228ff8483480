"""Validation helpers of the report inputs: :class:`SchemaError` (every problem at once, each
naming the field, the value and what was expected) and the checker the parsers share."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


class SchemaError(ValueError):
    """Invalid report input; ``problems`` lists every violation as 'field: expected X, got Y'."""

    def __init__(self, what: str, problems: list[str]) -> None:
        self.what = what
        self.problems = list(problems)
        super().__init__(f"invalid {what} ({len(problems)} problem{'s' * (len(problems) != 1)}):\n  "
                         + "\n  ".join(problems))



# --------------------------------------------------------------------------------------------
# checking helpers: each appends 'path: expected ..., got ...' to a problem list
# --------------------------------------------------------------------------------------------

def _show(v: Any) -> str:
    if isinstance(v, np.ndarray):
        return f"array of shape {v.shape}"
    text = repr(v)
    return f"{type(v).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


class _Checker:
    def __init__(self) -> None:
        self.problems: list[str] = []

    def bad(self, path: str, value: Any, expected: str) -> None:
        self.problems.append(f"{path}: expected {expected}, got {_show(value)}")

    def obj(self, d: Any, path: str) -> dict | None:
        if not isinstance(d, Mapping):
            self.bad(path, d, "an object")
            return None
        return dict(d)

    def key(self, d: dict, k: str, path: str, required: bool = True) -> Any:
        if k not in d:
            if required:
                self.problems.append(f"{path}.{k}: missing (required)")
            return None
        return d[k]

    def string(self, v: Any, path: str, allow_none: bool = False, nonempty: bool = False) -> str | None:
        if v is None and allow_none:
            return None
        if not isinstance(v, str) or (nonempty and not v.strip()):
            self.bad(path, v, "a non-empty string" if nonempty else "a string")
            return None
        return v

    def number(self, v: Any, path: str, allow_none: bool = False, minimum: float | None = None) -> float | None:
        if v is None and allow_none:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            self.bad(path, v, "a finite number")
            return None
        if minimum is not None and v < minimum:
            self.bad(path, v, f"a number >= {minimum}")
            return None
        return float(v)

    def integer(self, v: Any, path: str, allow_none: bool = False, minimum: int | None = None) -> int | None:
        if v is None and allow_none:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            self.bad(path, v, "an integer")
            return None
        if minimum is not None and v < minimum:
            self.bad(path, v, f"an integer >= {minimum}")
            return None
        return int(v)

    def array(self, v: Any, path: str, ndim: int, kind: str = "float", allow_nan: bool = False) -> np.ndarray | None:
        """A list (or ndarray) of numbers / booleans of the given dimension."""
        what = {"float": "numbers", "bool": "booleans"}[kind]
        expected = (f"a list of {what}" if ndim == 1 else f"a list of equal-length lists of {what}")
        if kind == "float" and allow_nan:
            expected += " (null allowed)"
        if isinstance(v, (str, bytes, Mapping)) or v is None:
            self.bad(path, v, expected)
            return None
        if isinstance(v, np.ndarray) and v.ndim == ndim and (
                (kind == "bool" and v.dtype == np.bool_)
                or (kind == "float" and (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)))):
            a = v.astype(float) if kind == "float" else v
            if kind == "float" and not allow_nan and not np.all(np.isfinite(a)):
                self.bad(path, v, f"{expected}, all finite")
                return None
            return a
        try:
            if kind == "bool":
                a = np.asarray(v)
                if a.dtype != np.bool_:
                    raise TypeError
            else:
                raw = np.asarray(v, dtype=object)
                if raw.ndim != ndim:
                    raise TypeError
                flat = raw.reshape(-1)
                for x in flat:
                    if x is None and allow_nan:
                        continue
                    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
                        raise TypeError
                a = np.array([np.nan if x is None else float(x) for x in flat], dtype=float).reshape(raw.shape)
                if not allow_nan and not np.all(np.isfinite(a)):
                    self.bad(path, v, f"{expected}, all finite")
                    return None
        except (TypeError, ValueError):
            self.bad(path, v, expected)
            return None
        if a.ndim != ndim:
            self.bad(path, v, expected)
            return None
        return a

    def increasing(self, a: np.ndarray | None, path: str, minimum_length: int = 1) -> np.ndarray | None:
        if a is None:
            return None
        if a.size < minimum_length or np.any(np.diff(a) <= 0):
            self.bad(path, a.tolist() if a.size <= 8 else a, f"a strictly increasing list of at least "
                     f"{minimum_length} number{'s' * (minimum_length != 1)}")
            return None
        return a

    def unknown_keys(self, d: dict, allowed: set[str], path: str) -> None:
        for k in sorted(set(d) - allowed):
            self.problems.append(f"{path}.{k}: unknown field (expected one of {', '.join(sorted(allowed))})")


def _json_able(v: Any) -> bool:
    try:
        json.dumps(v, allow_nan=False)
        return True
    except (TypeError, ValueError):
        return False


def _read_json(path: Path, what: str) -> Any:
    if not path.is_file():
        raise FileNotFoundError(f"{what}: file {str(path)!r} does not exist")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise SchemaError(what, [f"{path}: not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})"]) from None
