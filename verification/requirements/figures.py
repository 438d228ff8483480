"""The paper's scenarios and the figures each run must reach (paper Sec. IV).

Every check returns a :class:`Figure`: the measured value, the bound, the violations (time,
value, bound) and a status — ``pass``, ``fail`` or ``error`` (could not be measured: the window
it judges was not simulated, or the Trace lacks the rows it reads). Figures are computed from
the Trace only (the run they report).

- Task 1 (Sec. IV C, Fig. 7): CoM error norm < 0.06 m throughout; rotation-error RMS <= 5° after
  t = 2 s (the 5° bound and the 2 s ramp-in are ours: the paper shows the tracking in Fig. 3).
- Task 2 (Sec. IV D, Fig. 7): CoM error peak <= 0.3 m; back under 0.06 m within 5 s after the
  stop ends (ours: "after few seconds stability is recovered"), i.e. from t = 12 s on; pitch and
  yaw error RMS <= 5° (Fig. 4).
- Task 3 (Sec. IV D, Fig. 7): CoM error < 0.06 m throughout; pitch and yaw RMS <= 5° (Fig. 6).
- Every run (:func:`run_health`): the QP's own solution within the paper's bounds (7b) up to
  OSQP's tolerance, applied as solved (no clip beyond that tolerance, no safe input), the
  commanded thrust inside [T_min, T_max] of the PLANT's jets and the plant clipping nothing
  beyond the QP's tolerance, no NaN, no QP failure, no divergence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from controller.paper import COM_ERROR_BOUND, MANOEUVRE_DURATION, TASK2_COM_PEAK, U1_MAX, U2_MAX
from controller.references import MANOEUVRE_START, RAMP_DURATION, REFERENCES

if TYPE_CHECKING:
    from reports.trace import Trace

#: full-length durations [s]: each reference's own (controller.references)
DURATIONS = {name: float(cls.duration) for name, cls in REFERENCES.items()}
SCENARIOS = tuple(DURATIONS)
#: ours: the attitude-tracking bound of Figs. 3, 4, 6 (the paper shows "good tracking", no number)
ATTITUDE_RMS = math.radians(5.0)  # [rad]
#: ours: Task 1's rotation RMS is taken after the start-up ramp
ATTITUDE_SETTLE = RAMP_DURATION  # [s]
#: ours: Task 2 is back under the bound this long after the stop ends ("after few seconds")
TASK2_RECOVERY = 5.0  # [s]
TASK2_RECOVERY_START = MANOEUVRE_START + MANOEUVRE_DURATION + TASK2_RECOVERY  # [s] = 12 s
#: ours: the windows in which FIG2 compares the mean rotation-error norms
FIG2_WINDOW = 5.0  # [s]
MAX_VIOLATIONS = 20  # violations listed per figure (the count is always complete)
#: n/a: the figure reads a row the controller under test does not output (a foreign controller FMU
#: without that optional output: Trace meta['absent_rows'] names it)
STATUSES = ("pass", "fail", "error", "n/a")


@dataclass
class Figure:
    """One figure of a run: id, statement, measured value, bound, unit, violations (t, value,
    bound), status (pass / fail / error) and, for error or an unusual fail, the reason."""

    id: str
    statement: str
    measured: float
    bound: float
    unit: str
    violations: list = field(default_factory=list)
    n_violations: int = 0
    status: str = ""
    reason: str = ""

    def __post_init__(self) -> None:
        if not self.status:
            self.status = "pass" if self.n_violations == 0 and math.isfinite(self.measured) else "fail"
        if self.status not in STATUSES:
            raise ValueError(f"Figure {self.id}: status {self.status!r}; expected one of {STATUSES}")

    @property
    def passed(self) -> bool:
        return self.status == "pass"

    def as_dict(self) -> dict:
        return {"id": self.id, "statement": self.statement, "measured": self.measured, "bound": self.bound,
                "unit": self.unit, "passed": self.passed, "status": self.status, "reason": self.reason,
                "n_violations": self.n_violations, "violations": self.violations}


def error_figure(fid: str, statement: str, bound: float, unit: str, reason: str) -> Figure:
    return Figure(fid, statement, math.nan, bound, unit, [], 0, "error", reason)


def _violations(t: np.ndarray, value: np.ndarray, bad: np.ndarray, bound) -> tuple[list, int]:
    idx = np.flatnonzero(bad)
    b = np.broadcast_to(np.asarray(bound, dtype=float), np.shape(value))
    return [(float(t[i]), float(value[i]), float(b[i])) for i in idx[:MAX_VIOLATIONS]], int(idx.size)


def _empty_window(fid, statement, bound, unit, trace, t0: float) -> Figure:
    """A figure whose window [t0, ...) holds no sample: a fail if the run diverged before it,
    else error (not simulated)."""
    t = trace["t"]
    end = float(t[-1]) if len(t) else 0.0
    div = trace.meta.get("diverged")
    if div is not None:
        return Figure(fid, statement, math.nan, bound, unit, [(end, math.nan, bound)], 1, "fail",
                      f"the run diverged at t = {div['t']:.2f} s, before the window from t = {t0:g} s")
    return error_figure(fid, statement, bound, unit, f"window from t = {t0:g} s not simulated: the run ends at "
                        f"t = {end:.2f} s")


def max_figure(fid: str, statement: str, t: np.ndarray, value: npt.ArrayLike, bound: float, unit: str,
               strict: bool = True, trace: Trace | None = None, t0: float = 0.0) -> Figure:
    """max over the window of ``value`` against ``bound`` (value < bound, or <= if not strict)."""
    value = np.asarray(value, dtype=float)
    if value.size == 0:
        return _empty_window(fid, statement, bound, unit, trace, t0)
    bad = ~np.isfinite(value) | ((value >= bound) if strict else (value > bound))
    v, n = _violations(t, value, bad, bound)
    measured = float(np.max(value)) if np.all(np.isfinite(value)) else math.nan
    return Figure(fid, statement, measured, bound, unit, v, n)


def rms_figure(fid: str, statement: str, t: np.ndarray, err: npt.ArrayLike, bound: float, unit: str,
               trace: Trace | None = None, t0: float = 0.0) -> Figure:
    """RMS over the window of ``err`` against ``bound`` (rms <= bound)."""
    err = np.asarray(err, dtype=float)
    if err.size == 0:
        return _empty_window(fid, statement, bound, unit, trace, t0)
    rms = float(np.sqrt(np.mean(err**2)))
    n = 0 if math.isfinite(rms) and rms <= bound else 1
    v = [] if n == 0 else [(float(t[-1]), rms, bound)]
    return Figure(fid, statement, rms, bound, unit, v, n)


def wrapped(a: np.ndarray) -> np.ndarray:
    """Angle differences wrapped to (−π, π]."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _rows(trace, *names) -> list[str]:
    return [n for n in names if n not in trace.rows]


