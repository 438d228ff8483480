"""Constants of the STL layer, the units of the Trace rows and meta keys, unit arithmetic
(parse_unit, unit_text) and the names the expression languages know."""

from __future__ import annotations

import re
from pathlib import Path
from typing import cast

#: the suite's spec files (verification/requirements/specs)
SPEC_DIR = Path(__file__).resolve().parents[1] / "specs"
PAPER_SPECS = SPEC_DIR / "paper.toml"
FORMAT = 1
#: rtamt's ρ and numpy's must agree to this (relative to max(1, |ρ|))
AGREEMENT_TOL = 1e-12
#: slack of a window's ends, as a fraction of the sample period
WINDOW_SLACK = 1e-6
#: packages a constant's ``from`` may name (the project's own)
CONSTANT_PACKAGES = ("controller", "verification")
STATUSES = ("pass", "fail", "info", "error", "n/a")
BUILTIN_TIMES = ("T", "T_END")

# --- units -----------------------------------------------------------------------------------------

_BASE_UNITS = ("kg", "m", "s", "N", "rad")
BOOL = "bool"
_ANY = "*"  # a bare number: adopts the unit of what it is added to or compared with
#: a unit: ((base, exponent), ...) (() dimensionless), BOOL, _ANY or None (unknown: mixed or not stated)
Unit = tuple[tuple[str, int], ...] | str | None

#: units of the Trace rows (reports.trace.Trace); None: mixed or not stated (declare it)
ROW_UNITS: dict[str, str | None] = {
    "t": "s", "I_p_B": "m", "I_v_B": "m/s", "I_omega_B": "rad/s", "I_R_B": "1", "I_R_d": "1", "rpy": "rad",
    "rpy_ref": "rad", "I_p_G": "m", "I_v_G": "m/s", "I_p_G_ref": "m", "I_v_G_ref": "m/s", "com_error": "m",
    "rot_error": "rad", "omega_d": "rad/s", "omega_d_dot": "rad/s^2", "s": "rad", "ds": "rad/s", "T": "N",
    "u1": "N/s", "u2": "rad/s", "u1_qp": "N/s", "u2_qp": "rad/s", "u1_qp_tol": "N/s", "u2_qp_tol": "rad/s",
    "jet_p": "m", "jet_l": "1", "qp_status": "1", "qp_iterations": "1", "qp_solve_time_s": "s",
    "residual": None, "eq20_residual": None, "eq20_residual_w": None, "eq20_residual_w_held": None,
    "sv_A_B": None, "sv_Jw": None, "V": None, "V1": None, "V2": None, "V3": None, "V_plus": None,
    "V3_plus": None, "Vdot": None, "Vdot_closed": None, "Vdot_closed_plus": None, "Vm": None,
    "h_tilde_w": "kg m^2/s", "h_tilde_w_dot": "kg m^2/s^2", "skv": "1", "eq15_residual": "kg m^2/s",
    "eq15_residual_plus": "kg m^2/s", "inertia_drift": "kg m^2", "G_B_I": "kg m^2", "G_B_I0": "kg m^2",
    "G_B_h_w": "kg m^2/s", "G_B_h_w_dot": "kg m^2/s^2", "hddot_star": None, "bounds_active": BOOL,
    "assumptions_hold": BOOL, "plant_thrust_clips": "1", "plant_thrust_clip_max": "N", "plant_joint_clips": "1",
    "plant_joint_clip_max": "rad/s", "plant_rate_saturations": "1", "link_p": "m", "link_q": "1",
}
#: units of the Trace meta values ``meta(key)`` may read
META_UNITS: dict[str, str | None] = {
    "duration_s": "s", "period_s": "s", "dt_s": "s", "T_max": "N", "T_min": "N", "plant_T_max": "N",
    "plant_T_min": "N", "trim_T": "N", "u1_max": "N/s", "u2_max": "rad/s", "s_lower": "rad", "s_upper": "rad",
    "joint_limit_margin": "rad", "c0": None, "c1": None, "c2": None,
}
#: signal functions: name -> (min args, max args)
_SIGNAL_FUNCS = {"norm": (1, 1), "abs": (1, 1), "wrapped": (1, 1), "running_rms": (2, 2), "run_max": (2, 2),
                 "nan_to_zero": (1, 1), "finite": (1, 32), "meta": (1, 2), "not_diverged": (0, 0),
                 "or_zero": (2, 2)}
