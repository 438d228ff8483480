"""Lemma 1 in the sampled closed loop: does V (21) evolve as the lemma claims, up to what the
measured premise residuals allow?

Lemma 1 is a continuous-time statement: if (15) holds and ^{G[B]}ḧ_ω = ḧ* of (18a) at every
instant (17c), then V̇ = (23) ≤ 0. The co-simulated loop meets its premises only approximately,
and it is a sampled-data loop: the controller runs at 100 Hz and its command is held between
control instants. This module measures, per control step k, from the Trace alone (the run it
reports; no model evaluation):

- The hold [t_k, t_k+1). At t_k the command changes and, in the ideal joint mode, the joint
  velocities step to u2; the centroidal momentum is continuous, so by (14) the base rate jumps
  and with it h̃̇ and V3. ``V_plus`` (the controller's V just after the change, base rate from (14)
  with the applied u2) is where the continuous evolution starts; ``V`` at k+1 (computed from the
  measured state before the next change) is where it ends. ΔV_k = V_{k+1} − V⁺_k is the change
  Lemma 1 speaks about; J_k = V⁺_k − V_k, the jump at the control instant, is a property of the
  sampled implementation (reported, not judged).
- The allowance. Along the true motion (22) minus (23) is exactly
      V̇ − V̇(23) = −(c0 + c1) (I_0⁻¹ r15)ᵀ skv + (h̃̇ + skv + h̃)ᵀ e,
  with r15 = h' − I_0 ω the residual of (15) and e = h̃̈ − h̃̈* the error of (17c). Since V̇(23) ≤ 0,
      ΔV_k ≤ Δt·[(c0 + c1)/λ_min(I_0) · r15 · |skv| + |h̃̇ + skv + h̃| · |e|]  + rounding,
  each factor taken at the worse end of the hold (V3 = ½|h̃̇ + skv + h̃|² gives the norm). |e| is
  bounded by the measured residuals: at the start of the hold the angular rows of (20) at the
  applied input (``eq20_residual_w``), at its end the same rows for the held input against the
  next step's target (``eq20_residual_w_held``); plus the error the mapping ^{G[I]}ḧ → ^{G[B]}ḧ
  makes when (17b) fails, |h_B|·|I_0⁻¹|·|ṙ15| with |ṙ15| ≤ (r15⁺_k + r15_{k+1})/Δt (r15 rises
  from its value after the change, ``eq15_residual_plus``, to its value before the next one).
  Rounding: 64 ε (|V⁺_k| + |V_{k+1}|). No tolerance is chosen: every term is measured.
- Coverage: the steps where the premises hold well enough that the lemma predicts a DECREASE
  the residuals cannot mask, Δt·[max(V̇(23)) + the residual terms] < 0 — there the allowance is
  a negative number and the check demands that V fall. Reported per task and per phase.

Steps not checked (counted): a QP failure at either end (the command is a safe input, not the
law), an I_0 change over the step (``ControllerParams.I0_refreeze`` redefines I_0 and so V),
non-finite values, the momentum-based controller (no V).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from controller.paper import MANOEUVRE_DURATION
from controller.references import MANOEUVRE_START, RAMP_DURATION

if TYPE_CHECKING:
    from reports.trace import Trace

EPS = float(np.finfo(float).eps)
#: rounding allowance of a difference of two V values, in ulps of their magnitudes
ROUNDING_ULPS = 64

#: phases of each scenario (name, start [s]); a phase runs to the next one's start or the end
PHASES: dict[str, tuple[tuple[str, float], ...]] = {
    "task1": (("ramp-in", 0.0), ("tracking", RAMP_DURATION)),
    "task2": (("cruise", 0.0), ("stop", MANOEUVRE_START), ("after the stop", MANOEUVRE_START + MANOEUVRE_DURATION)),
    "task3": (("cruise", 0.0), ("turn", MANOEUVRE_START), ("after the turn", MANOEUVRE_START + MANOEUVRE_DURATION)),
    "hover": (("hover", 0.0),),
    "chirp": (("ramp-in", 0.0), ("chirp", RAMP_DURATION)),
}

#: Trace rows this analysis needs
ROWS = ("t", "V", "V_plus", "V3", "V3_plus", "Vdot_closed", "Vdot_closed_plus", "skv", "G_B_h_w", "G_B_I0",
        "eq15_residual", "eq15_residual_plus", "eq20_residual_w", "eq20_residual_w_held", "qp_status")


@dataclass(frozen=True)
class L1Steps:
    """Per control step k -> k+1 (arrays of length len(t) − 1), of one Trace.

    t: t_{k+1} [s]; dV: V_{k+1} − V⁺_k (the change over the hold); jump: V⁺_k − V_k (at t_k);
    allowance: what the residuals allow dV to rise (>= 0 by construction, see the module
    docstring); predicted: Δt·max(V̇(23)) + allowance (negative where the lemma predicts a
    decrease the residuals cannot mask); checked: the step is judged; informative: checked and
    predicted < 0; reasons: counts of the steps not checked, by reason."""

    t: np.ndarray
    dV: np.ndarray
    jump: np.ndarray
    allowance: np.ndarray
    predicted: np.ndarray
    checked: np.ndarray
    informative: np.ndarray
    not_checked: dict

    @property
    def violated(self) -> np.ndarray:
        return self.checked & (self.dV > self.allowance)


def missing_rows(trace: Trace) -> list[str]:
    return [r for r in ROWS if r not in trace.rows]


def lemma1_steps(trace: Trace) -> L1Steps:
    """The per-step quantities of the module docstring. Raises ValueError naming the missing
    Trace rows (a Trace of an older jetcub or of a controller without Lemma 1's diagnostics)."""
    missing = missing_rows(trace)
    if missing:
        raise ValueError(f"Lemma 1 in the closed loop needs the Trace rows {missing}; the run has none of them")
    t = np.asarray(trace["t"], dtype=float)
    h = float(trace.meta.get("period_s", np.diff(t[:2])[0] if t.size > 1 else np.nan))
    c01 = float(trace.meta["c0"]) + float(trace.meta["c1"])
    V, Vp = (np.asarray(trace[k], dtype=float) for k in ("V", "V_plus"))
    ab_m, ab_p = (np.sqrt(2.0 * np.asarray(trace[k], dtype=float)) for k in ("V3", "V3_plus"))
    Vd_m, Vd_p = (np.asarray(trace[k], dtype=float) for k in ("Vdot_closed", "Vdot_closed_plus"))
    r15_m, r15_p = (np.asarray(trace[k], dtype=float) for k in ("eq15_residual", "eq15_residual_plus"))
    r20, r20_held = (np.asarray(trace[k], dtype=float) for k in ("eq20_residual_w", "eq20_residual_w_held"))
    skv = np.linalg.norm(np.asarray(trace["skv"], dtype=float), axis=1)
    h_B = np.linalg.norm(np.asarray(trace["G_B_h_w"], dtype=float), axis=1)
    I0 = np.asarray(trace["G_B_I0"], dtype=float)
    qp = np.asarray(trace["qp_status"])
    n = t.size - 1
    if n < 1:
        z = np.zeros(0)
        return L1Steps(z, z, z, z, z, z.astype(bool), z.astype(bool), {"steps": 0})
    finite_I0 = np.all(np.isfinite(I0.reshape(len(I0), -1)), axis=1)
    lam_min = np.full(t.size, np.nan)
    lam_min[finite_I0] = np.linalg.eigvalsh(I0[finite_I0])[:, 0]
    k0, k1 = slice(0, n), slice(1, n + 1)
    dV = V[k1] - Vp[k0]
    jump = Vp - V
    # each factor at the worse end of the hold
    ab = np.maximum(ab_p[k0], ab_m[k1])
    r15 = np.maximum(r15_p[k0], r15_m[k1])
    e_acc = np.maximum(r20[k0], r20_held[k1]) + np.maximum(h_B[k0], h_B[k1]) / lam_min[k0] * (r15_p[k0] + r15_m[k1]) / h
    allowance = h * (c01 / lam_min[k0] * r15 * np.maximum(skv[k0], skv[k1]) + ab * e_acc) \
        + ROUNDING_ULPS * EPS * (np.abs(V[k1]) + np.abs(Vp[k0]))
    predicted = h * np.maximum(Vd_p[k0], Vd_m[k1]) + allowance
    qp_fail = (qp[k0] != 0) | (qp[k1] != 0)
    i0_change = ~np.all(I0[k0] == I0[k1], axis=(1, 2))
    finite = np.isfinite(dV) & np.isfinite(allowance) & np.isfinite(predicted)
    checked = ~qp_fail & ~i0_change & finite
    not_checked = {"steps": int(n), "qp_failure": int(qp_fail.sum()), "I0_change": int((i0_change & ~qp_fail).sum()),
                   "non_finite": int((~finite & ~qp_fail & ~i0_change).sum())}
    return L1Steps(t[k1], dV, jump[k0], allowance, predicted, checked, checked & (predicted < 0), not_checked)


def assumptions_hold(trace: Trace) -> np.ndarray:
    """Per Trace row: the hold that starts at this row is informative (Lemma 1's premises hold
    well enough that it predicts a decrease); False at the last row and where not measurable."""
    out = np.zeros(len(trace["t"]), dtype=bool)
    if missing_rows(trace) or len(out) < 2:
        return out
    out[:-1] = lemma1_steps(trace).informative
    return out


def annotate(trace: Trace) -> Trace:
    """Add the row ``assumptions_hold`` (:func:`assumptions_hold`) the report shades and the MCAP
    carries; returns the trace."""
    if len(trace.rows.get("t", [])):
        trace.rows["assumptions_hold"] = assumptions_hold(trace)
    return trace


def phase_of(scenario: str, t: np.ndarray) -> np.ndarray:
    """The phase name of each time t [s] of ``scenario`` (PHASES; 'all' for an unknown scenario)."""
    phases = PHASES.get(scenario, (("all", 0.0),))
    out = np.full(np.shape(t), phases[0][0], dtype=object)
    for name, start in phases[1:]:
        out[np.asarray(t) >= start] = name
    return out


def summary(trace: Trace) -> dict[str, Any]:
    """JSON-able per-run summary: steps, checked, informative (coverage), violations, worst excess,
    jumps, per phase."""
    s = lemma1_steps(trace)
    viol = s.violated
    excess = (s.dV - s.allowance)[viol]
    scen = trace.meta.get("scenario", "?")
    ph = phase_of(scen, s.t - float(trace.meta.get("period_s", 0.0)))
    phases = {}
    for name, _ in PHASES.get(scen, (("all", 0.0),)):
        m = ph == name
        phases[name] = {"steps": int(m.sum()), "checked": int((s.checked & m).sum()),
                        "informative": int((s.informative & m).sum()),
                        "coverage": float((s.informative & m).sum() / max(1, (s.checked & m).sum()))}
    rate_ok = s.checked & (s.dV <= s.predicted)
    jump = s.jump[np.isfinite(s.jump)]
    return {
        "steps": int(s.t.size), "checked": int(s.checked.sum()), "not_checked": s.not_checked,
        "informative": int(s.informative.sum()),
        "coverage": float(s.informative.sum() / s.checked.sum()) if s.checked.any() else 0.0,
        "violations": int(viol.sum()), "worst_excess": float(excess.max()) if excess.size else None,
        "worst_excess_t": float(s.t[viol][int(np.argmax(excess))]) if excess.size else None,
        "worst_rise": float(np.max(np.where(s.checked, s.dV, -np.inf))) if s.checked.any() else None,
        "median_allowance": float(np.median(s.allowance[s.checked])) if s.checked.any() else None,
        "rate_as_predicted_share": float(rate_ok.sum() / s.checked.sum()) if s.checked.any() else None,
        "jumps": {"positive_share": float(np.mean(jump > 0)) if jump.size else None,
                  "sum": float(jump.sum()), "max": float(jump.max()) if jump.size else None,
                  "continuous_sum": float(np.sum(np.where(s.checked, s.dV, 0.0)))},
        "phases": phases,
        "V_start": float(trace["V"][0]), "V_end": float(trace["V"][-1]),
    }


def first_violations(trace: Trace, limit: int = 50) -> list[tuple[float, float, float]]:
    """(t_{k+1} [s], ΔV, allowance) of the first ``limit`` violated steps."""
    s = lemma1_steps(trace)
    idx = np.flatnonzero(s.violated)[:limit]
    return [(float(s.t[i]), float(s.dV[i]), float(s.allowance[i])) for i in idx]