def absent_reason(trace: Trace, missing: Sequence[str]) -> str | None:
    """Why the rows ``missing`` are not in the Trace, when every one of them is absent because the
    controller under test does not output it (meta['absent_rows']: row -> its FMU outputs): a
    sentence naming the outputs (status n/a); None otherwise (a missing row is then an error)."""
    absent = trace.meta.get("absent_rows") or {}
    if not missing or any(r not in absent for r in missing):
        return None
    outputs = list(dict.fromkeys(absent[r] for r in missing))
    return f"the controller FMU has no outputs {', '.join(outputs)} (Trace rows {', '.join(missing)})"


def _input_figures(trace) -> list[Figure]:
    """INPUT-U1, INPUT-U2 (the QP's solution before any clip against the paper's bounds (7b) plus
    OSQP's tolerance), INPUT-CLIP (the applied command = the QP's solution, up to that tolerance)
    and INPUT-SAFE (no step fell back to the safe input)."""
    t = trace["t"]
    out = []
    need = _rows(trace, "u1_qp", "u2_qp", "u1_qp_tol", "u2_qp_tol", "u1", "u2", "qp_status")
    specs = (("INPUT-U1", "u1", U1_MAX, "N/s", "|u1| of the QP's solution <= 100 N/s + OSQP's tolerance (7b)"),
             ("INPUT-U2", "u2", U2_MAX, "rad/s", "|u2| of the QP's solution <= 45 deg/s + OSQP's tolerance (7b)"))
    if need:
        na = absent_reason(trace, need)
        reason = na or f"the Trace has no rows {need} (the QP's solution before the clip)"
        out += [error_figure(fid, st, b, unit, reason) for fid, _, b, unit, st in specs]
        out += [error_figure("INPUT-CLIP", "applied command = the QP's solution", 0.0, "steps", reason),
                error_figure("INPUT-SAFE", "no safe input", 0.0, "steps", reason)]
        for f in out if na else ():
            f.status = "n/a"
        return out
    solved = np.asarray(trace["qp_status"]) == 0
    clip_bad = np.zeros(len(t), dtype=bool)
    clip_size = np.zeros(len(t))
    for fid, key, bound, unit, statement in specs:
        q = np.abs(np.asarray(trace[f"{key}_qp"], dtype=float))
        tol = np.asarray(trace[f"{key}_qp_tol"], dtype=float)
        excess = np.where(solved[:, None], q - bound - tol, -np.inf)
        worst = excess.max(axis=1)
        bad = worst > 0
        v, n = _violations(t, q.max(axis=1), bad, bound + tol.max(axis=1, initial=0.0))
        measured = float(np.max(np.where(solved[:, None], q, -np.inf))) if solved.any() else math.nan
        if not solved.any():  # a QP that never solves fails (INPUT-SAFE lists the steps), never passes
            v, n = [(float(t[0]), math.nan, bound)], 1
        out.append(Figure(fid, statement, measured, bound, unit, v, n, "fail" if not solved.any() else "",
                          "" if solved.any() else "no step has a QP solution: every step applied the safe input"))
        d = np.where(solved[:, None], np.abs(np.asarray(trace[key], dtype=float) - np.asarray(trace[f"{key}_qp"],
                                                                                              dtype=float)) - tol, 0.0)
        clip_bad |= d.max(axis=1) > 0
        clip_size = np.maximum(clip_size, d.max(axis=1))
    v, n = _violations(t, clip_size, clip_bad, 0.0)
    out.append(Figure("INPUT-CLIP", "the applied command equals the QP's solution within OSQP's tolerance (no clip "
                      "beyond it)", float(n), 0.0, "steps", v, n))
    v, n = _violations(t, (~solved).astype(float), ~solved, 0.0)
    out.append(Figure("INPUT-SAFE", "no step applied the safe input (the QP solved)", float(n), 0.0, "steps", v, n))
    return out


