"""The spec files' command line: ``python -m verification.requirements.stl SPEC.toml [TRACE.npz ...]``
checks a spec file and evaluates it on saved Traces."""

from __future__ import annotations

import sys

from .loading import load_specs
from .model import SpecError
from .results import _rho_text, evaluate_all


def main(argv: list[str] | None = None) -> int:
    """``python -m verification.requirements.stl SPEC.toml [TRACE.npz ...]``: validate the file (exit 2 with the
    error), list its specs, and evaluate them on the given Traces (exit 1 if one fails or errs)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(main.__doc__)
        return 0 if argv else 2
    try:
        specs = load_specs(argv[0])
    except SpecError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from reports.trace import Trace

    if len(argv) == 1:
        for s in specs:
            print(f"{s.id:32s} {','.join(s.scenarios):20s} {s.threshold}")
        return 0
    code = 0
    for path in argv[1:]:
        try:
            trace = Trace.load(path)
        except (OSError, ValueError, KeyError) as exc:
            print(f"error: cannot read the Trace {path}: {exc}", file=sys.stderr)
            return 2
        for r in evaluate_all(specs, trace):
            print(f"{path}: {r.spec:32s} {r.status:5s} ρ = {_rho_text(r.robustness, r.unit)}"
                  + (f" at t = {r.t_worst:.2f} s" if r.t_worst is not None else "")
                  + (f" ({r.component})" if r.component else "") + (f" — {r.reason}" if r.reason else ""))
            code = max(code, 1 if r.status in ("fail", "error") else 0)
    return code

