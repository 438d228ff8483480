"""Foxglove-ready MCAP of one simulated run (issue 6 §2): :func:`write_mcap`.

Log time of every message = the Trace's simulation time t [ns since t = 0]; message timestamps
(FrameTransform, SceneEntity, Log) carry the same value, so the 3D panel and the plots agree.

Channels (JSON-schema channels have an explicit schema name ``jetcub.<Name>``; every field's
description gives its unit and frame; NaN — a quantity that does not apply to the controller —
is written as null):

==================== ===================== =================================================
topic                schema                fields
==================== ===================== =================================================
/tf                  foxglove.FrameTransforms  world → every robot link (child_frame_id = link
                                           name), plus ``com``, ``com_ref`` and
                                           ``root_link_desired`` (R_d at the base origin)
/thrust              foxglove.SceneUpdate  ``thrust``: an arrow per jet along the force on the
                                           robot, shaft length THRUST_ARROW_M_PER_N · T;
                                           ``stick_figure``: a line from every link origin to
                                           its parent's; ``com``: CoM and reference spheres
/state/base          jetcub.StateBase      t, I_p_B, I_q_B (x, y, z, w), I_v_B, I_omega_B
/state/com           jetcub.StateCom       t, I_p_G, I_v_G, com_error
/state/momentum      jetcub.StateMomentum  t, G_B_h_w, G_B_h_w_dot (only if the Trace has them)
/state/joints        jetcub.StateJoints    t, s, ds
/state/thrust        jetcub.StateThrust    t, T, dT
/reference/com       jetcub.ReferenceCom   t, I_p_G_ref, I_v_G_ref
/reference/attitude  jetcub.ReferenceAttitude  t, I_q_d, d_omega_d, d_omega_d_dot
/attitude            jetcub.Attitude       roll, pitch, yaw and *_ref [deg]
/inputs              jetcub.Inputs         u1 [N/s], u2 [rad/s]
/lemma1              jetcub.Lemma1         V, V1, V2, V3, Vdot, Vdot_closed, assumptions_hold,
                                           bounds_active, eq15_residual, eq20_residual,
                                           h_tilde_w, h_tilde_w_dot, skv
/feasibility         jetcub.Feasibility    sigma_A_Bbar (6), sigma_Jw (3)
/qp                  jetcub.Qp             status, iterations, solve_time_us
/verdicts            foxglove.Log          one message per requirement (+ overall), at t0
==================== ===================== =================================================

Metadata records (every value JSON text): ``scenario`` (the Trace meta), ``lemma1`` (c0, c1,
^{G[B]}I_0 and the formula of V, so V is recomputable from /state and /reference alone),
``verdicts`` and ``provenance`` (when verdicts are given), ``jetcub`` (writer notes, evidence
gaps). Attachments: the URDF (when given) and the layout. The layout is also written beside the
file as ``<stem>.layout.json``. Both files are written to temporary names and renamed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ._atomic import atomic_path, atomic_write_text
from ._rot import R_to_quat_xyzw, quat_x_to
from .foxglove_layout import layout_json
from .schema import SchemaError, Verdicts, trace_problems, validate_verdicts
from .trace import Trace

#: arrow shaft length per newton of thrust [m/N] (130 N → 0.52 m)
THRUST_ARROW_M_PER_N = 0.004
WORLD = "world"

#: Trace rows that make V recomputable from the MCAP (see /state/momentum and /reference/attitude)
LEMMA1_INPUT_ROWS = ("G_B_h_w", "G_B_h_w_dot", "omega_d_dot")

V_FORMULA = ("V = 1/2 (c0+c1) tr(1 - R_d^T R) + 1/2 (c0+c1) h~^T I_0^-1 h~ + 1/2 |h~dot + skv + h~|^2 (eq. 21), "
             "R = R(/state/base.I_q_B), R_d = R(/reference/attitude.I_q_d), "
             "h~ = /state/momentum.G_B_h_w - I_0 /reference/attitude.d_omega_d, "
             "h~dot = /state/momentum.G_B_h_w_dot - I_0 /reference/attitude.d_omega_d_dot, "
             "skv = vee((R_d^T R - R^T R_d)/2), I_0 = lemma1.G_B_I0, c0 = lemma1.c0, c1 = lemma1.c1")


# --------------------------------------------------------------------------------------------
# JSON schemas (one visible place: topic -> schema name, description, fields)
# --------------------------------------------------------------------------------------------

def _f(kind: str, n: int | None, desc: str, nullable: bool = False) -> dict:
    base: dict[str, Any] = {"type": [kind, "null"] if nullable else kind}
    if n is None:
        return {**base, "description": desc}
    return {"type": "array", "items": base, "minItems": n, "maxItems": n, "description": desc}


def _schemas(m: int, n: int) -> dict[str, dict]:
    """topic -> JSON schema; ``m`` jets, ``n`` joints."""
    t = _f("number", None, "simulation time [s] of this control step")
    num = lambda k, d, nul=True: _f("number", k, d, nul)  # noqa: E731
    S = {
        "/state/base": ("jetcub.StateBase", "Base (root_link) state, inertial frame I", {
            "t": t, "I_p_B": num(3, "base origin position in I [m]", False),
            "I_q_B": num(4, "base orientation ^I R_B as a unit quaternion (x, y, z, w)", False),
            "I_v_B": num(3, "base origin velocity in I [m/s]"),
            "I_omega_B": num(3, "base angular velocity, I coordinates [rad/s]")}),
        "/state/com": ("jetcub.StateCom", "Centre of mass, inertial frame I", {
            "t": t, "I_p_G": num(3, "CoM position in I [m]", False), "I_v_G": num(3, "CoM velocity in I [m/s]"),
            "com_error": num(3, "I_p_G - I_p_G_ref in I [m]")}),
        "/state/momentum": ("jetcub.StateMomentum", "Angular momentum about the CoM, G[B] (body axes)", {
            "t": t, "G_B_h_w": num(3, "^{G[B]}h_omega, angular momentum about the CoM in body axes [kg m^2/s]"),
            "G_B_h_w_dot": num(3, "its time derivative as the controller evaluates it (G[B]) [N m]")}),
        "/state/joints": ("jetcub.StateJoints", "Joint positions and velocities (order: metadata scenario.joint_names)", {
            "t": t, "s": num(n, "joint positions [rad]"), "ds": num(n, "joint velocities [rad/s]")}),
        "/state/thrust": ("jetcub.StateThrust", "Jet thrusts (order: metadata scenario.jet_names)", {
            "t": t, "T": num(m, "thrust magnitudes [N]"), "dT": num(m, "thrust rates [N/s] (see metadata jetcub.dT_source)")}),
        "/reference/com": ("jetcub.ReferenceCom", "CoM reference, inertial frame I", {
            "t": t, "I_p_G_ref": num(3, "desired CoM position in I [m]"),
            "I_v_G_ref": num(3, "desired CoM velocity in I [m/s]")}),
        "/reference/attitude": ("jetcub.ReferenceAttitude", "Attitude reference R_d and its body rates", {
            "t": t, "I_q_d": num(4, "desired base orientation ^I R_d as a unit quaternion (x, y, z, w)", False),
            "d_omega_d": num(3, "desired angular velocity omega_d in desired-body axes [rad/s]"),
            "d_omega_d_dot": num(3, "its time derivative [rad/s^2] (null if the Trace has no omega_d_dot)")}),
        "/attitude": ("jetcub.Attitude", "Scenario attitude angles (controller.references convention) [deg]", {
            "t": t, **{a: _f("number", None, f"actual {a} [deg], on the 360-degree branch nearest {a}_ref", True)
                       for a in ("roll", "pitch", "yaw")},
            **{f"{a}_ref": _f("number", None, f"reference {a} [deg] (continuous)", True)
               for a in ("roll", "pitch", "yaw")}}),
        "/inputs": ("jetcub.Inputs", "Controller outputs held over the control period", {
            "t": t, "u1": num(m, "thrust rates u1 [N/s]"), "u2": num(n, "joint velocities u2 [rad/s]")}),
        "/lemma1": ("jetcub.Lemma1", "Lemma 1 (task-based controller; null for the momentum-based one)", {
            "t": t, "V": num(None, "Lyapunov function V (21)"), "V1": num(None, "1/2 (c0+c1) tr(1 - R_d^T R)"),
            "V2": num(None, "1/2 (c0+c1) h~^T I_0^-1 h~"), "V3": num(None, "1/2 |h~dot + skv + h~|^2"),
            "Vdot": num(None, "dV/dt from (22) along the measured state"),
            "Vdot_closed": num(None, "dV/dt closed form (23)"),
            "assumptions_hold": _f("boolean", None, "Lemma 1's assumptions hold at this step (null: not recorded)", True),
            "bounds_active": _f("boolean", None, "a QP bound (7b) changes the optimum", True),
            "eq15_residual": num(None, "|^{G[B]}h_omega - I_0 ^B omega_B| (15) [kg m^2/s]"),
            "eq20_residual": num(None, "|sigma_bar + A u1 + B_bar u3| (20)"),
            "h_tilde_w": num(3, "h~ (17a), G[B] [kg m^2/s]"), "h_tilde_w_dot": num(3, "h~dot, G[B] [N m]"),
            "skv": num(3, "vee(skew(R_d^T R)) (18b)")}),
        "/feasibility": ("jetcub.Feasibility", "Rank conditions", {
            "t": t, "sigma_A_Bbar": num(6, "singular values of [A B_bar] (20), descending"),
            "sigma_Jw": num(3, "singular values of J_bar_omega^s (16), descending")}),
        "/qp": ("jetcub.Qp", "QP (7) solve", {
            "t": t, "status": _f("integer", None, "0 solved, else failed (safe input applied)", True),
            "iterations": _f("integer", None, "OSQP iterations", True),
            "solve_time_us": num(None, "solve time [microseconds]")}),
    }
    return {topic: {"title": name, "description": desc, "type": "object", "properties": props,
                    "required": list(props)} for topic, (name, desc, props) in S.items()}


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def _vals(a: Any) -> Any:
    """JSON-ready: ndarray -> list with NaN/inf -> None; numpy scalars -> Python."""
    a = np.asarray(a)
    if a.dtype == np.bool_:
        return a.tolist()
    if np.issubdtype(a.dtype, np.integer):
        return a.tolist()
    a = a.astype(float)
    if np.all(np.isfinite(a)):
        return a.tolist()
    return np.where(np.isfinite(a), a, None).tolist() if a.ndim else None


def _dump(msg: dict) -> bytes:
    return json.dumps(msg, allow_nan=False, separators=(",", ":")).encode("utf-8")


def _meta_text(v: Any) -> str:
    """A metadata value as JSON text (strings quoted), NaN as null."""
    return json.dumps(_plain(v), allow_nan=False)


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return _vals(v)
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return _plain(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


JET_COLORS = ((0.12, 0.47, 0.71), (0.84, 0.15, 0.16), (0.17, 0.63, 0.17), (0.58, 0.40, 0.74))


# --------------------------------------------------------------------------------------------
# the writer
# --------------------------------------------------------------------------------------------

def write_mcap(trace: Trace, path: str | Path, verdicts: Verdicts | Mapping | None = None,
               urdf_path: str | Path | None = None, *, layout: bool = True) -> Path:
    """Write ``trace`` as an MCAP at ``path`` (module docstring), atomically; return ``path``.

    ``verdicts``: the verdicts (dict of issue 5 §5 or :class:`~reports.schema.Verdicts`), logged
    on /verdicts and stored as metadata. ``urdf_path``: the robot URDF, attached. ``layout``:
    also write ``<stem>.layout.json`` beside the file. Raises :class:`~reports.schema.SchemaError`
    on a malformed Trace or verdicts, FileNotFoundError for a missing URDF."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
    from foxglove.messages import (ArrowPrimitive, Color, FrameTransform, FrameTransforms, LinePrimitive,
                                   LinePrimitiveLineType, Log, LogLevel, Point3, Pose, Quaternion, SceneEntity,
                                   SceneUpdate, SpherePrimitive, Timestamp, Vector3)

    path = Path(path)
    if not isinstance(trace, Trace):
        raise SchemaError("trace", [f"trace: expected a reports.trace.Trace, got {type(trace).__name__}"])
    problems = trace_problems(trace)
    required = ("I_p_B", "I_R_B")
    problems += [f"trace.rows.{r}: missing (required for /tf and /state/base)" for r in required if r not in trace.rows]
    if problems:
        raise SchemaError("trace", problems)
    ver = validate_verdicts(verdicts) if verdicts is not None else None
    urdf_bytes = None
    if urdf_path is not None:
        up = Path(urdf_path)
        if not up.is_file():
            raise FileNotFoundError(f"urdf_path: file {str(up)!r} does not exist")
        urdf_bytes = up.read_bytes()

    rows, meta = trace.rows, trace.meta
    t = np.asarray(rows["t"], dtype=float)
    N = t.size
    R = lambda name: np.asarray(rows[name]) if name in rows else None  # noqa: E731
    T = R("T")
    m = T.shape[1] if T is not None else len(meta.get("jet_names") or [])
    s_rows = R("s")
    n = s_rows.shape[1] if s_rows is not None else len(meta.get("joint_names") or [])
    nan3, nanm, nann = np.full(3, np.nan), np.full(m, np.nan), np.full(n, np.nan)

    def row(name: str, k: int, fill: np.ndarray | float = np.nan):
        a = rows.get(name)
        return a[k] if a is not None else fill

    # quaternions (representation change only)
    I_q_B = np.array([R_to_quat_xyzw(x) for x in rows["I_R_B"]])
    I_q_d = np.array([R_to_quat_xyzw(x) for x in rows["I_R_d"]]) if "I_R_d" in rows else None
    if "dT" in rows:
        dT, dT_source = np.asarray(rows["dT"], dtype=float), "Trace row dT (plant thrust rate)"
    elif T is not None:
        dT = np.vstack([np.full((1, m), np.nan), np.diff(T, axis=0) / np.diff(t)[:, None]]) if N > 1 else np.full((1, m), np.nan)
        dT_source = "backward difference (T_k - T_{k-1}) / (t_k - t_{k-1}) of the Trace row T (no dT row)"
    else:
        dT, dT_source = None, "unavailable"
    have_momentum = all(r in rows for r in ("G_B_h_w", "G_B_h_w_dot"))
    missing = [r for r in LEMMA1_INPUT_ROWS if r not in rows] + (["meta.G_B_I0"] if "G_B_I0" not in meta else [])
    if "assumptions_hold" not in rows:
        missing.append("assumptions_hold")
    link_names = list(meta.get("link_names") or [])
    link_parents = list(meta.get("link_parents") or [])
    link_p, link_q = R("link_p"), R("link_q")
    have_links = link_p is not None and link_q is not None and len(link_names) == link_p.shape[1]
    base_name = link_names[0] if link_names else "root_link"
    jet_p, jet_l = R("jet_p"), R("jet_l")
    schemas = _schemas(m, n)

    with atomic_path(path) as tmp:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx)
        try:
            ch = {topic: foxglove.Channel(topic, schema=sch, context=ctx) for topic, sch in schemas.items()
                  if topic != "/state/momentum" or have_momentum}
            tf_ch = FrameTransformsChannel("/tf", context=ctx)
            scene_ch = SceneUpdateChannel("/thrust", context=ctx)
            log_ch = LogChannel("/verdicts", context=ctx)

            # ---- metadata and attachments
            J = _meta_text
            writer.write_metadata("scenario", {str(k): J(v) for k, v in meta.items()} or {"empty": J(True)})
            writer.write_metadata("lemma1", {
                "c0": J(meta.get("c0")), "c1": J(meta.get("c1")), "G_B_I0": J(meta.get("G_B_I0")),
                "G_B_I0_description": J("^{G[B]}I_0 = ^{G[B]}I(t=0) (15), 3x3 nested rows [kg m^2]"),
                "V_formula": J(V_FORMULA), "controller": J(meta.get("controller"))})
            writer.write_metadata("jetcub", {
                "writer": J("reports.mcap_writer.write_mcap"), "steps": J(N),
                "log_time": J("simulation time t since t = 0 [ns]"), "world_frame": J(WORLD),
                "thrust_arrow_m_per_N": J(THRUST_ARROW_M_PER_N), "dT_source": J(dT_source),
                "missing_rows": J(missing),
                "V_recomputable": J(not [x for x in missing if x != "assumptions_hold"])})
            if ver is not None:
                vd = ver.to_dict()
                writer.write_metadata("verdicts", {
                    "suite_version": json.dumps(ver.suite_version), "passed": json.dumps(ver.passed),
                    **{r["id"]: json.dumps({k: r[k] for k in ("status", "title", "source", "threshold", "measured",
                                                              "evidence")}) for r in vd["requirements"]}})
                writer.write_metadata("provenance", {k: J(v) for k, v in vd["provenance"].items()})
            if urdf_bytes is not None:
                writer.attach(log_time=_ns(t[0]), create_time=_ns(t[0]), name=Path(urdf_path).name,
                              media_type="application/xml", data=urdf_bytes)
            writer.attach(log_time=_ns(t[0]), create_time=_ns(t[0]), name="jetcub.layout.json",
                          media_type="application/json", data=layout_json().encode("utf-8"))

            # ---- verdicts as Log messages at the first step
            ts0 = Timestamp(_ns(t[0]) // 10**9, _ns(t[0]) % 10**9)
            if ver is not None:
                log_ch.log(Log(timestamp=ts0, level=LogLevel.Info if ver.passed else LogLevel.Error,
                               message=f"overall: {'PASS' if ver.passed else 'FAIL'} (suite {ver.suite_version}, "
                                       f"{len(ver.requirements)} requirements)", name="jetcub.verdicts"),
                           log_time=_ns(t[0]))
                for r in ver.requirements:
                    level = {"pass": LogLevel.Info, "fail": LogLevel.Error, "info": LogLevel.Warning}[r.status]
                    log_ch.log(Log(timestamp=ts0, level=level, name=r.id,
                                   message=f"{r.id} {r.status.upper()}: {r.title} — measured "
                                           f"{json.dumps(r.measured)} (threshold {json.dumps(r.threshold)}; "
                                           f"{r.source})"), log_time=_ns(t[0]))
            if missing:
                log_ch.log(Log(timestamp=ts0, level=LogLevel.Warning, name="jetcub.evidence",
                               message="Trace rows not recorded: " + ", ".join(missing)), log_time=_ns(t[0]))

            rpy, rpy_ref = R("rpy"), R("rpy_ref")
            if rpy is not None and rpy_ref is not None:
                ref_deg = np.degrees(rpy_ref)
                act_deg = ref_deg + _wrap_deg(np.degrees(rpy) - ref_deg)
            else:
                ref_deg = act_deg = None
            idq = [0.0, 0.0, 0.0, 1.0]
            gray = Color(r=0.35, g=0.35, b=0.35, a=1.0)
            for k in range(N):
                lt = _ns(t[k])
                ts = Timestamp(lt // 10**9, lt % 10**9)
                tk = float(t[k])

                def log(topic: str, msg: dict, tk: float = tk, lt: int = lt):
                    if topic in ch:
                        ch[topic].log(_dump({"t": tk, **msg}), log_time=lt)

                # ---- /tf
                tfs = []
                if have_links:
                    for i, name in enumerate(link_names):
                        p, q = link_p[k, i], link_q[k, i]
                        tfs.append(FrameTransform(timestamp=ts, parent_frame_id=WORLD, child_frame_id=name,
                                                  translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                  rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                                      w=float(q[3]))))
                else:
                    p, q = rows["I_p_B"][k], I_q_B[k]
                    tfs.append(FrameTransform(timestamp=ts, parent_frame_id=WORLD, child_frame_id=base_name,
                                              translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                              rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                                  w=float(q[3]))))
                extra = [("com", row("I_p_G", k, None), idq), ("com_ref", row("I_p_G_ref", k, None), idq)]
                if I_q_d is not None:
                    extra.append(("root_link_desired", rows["I_p_B"][k], I_q_d[k]))
                for name, p, q in extra:
                    if p is None:
                        continue
                    tfs.append(FrameTransform(timestamp=ts, parent_frame_id=WORLD, child_frame_id=name,
                                              translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                              rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]),
                                                                  w=float(q[3]))))
                tf_ch.log(FrameTransforms(transforms=tfs), log_time=lt)

                # ---- /thrust: arrows, stick figure, CoM spheres
                entities = []
                if jet_p is not None and jet_l is not None and T is not None:
                    arrows = []
                    for j in range(m):
                        q = quat_x_to(jet_l[k, j])
                        c = JET_COLORS[j % len(JET_COLORS)]
                        arrows.append(ArrowPrimitive(
                            pose=Pose(position=Vector3(x=float(jet_p[k, j, 0]), y=float(jet_p[k, j, 1]),
                                                       z=float(jet_p[k, j, 2])),
                                      orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))),
                            shaft_length=THRUST_ARROW_M_PER_N * max(float(T[k, j]), 0.0), shaft_diameter=0.03,
                            head_length=0.08, head_diameter=0.07, color=Color(r=c[0], g=c[1], b=c[2], a=0.9)))
                    entities.append(SceneEntity(timestamp=ts, frame_id=WORLD, id="thrust", arrows=arrows))
                if have_links:
                    pts = []
                    for i, parent in enumerate(link_parents):
                        if parent is None or parent not in link_names:
                            continue
                        a, b = link_p[k, link_names.index(parent)], link_p[k, i]
                        pts += [Point3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                                Point3(x=float(b[0]), y=float(b[1]), z=float(b[2]))]
                    entities.append(SceneEntity(timestamp=ts, frame_id=WORLD, id="stick_figure", lines=[
                        LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.025, points=pts, color=gray,
                                      pose=Pose(position=Vector3(x=0, y=0, z=0),
                                                orientation=Quaternion(x=0, y=0, z=0, w=1)))]))
                spheres = []
                for name, color, size in (("I_p_G", Color(r=0.1, g=0.3, b=0.9, a=1.0), 0.08),
                                          ("I_p_G_ref", Color(r=0.1, g=0.7, b=0.2, a=0.5), 0.1)):
                    if name in rows:
                        p = rows[name][k]
                        spheres.append(SpherePrimitive(
                            pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                      orientation=Quaternion(x=0, y=0, z=0, w=1)),
                            size=Vector3(x=size, y=size, z=size), color=color))
                if spheres:
                    entities.append(SceneEntity(timestamp=ts, frame_id=WORLD, id="com", spheres=spheres))
                scene_ch.log(SceneUpdate(entities=entities), log_time=lt)

                # ---- JSON channels
                log("/state/base", {"I_p_B": _vals(rows["I_p_B"][k]), "I_q_B": _vals(I_q_B[k]),
                                    "I_v_B": _vals(row("I_v_B", k, nan3)), "I_omega_B": _vals(row("I_omega_B", k, nan3))})
                log("/state/com", {"I_p_G": _vals(row("I_p_G", k, nan3)), "I_v_G": _vals(row("I_v_G", k, nan3)),
                                   "com_error": _vals(row("com_error", k, nan3))})
                if have_momentum:
                    log("/state/momentum", {"G_B_h_w": _vals(rows["G_B_h_w"][k]),
                                            "G_B_h_w_dot": _vals(rows["G_B_h_w_dot"][k])})
                log("/state/joints", {"s": _vals(row("s", k, nann)), "ds": _vals(row("ds", k, nann))})
                log("/state/thrust", {"T": _vals(row("T", k, nanm)),
                                      "dT": _vals(dT[k] if dT is not None else nanm)})
                log("/reference/com", {"I_p_G_ref": _vals(row("I_p_G_ref", k, nan3)),
                                       "I_v_G_ref": _vals(row("I_v_G_ref", k, nan3))})
                if I_q_d is not None:
                    log("/reference/attitude", {"I_q_d": _vals(I_q_d[k]), "d_omega_d": _vals(row("omega_d", k, nan3)),
                                                "d_omega_d_dot": _vals(row("omega_d_dot", k, nan3))})
                if act_deg is not None:
                    log("/attitude", {**{a: float(act_deg[k, i]) for i, a in enumerate(("roll", "pitch", "yaw"))},
                                      **{f"{a}_ref": float(ref_deg[k, i]) for i, a in enumerate(("roll", "pitch", "yaw"))}})
                log("/inputs", {"u1": _vals(row("u1", k, nanm)), "u2": _vals(row("u2", k, nann))})
                hold = rows.get("assumptions_hold")
                ba = rows.get("bounds_active")
                log("/lemma1", {
                    **{x: _vals(row(x, k)) for x in ("V", "V1", "V2", "V3", "Vdot", "Vdot_closed", "eq15_residual")},
                    "eq20_residual": _vals(row("eq20_residual", k, row("residual", k))),
                    "assumptions_hold": None if hold is None else bool(hold[k]),
                    "bounds_active": None if ba is None else bool(ba[k]),
                    **{x: _vals(row(x, k, nan3)) for x in ("h_tilde_w", "h_tilde_w_dot", "skv")}})
                log("/feasibility", {"sigma_A_Bbar": _vals(row("sv_A_B", k, np.full(6, np.nan))),
                                     "sigma_Jw": _vals(row("sv_Jw", k, nan3))})
                qs, qi = rows.get("qp_status"), rows.get("qp_iterations")
                log("/qp", {"status": None if qs is None else int(qs[k]), "iterations": None if qi is None else int(qi[k]),
                            "solve_time_us": _vals(1e6 * float(row("qp_solve_time_s", k)))})
        finally:
            writer.close()
    if layout:
        atomic_write_text(layout_path_for(path), layout_json())
    return path


def layout_path_for(mcap_path: str | Path) -> Path:
    """Where :func:`write_mcap` puts the layout of ``mcap_path``: ``<stem>.layout.json`` beside it."""
    p = Path(mcap_path)
    return p.with_name(p.stem + ".layout.json")