def _thrust_figures(trace) -> list[Figure]:
    """THRUST-MAX, THRUST-MIN: the commanded thrust at the end of each hold, T_k + u1_k·Δt, inside
    the PLANT's [T_min, T_max] up to the QP's tolerance·Δt; PLANT-CLIP: the plant's own clip
    events (thrust clamp, rate limit, joint limits) no larger than that tolerance."""
    t, meta = trace["t"], trace.meta
    T_max = np.asarray(meta.get("plant_T_max", meta["T_max"]), dtype=float)
    T_min = np.asarray(meta.get("plant_T_min", meta["T_min"]), dtype=float)
    h = float(meta["period_s"])
    T, u1 = np.asarray(trace["T"], dtype=float), np.asarray(trace["u1"], dtype=float)
    tol = np.asarray(trace["u1_qp_tol"], dtype=float) * h if "u1_qp_tol" in trace.rows else np.zeros_like(T)
    tol = np.nan_to_num(tol, nan=0.0)
    T_cmd = T + u1 * h
    if "T_cmd" in trace.rows:  # an imperfect loop: the plant's commanded thrust and the command it applied, against
        # the actual thrust's bounds in force at the end of each hold (reduced after a jet fault)
        T_cmd = np.asarray(trace["T_cmd"], dtype=float) + np.asarray(trace["u1_applied"], dtype=float) * h
        T_max, T_min = (np.concatenate([b[1:], b[-1:]]) for b in (np.asarray(trace[k], dtype=float)
                                                                   for k in ("T_hi", "T_lo")))
    out = []
    for fid, over, statement in (
            ("THRUST-MAX", T_cmd - T_max, "commanded thrust T_k + u1·Δt <= T_max of the plant's jet (+ QP tolerance)"),
            ("THRUST-MIN", T_min - T_cmd, "commanded thrust T_k + u1·Δt >= T_min of the plant's jet (− QP tolerance)")):
        ex = over - tol
        bad = ~np.isfinite(ex).all(axis=1) | (ex.max(axis=1) > 0)
        v, n = _violations(t, over.max(axis=1), bad, tol.max(axis=1))
        out.append(Figure(fid, statement, float(np.max(over)) if np.all(np.isfinite(over)) else math.nan, 0.0, "N",
                          v, n))
    need = _rows(trace, "plant_thrust_clips", "plant_thrust_clip_max", "plant_joint_clips", "plant_joint_clip_max",
                 "plant_rate_saturations")
    statement = "the plant clips no thrust, thrust rate or joint command beyond the QP's tolerance"
    if need:
        out.append(error_figure("PLANT-CLIP", statement, 0.0, "N", f"the Trace has no rows {need} (the plant's clip "
                                "counters)"))
        return out
    thrust_clip = np.asarray(trace["plant_thrust_clip_max"], dtype=float).max(axis=1)
    joint_clip = np.asarray(trace["plant_joint_clip_max"], dtype=float).max(axis=1)
    rate = np.asarray(trace["plant_rate_saturations"], dtype=float)
    tol_run = float(np.max(tol, initial=0.0))
    u2_tol = float(np.nanmax(np.asarray(trace["u2_qp_tol"], dtype=float), initial=0.0)) if "u2_qp_tol" in trace.rows \
        else 0.0
    # the counters are cumulative: a row is a violation where a counter first exceeds the tolerance
    bad = (thrust_clip > tol_run) | (joint_clip > u2_tol) | (rate > 0)
    actual = np.zeros(len(t))  # an imperfect loop: the actual thrust's rate-limit and bound clips (jet model, fault)
    if "plant_thrust_bound_clips" in trace.rows:
        actual = (np.asarray(trace["plant_thrust_bound_clips"]).sum(axis=1)
                  + np.asarray(trace["plant_thrust_rate_limits"]).sum(axis=1)).astype(float)
        bad = bad | (actual > 0)
    first = bad & ~np.concatenate([[False], bad[:-1]])
    v, _ = _violations(t, thrust_clip, first, tol_run)
    n_events = int(np.asarray(trace["plant_thrust_clips"])[-1].sum() + np.asarray(trace["plant_joint_clips"])[-1].sum()
                   + rate[-1] + actual[-1])
    out.append(Figure("PLANT-CLIP", statement + f" ({n_events} clip events in all, largest thrust clip "
                      f"{thrust_clip[-1]:.3g} N, joint {joint_clip[-1]:.3g} rad/s, rate limit {int(rate[-1])} steps)",
                      float(thrust_clip[-1]), tol_run, "N", v, int(bad[-1])))
    return out