_FORMULA_FUNCS = {"abs": (1, 1)}
_KEYWORDS = {"always", "eventually", "and", "or", "not", "implies"}
_CMP = ("<", "<=", ">", ">=")
_FLIP = {"<": ">=", "<=": ">", ">": "<=", ">=": "<"}


class _UnitError(Exception):
    pass


def parse_unit(text: str) -> tuple[tuple[str, int], ...] | str:
    """A unit string ("m", "N/s", "kg m^2/s", "1", "bool") as a canonical tuple of (base, exponent)
    (or BOOL). Raises _UnitError naming what is wrong."""
    if not isinstance(text, str):
        raise _UnitError(f"a unit is a string such as \"m\" or \"N/s\", got {text!r}")
    s = text.strip()
    if s in ("", "1"):
        return ()
    if s == BOOL:
        return BOOL
    exps: dict[str, int] = {}
    toks = re.findall(r"[A-Za-z]+|\^-?\d+|[²³]|/|\*|·|\S", s)
    sign, i, expect_factor = 1, 0, True
    while i < len(toks):
        tok = toks[i]
        if tok in ("/", "*", "·"):
            if expect_factor and tok == "/" and i == 0:
                raise _UnitError(f"unit {text!r}: starts with '/'")
            sign = -1 if tok == "/" else 1
            expect_factor = True
            i += 1
            continue
        if not re.fullmatch(r"[A-Za-z]+", tok):
            raise _UnitError(f"unit {text!r}: unexpected {tok!r}")
        if tok not in _BASE_UNITS:
            hint = " (angles are rad in the Trace: write degrees only in prose)" if tok in ("deg", "degree") else ""
            raise _UnitError(f"unit {text!r}: unknown unit {tok!r}; expected products of {', '.join(_BASE_UNITS)} "
                             f"(e.g. \"N/s\", \"kg m^2/s\"), \"1\" or \"bool\"{hint}")
        e = 1
        if i + 1 < len(toks) and (toks[i + 1].startswith("^") or toks[i + 1] in "²³"):
            nxt = toks[i + 1]
            e = 2 if nxt == "²" else 3 if nxt == "³" else int(nxt[1:])
            i += 1
        exps[tok] = exps.get(tok, 0) + sign * e
        sign, expect_factor = 1, False
        i += 1
    return tuple((b, exps[b]) for b in _BASE_UNITS if exps.get(b, 0) != 0)


def unit_text(u: Unit) -> str:
    """The unit as text ("N/s", "kg m^2/s", "1", "bool"; "unknown" for None)."""
    if u is None:
        return "unknown"
    if u == BOOL:
        return BOOL
    if u == _ANY:
        return "a bare number"
    if not u:
        return "1"
    dims = cast(tuple[tuple[str, int], ...], u)  # the strings (BOOL, _ANY) returned above
    pos = " ".join(b if e == 1 else f"{b}^{e}" for b, e in dims if e > 0) or "1"
    neg = [b if e == -1 else f"{b}^{-e}" for b, e in dims if e < 0]
    return pos + "".join("/" + n for n in neg)


def _u_same(a, b, what: str):
    """Unit of a + b, a - b or of a comparison's sides."""
    if a == _ANY:
        return b
    if b == _ANY or a is None:
        return a
    if b is None:
        return b
    if a != b:
        raise _UnitError(f"unit mismatch in {what}: {unit_text(a)} vs {unit_text(b)}")
    return a


def _u_mul(a, b, div: bool):
    if a == _ANY and b == _ANY:
        return _ANY
    a = () if a == _ANY else a
    b = () if b == _ANY else b
    if a is None or b is None:
        return None
    exps = dict(a)
    for base, e in b:
        exps[base] = exps.get(base, 0) + (-e if div else e)
    return tuple((x, exps[x]) for x in _BASE_UNITS if exps.get(x, 0) != 0)
