"""One case of the closed-loop falsification (verification.search.falsify): its inputs, its run
and its measures.

One case: hover (``make_reference("hover")``, level attitude R_d; or another scenario that starts
level at the home posture, verification.search.falsify.SCENARIOS) flown for ``horizon``
seconds by the task-based controller with gains (c0, c1) ∈ [30, 75]², the plant starting at
rest, rotated by an offset R_off = exp(angle S(axis)) in the inertial frame,
``I_R_B(0) = R_off R_d`` with angle ≤ MAX_OFFSET (30°), at the home posture (``s = home``, so
loop_setup trims the thrusts at that attitude but not the posture: a tilted robot at home
posture does not hover exactly, which a short run tolerates). The loop is
:func:`verification.loops.closed_loop.run_closed_loop` (direct, default) or
:func:`verification.loops.cosim.run_cosim` with the controller FMU (``controller_fmu``); both give the
same Trace to the last bit (Gauss-Seidel coupling).

Measures of a case (:func:`closed_loop_measures`, from the Trace only) and hypothesis targets
(TARGETS; ``target()`` maximises, so minima are negated):

- ``lemma1_margin``: max over the checked control periods (verification.lemma1.sampled) of
  ΔV_k − allowance_k — L1-CLOSED-LOOP's quantity (> 0: V rose more than the measured premise
  residuals allow); None when no period could be checked (then ``lemma1_ok`` is None: not
  measured, never counted as ok);
- ``rank_ratio_min``: min over steps of σ_6/σ_1 of [A B̄] (RANK-A-BBAR, bound 1e-3);
- ``sv3_min``: min over steps of σ_3(J̄_ω^s) (SV-JW, bound 0.1);
- ``rot_overshoot_deg``: max over steps of the rotation error minus the initial one [deg]
  (boundedness: the loop should not turn further away than 5° beyond where it started).

Recorded too (not targeted): ``bounded`` (no divergence, finite, overshoot <= 5°, CoM error
< 0.5 m), QP failures (``qp_failures``: OSQP did not solve, the controller held a safe input)
and the largest OSQP iteration count. ``falsify_summary.json`` counts the cases that violate each.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from verification.search.explore import RANK_RATIO_MIN, SV_JW_MIN
from verification.search.robustness import StlTarget, stl_measures

if TYPE_CHECKING:
    from controller.model import RobotModel
    from reports.trace import Trace

#: largest initial attitude offset of the search [rad]
MAX_OFFSET = math.radians(30.0)
#: CoM start position of the hover reference [m]
#: boundedness of a run: rotation error <= initial + ROT_OVERSHOOT_MAX, CoM error < COM_ERROR_MAX
ROT_OVERSHOOT_MAX = 5.0  # [deg]
COM_ERROR_MAX = 0.5  # [m]

#: key of the measure -> (property (requirement probed), target description, sense, slug, hypothesis label)
TARGETS = {
    "lemma1_margin": ("L1-CLOSED-LOOP", "closed loop: max over the checked control periods of the rise of V "
                      "beyond what the premise residuals allow (maximised; bound 0)", "max", "lemma1",
                      "max (dV - allowance) over checked periods"),
    "rank_ratio_min": ("RANK-A-BBAR", "closed loop: min over steps of sigma6/sigma1 of [A Bbar] "
                       "(minimised; bound 1e-3)", "min", "rank", "-min sigma6/sigma1 [A Bbar]"),
    "sv3_min": ("SV-JW", "closed loop: min over steps of sigma3(Jbar_w^s) (minimised; bound 0.1)", "min", "sv3",
                "-min sigma3(Jbar_w_s)"),
    "rot_overshoot_deg": ("CL-BOUNDED", "closed loop: max rotation error minus the initial one [deg] "
                          "(maximised; bound 5 deg)", "max", "bounded", "max rotation error - initial [deg]"),
}


_MODEL: dict[str, Any] = {}


def _urdf_and_model() -> tuple[Path, RobotModel]:
    if not _MODEL:
        from controller.model import RobotModel
        from verification.robot.urdf import urdf_path

        urdf = urdf_path()
        _MODEL["urdf"], _MODEL["model"] = urdf, RobotModel(urdf)
    return _MODEL["urdf"], _MODEL["model"]


def case_inputs(axis: ArrayLike, angle: float, c0: float, c1: float, horizon: float = 2.0,
                controller_fmu: str | os.PathLike[str] | None = None, reference: str = "hover") -> dict:
    """The JSON-able inputs of one case: offset ``axis`` (unit 3-vector, frame I) and ``angle``
    [rad], gains c0, c1 [1/s], ``horizon`` [s], loop (``direct`` or ``fmu`` with its path), the
    scenario flown (``reference``, one of SCENARIOS).
    I_0 is frozen at t = 0 (``I0_refreeze`` False, Lemma 1's (15) as printed): at hover the desired
    attitude is at rest, so the default re-freeze would redefine I_0 — and V — at every step and
    leave no control period Lemma 1 can be checked on."""
    return dict(axis=[float(a) for a in np.asarray(axis, dtype=float)], angle_rad=float(angle),
                angle_deg=math.degrees(float(angle)), c0=float(c0), c1=float(c1), horizon_s=float(horizon),
                reference=reference, I0_refreeze=False, loop="direct" if controller_fmu is None else "fmu",
                controller_fmu=None if controller_fmu is None else str(Path(controller_fmu).resolve()))


def start_attitude(inputs: dict, I_R_d: np.ndarray) -> np.ndarray:
    """I_R_B(0) = R_off I_R_d, R_off = exp(angle S(axis)) (offset in the inertial frame)."""
    from controller.frames import axis_angle_to_R

    return axis_angle_to_R(np.asarray(inputs["axis"], dtype=float), inputs["angle_rad"]) @ I_R_d


def run_case(inputs: dict, record_links: bool = True) -> Trace:
    """Fly one case; returns its Trace (meta['falsify_inputs'] = inputs)."""
    from controller.params import ControllerParams
    from controller.references import make_reference

    urdf, model = _urdf_and_model()
    ref = make_reference(inputs["reference"])
    initial = {"I_R_B": start_attitude(inputs, ref.sample(0.0).I_R_d), "s": model.home.copy()}
    params = ControllerParams(c0=inputs["c0"], c1=inputs["c1"], I0_refreeze=inputs.get("I0_refreeze", True))
    if inputs["loop"] == "fmu":
        from verification.loops.cosim import run_cosim

        trace = run_cosim(urdf, ref, params, inputs["horizon_s"], initial=initial, record_links=record_links,
                          controller_fmu=inputs["controller_fmu"])
    else:
        from verification.loops.closed_loop import run_closed_loop

        trace = run_closed_loop(urdf, ref, params, inputs["horizon_s"], initial=initial, record_links=record_links)
    trace.meta["falsify_inputs"] = inputs
    from verification.lemma1.sampled import annotate

    return annotate(trace)


def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def closed_loop_measures(trace: Trace) -> dict:
    """The measures of one closed-loop Trace (JSON-able; non-finite numbers are None)."""
    from verification.lemma1.sampled import lemma1_steps

    t = np.asarray(trace["t"], dtype=float)
    L = lemma1_steps(trace)
    excess = L.dV - L.allowance
    hold = L.checked
    i_hold = int(np.argmax(np.where(hold, excess, -np.inf))) if hold.any() else None
    sv = np.asarray(trace["sv_A_B"], dtype=float)
    ratio = sv[:, -1] / sv[:, 0]
    sv3 = np.asarray(trace["sv_Jw"], dtype=float)[:, -1]
    rot = np.degrees(np.asarray(trace["rot_error"], dtype=float))
    com = np.linalg.norm(np.asarray(trace["com_error"], dtype=float), axis=1)
    i_r, i_s = int(np.nanargmin(ratio)), int(np.nanargmin(sv3))
    finite = all(np.all(np.isfinite(np.asarray(trace[k], dtype=float)))
                 for k in ("I_p_B", "I_R_B", "T", "u1", "u2", "s", "V"))
    diverged = trace.meta.get("diverged")
    qp_failures = int(np.sum(np.asarray(trace["qp_status"]) != 0))
    qp_it = np.asarray(trace["qp_iterations"])
    overshoot = float(np.nanmax(rot) - rot[0])
    m: dict[str, Any] = dict(
        lemma1_margin=None if i_hold is None else _num(excess[i_hold]),
        lemma1_margin_t=None if i_hold is None else float(L.t[i_hold]),
        n_steps=int(L.t.size), n_hold=int(hold.sum()), n_informative=int(L.informative.sum()),
        hold_share=float(hold.mean()) if L.t.size else 0.0,
        rank_ratio_min=_num(ratio[i_r]), rank_ratio_t=float(t[i_r]),
        sv3_min=_num(sv3[i_s]), sv3_t=float(t[i_s]),
        rot_error0_deg=_num(rot[0]), rot_error_max_deg=_num(np.nanmax(rot)), rot_overshoot_deg=_num(overshoot),
        rot_error_end_deg=_num(rot[-1]), com_error_max_m=_num(np.nanmax(com)),
        duration_s=float(t[-1]), diverged=diverged, finite=bool(finite), qp_failures=qp_failures,
        qp_failure_t=[float(x) for x in t[np.asarray(trace["qp_status"]) != 0][:5]],
        qp_iterations_max=int(qp_it.max()),
    )
    m["bounded"] = bool(diverged is None and finite and overshoot <= ROT_OVERSHOOT_MAX
                        and m["com_error_max_m"] is not None and m["com_error_max_m"] < COM_ERROR_MAX)
    m["qp_ok"] = qp_failures == 0
    m["lemma1_ok"] = None if m["lemma1_margin"] is None else m["lemma1_margin"] <= 0.0
    m["rank_ok"] = m["rank_ratio_min"] is not None and m["rank_ratio_min"] >= RANK_RATIO_MIN
    m["sv_ok"] = m["sv3_min"] is not None and m["sv3_min"] >= SV_JW_MIN
    return json.loads(json.dumps(m))  # plain JSON types, exactly as a replay reads them back


def evaluate_case(inputs: dict, record_links: bool = True, stl: StlTarget | None = None) -> tuple[dict, Trace]:
    """(measures, Trace) of one case; with ``stl`` the measures carry ρ of its requirements
    (``measures["stl"]``, :func:`verification.search.robustness.stl_measures`)."""
    trace = run_case(inputs, record_links)
    m = closed_loop_measures(trace)
    if stl is not None:
        m["stl"] = json.loads(json.dumps(stl_measures(stl, trace)))
    return m, trace