def run_health(trace: Trace) -> list[Figure]:
    """Figures every run must meet: inputs, thrust limits, finiteness, QP, divergence, full length."""
    t = trace["t"]
    meta = trace.meta
    out = _input_figures(trace) + _thrust_figures(trace)
    finite = np.ones(len(t), dtype=bool)
    for k in ("I_p_B", "I_R_B", "T", "u1", "u2", "s"):
        x = np.asarray(trace[k], dtype=float).reshape(len(t), -1)
        finite &= np.all(np.isfinite(x), axis=1)
    v, n = _violations(t, (~finite).astype(float), ~finite, 0.0)
    out.append(Figure("NO-NAN", "state and inputs finite at every control step", float(n), 0.0, "steps", v, n))
    if "qp_status" in trace.rows:
        qp = np.asarray(trace["qp_status"])
        v, n = _violations(t, qp.astype(float), qp != 0, 0.0)
        out.append(Figure("QP-OK", "the QP solved at every control step", float(n), 0.0, "steps", v, n))
    else:
        na = absent_reason(trace, ["qp_status"])
        out.append(error_figure("QP-OK", "the QP solved at every control step", 0.0, "steps",
                                na or "the Trace has no row qp_status"))
        out[-1].status = "n/a" if na else "error"
    div = meta.get("diverged")
    planned = meta.get("duration_s", float(t[-1]))
    reached = float(t[-1]) if len(t) else 0.0
    n = 0 if div is None and reached >= planned - 1e-9 else 1
    v = [] if n == 0 else [(reached, reached, planned)]
    out.append(Figure("NO-DIVERGENCE", "the run reaches its full length without the plant diverging",
                      reached, planned, "s", v, n))
    return out


