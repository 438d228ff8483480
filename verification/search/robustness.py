"""STL requirements as falsification targets: the robustness ρ of a requirement on one run.

A requirement of a spec file (verification.requirements.stl: paper.toml or any user file) holds
on a run when every one of its non-informational specs that applies to the run's scenario holds,
so its robustness is the smallest of theirs: ρ(R) = min over those specs of ρ(spec) (rtamt's
offline value, cross-checked against the numpy evaluator by ``stl.evaluate``). ρ < 0 (or ρ = 0
at a strict predicate) is a violation; ±inf are a Boolean outcome (nothing constrains it /
a Boolean or non-finite violation). A spec that cannot be measured (status ``error``, e.g. a
window beyond the run's horizon) leaves ρ(R) unmeasured (None) with the reason.

:class:`StlTarget` carries the spec file's *text* (so a worker on another machine needs no copy
of the file, and an edit of the file is a new job for the executor's store) and the requirement
ids; :func:`stl_measures` is what a falsification records per case.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from reports.trace import Trace

#: ρ beyond this magnitude is handed to hypothesis' target() clipped (it needs finite scores)
TARGET_CLIP = 1e12

_SPECS: dict = {}


@dataclass(frozen=True)
class StlTarget:
    """Requirements of one spec file to falsify: ``spec`` the file's path (absolute, for messages and
    replay commands), ``text`` its content, ``requirements`` the ids (sorted, unique)."""

    spec: str
    text: str
    requirements: tuple[str, ...]

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], requirements: Sequence[str] | None = None,
                  scenario: str | None = None) -> StlTarget:
        """Load and check ``path`` (a SpecError names the file, the line and the problem) and the
        requirement ids (default: every requirement with a non-informational spec); with
        ``scenario``, every requirement must have a non-informational spec applying to it.
        Raises ValueError naming ``--spec`` / ``--requirement``."""
        from verification.requirements.stl import SpecError, loads_specs

        p = Path(path).resolve()
        try:
            text = p.read_text()
        except OSError as exc:
            raise ValueError(f"--spec {path}: cannot read it ({type(exc).__name__}: {exc})") from None
        try:
            specs = loads_specs(text, str(p))
        except SpecError as exc:
            raise ValueError(f"--spec {path}: {exc}") from None
        judged = sorted({s.requirement for s in specs if not s.informational})
        if requirements:
            wanted = sorted(set(requirements))
            unknown = [r for r in wanted if r not in {s.requirement for s in specs}]
            if unknown:
                raise ValueError(f"--requirement {', '.join(unknown)}: not in {p} (its requirements: "
                                 f"{', '.join(sorted({s.requirement for s in specs}))})")
            info_only = [r for r in wanted if r not in judged]
            if info_only:
                raise ValueError(f"--requirement {', '.join(info_only)}: only informational specs in {p}, nothing to "
                                 "falsify")
        else:
            wanted = judged
        if not wanted:
            raise ValueError(f"--spec {path}: no requirement with a non-informational spec")
        target = cls(str(p), text, tuple(wanted))
        if scenario is not None:
            missing = [r for r in wanted if not target.specs_of(r, scenario)]
            if missing:
                raise ValueError(f"--requirement {', '.join(missing)}: no non-informational spec of it applies to the "
                                 f"scenario {scenario!r} the falsification flies (see its `scenarios`; choose another "
                                 "--scenario or --requirement)")
        return target

    def specs(self) -> list:
        """The parsed specs (once per process)."""
        key = (self.spec, hashlib.sha256(self.text.encode()).hexdigest())
        if key not in _SPECS:
            from verification.requirements.stl import loads_specs

            _SPECS[key] = loads_specs(self.text, self.spec)
        return _SPECS[key]

    def specs_of(self, requirement: str, scenario: str | None) -> list:
        """The non-informational specs of ``requirement`` that apply to ``scenario``."""
        return [s for s in self.specs() if s.requirement == requirement and not s.informational
                and s.applies_to(scenario)]

    def describe(self) -> dict:
        return {"spec": self.spec, "sha256": hashlib.sha256(self.text.encode()).hexdigest(),
                "requirements": list(self.requirements)}


def stl_measures(target: StlTarget, trace: Trace) -> dict:
    """{requirement: {rho, rho_text, status, spec, t_worst, component, unit, reason}} on one Trace:
    ρ(R) as in the module docstring (``rho`` None when not finite or not measured; ``rho_text``
    always says), ``status`` pass / fail / error, ``spec`` the clause attaining ρ."""
    from verification.requirements.stl import evaluate

    scenario = trace.meta.get("scenario")
    out = {}
    for req in target.requirements:
        results = [evaluate(s, trace) for s in target.specs_of(req, scenario)]
        errors = [r for r in results if r.status == "error"]
        if not results or errors:
            why = errors[0].reason if errors else f"no spec of {req} applies to the scenario {scenario!r}"
            out[req] = dict(rho=None, rho_text="not measured", status="error",
                            spec=errors[0].spec if errors else None, t_worst=None, component=None, unit="",
                            reason=why)
            continue
        worst = min(results, key=lambda r: r.robustness)
        d = worst.as_dict()
        out[req] = dict(rho=d["robustness"], rho_text=d["robustness_text"],
                        status="fail" if any(r.status == "fail" for r in results) else "pass",
                        spec=worst.spec, t_worst=d["t_worst"], component=d["component"], unit=d["unit"],
                        reason=d["reason"])
    return out


def rho_value(m: dict | None) -> float | None:
    """ρ of one requirement's measures as a float (±inf included); None when not measured."""
    if not m or m.get("status") == "error":
        return None
    if m.get("rho") is not None:
        return float(m["rho"])
    text = m.get("rho_text", "")
    if text.startswith("-inf"):
        return -math.inf
    if text.startswith("+inf"):
        return math.inf
    return None


def target_score(rho: float) -> float:
    """−ρ clipped to ±TARGET_CLIP: what hypothesis' target() maximises."""
    return float(min(TARGET_CLIP, max(-TARGET_CLIP, -rho)))