def scenario_figures(trace: Trace) -> list[Figure]:
    """The paper's figures for the trace's scenario (meta['scenario']), plus :func:`run_health`."""
    name = trace.meta.get("scenario")
    t = trace["t"]
    com = np.linalg.norm(trace["com_error"], axis=1)
    att = wrapped(trace["rpy"] - trace["rpy_ref"])
    figs: list[Figure] = []
    if name in ("task1", "hover", "chirp"):
        figs.append(max_figure(f"{name.upper()}-COM", "CoM error norm < 0.06 m throughout", t, com, COM_ERROR_BOUND,
                               "m", trace=trace))
        settle = 0.0 if name == "hover" else ATTITUDE_SETTLE
        m = t >= settle
        figs.append(rms_figure(f"{name.upper()}-ROT-RMS", f"rotation-error norm RMS <= 5 deg after t = {settle:g} s",
                               t[m], trace["rot_error"][m], ATTITUDE_RMS, "rad", trace, settle))
    elif name == "task2":
        figs.append(max_figure("TASK2-COM-PEAK", "CoM error peak <= 0.3 m", t, com, TASK2_COM_PEAK, "m", False, trace))
        t_back = TASK2_RECOVERY_START
        m = t >= t_back
        figs.append(max_figure("TASK2-COM-RECOVERY", f"CoM error < 0.06 m from t = {t_back:g} s (5 s after the stop)",
                               t[m], com[m], COM_ERROR_BOUND, "m", True, trace, t_back))
        figs.append(rms_figure("TASK2-PITCH-RMS", "pitch error RMS <= 5 deg", t, att[:, 1], ATTITUDE_RMS, "rad", trace))
        figs.append(rms_figure("TASK2-YAW-RMS", "yaw error RMS <= 5 deg", t, att[:, 2], ATTITUDE_RMS, "rad", trace))
    elif name == "task3":
        figs.append(max_figure("TASK3-COM", "CoM error norm < 0.06 m throughout", t, com, COM_ERROR_BOUND, "m",
                               trace=trace))
        figs.append(rms_figure("TASK3-PITCH-RMS", "pitch error RMS <= 5 deg", t, att[:, 1], ATTITUDE_RMS, "rad", trace))
        figs.append(rms_figure("TASK3-YAW-RMS", "yaw error RMS <= 5 deg", t, att[:, 2], ATTITUDE_RMS, "rad", trace))
    return figs + run_health(trace)
