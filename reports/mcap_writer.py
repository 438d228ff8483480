"""Foxglove-ready MCAP of one simulated run: :func:`write_mcap`.

Log time of every message = the Trace's simulation time t [ns since t = 0]; message timestamps
(FrameTransform, SceneEntity, Log) carry the same value, so the 3D panel and the plots agree.

Channels (JSON-schema channels have an explicit schema name ``jetcub.<Name>``, their schemas in
:mod:`reports.mcap_schemas`; every field's description gives its unit and frame; NaN — a quantity
that does not apply to the controller — is written as null):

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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from controller.frames import R_to_quat_xyzw, quat_x_to

from .atomic import atomic_path, atomic_write_text
from .bundle import trace_problems
from .foxglove_layout import layout_json
from .mcap_schemas import channel_schemas
from .trace import Trace
from .validation import SchemaError
from .verdicts import Verdicts, validate_verdicts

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
    # numpy's stubs have no overload of where() with a None branch (an object array)
    return np.where(np.isfinite(a), a, None).tolist() if a.ndim else None  # type: ignore[attr-defined]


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

def _check_inputs(trace: Trace, verdicts, urdf_path) -> tuple[Verdicts | None, bytes | None]:
    """The validated verdicts and the URDF's bytes; SchemaError / FileNotFoundError otherwise."""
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
    return ver, urdf_bytes


class _View:
    """The Trace's rows as the writer reads them (arrays, sizes, derived representations)."""

    def __init__(self, trace: Trace):
        rows, meta = trace.rows, trace.meta
        self.rows, self.meta = rows, meta
        self.t = np.asarray(rows["t"], dtype=float)
        self.N = self.t.size
        self.T = self.get("T")
        self.m = self.T.shape[1] if self.T is not None else len(meta.get("jet_names") or [])
        s_rows = self.get("s")
        self.n = s_rows.shape[1] if s_rows is not None else len(meta.get("joint_names") or [])
        self.nan3, self.nanm, self.nann = np.full(3, np.nan), np.full(self.m, np.nan), np.full(self.n, np.nan)
        # quaternions (representation change only)
        self.I_q_B = np.array([R_to_quat_xyzw(x) for x in rows["I_R_B"]])
        self.I_q_d = np.array([R_to_quat_xyzw(x) for x in rows["I_R_d"]]) if "I_R_d" in rows else None
        self.dT: np.ndarray | None
        if "dT" in rows:
            self.dT, self.dT_source = np.asarray(rows["dT"], dtype=float), "Trace row dT (plant thrust rate)"
        elif self.T is not None:
            t, T, m = self.t, self.T, self.m
            self.dT = (np.vstack([np.full((1, m), np.nan), np.diff(T, axis=0) / np.diff(t)[:, None]]) if self.N > 1
                       else np.full((1, m), np.nan))
            self.dT_source = "backward difference (T_k - T_{k-1}) / (t_k - t_{k-1}) of the Trace row T (no dT row)"
        else:
            self.dT, self.dT_source = None, "unavailable"
        self.have_momentum = all(r in rows for r in ("G_B_h_w", "G_B_h_w_dot"))
        self.missing = [r for r in LEMMA1_INPUT_ROWS if r not in rows] + (["meta.G_B_I0"] if "G_B_I0" not in meta
                                                                          else [])
        if "assumptions_hold" not in rows:
            self.missing.append("assumptions_hold")
        self.link_names = list(meta.get("link_names") or [])
        self.link_parents = list(meta.get("link_parents") or [])
        self.link_p, self.link_q = self.get("link_p"), self.get("link_q")
        self.have_links = (self.link_p is not None and self.link_q is not None
                           and len(self.link_names) == self.link_p.shape[1])
        self.base_name = self.link_names[0] if self.link_names else "root_link"
        self.jet_p, self.jet_l = self.get("jet_p"), self.get("jet_l")
        rpy, rpy_ref = self.get("rpy"), self.get("rpy_ref")
        self.ref_deg: np.ndarray | None
        self.act_deg: np.ndarray | None
        if rpy is not None and rpy_ref is not None:
            self.ref_deg = np.degrees(rpy_ref)
            self.act_deg = self.ref_deg + _wrap_deg(np.degrees(rpy) - self.ref_deg)
        else:
            self.ref_deg = self.act_deg = None

    def get(self, name: str) -> np.ndarray | None:
        return np.asarray(self.rows[name]) if name in self.rows else None

    def row(self, name: str, k: int, fill: Any = np.nan):
        a = self.rows.get(name)
        return a[k] if a is not None else fill


def _write_metadata(writer, v: _View, ver: Verdicts | None, urdf_path, urdf_bytes: bytes | None) -> None:
    """The metadata records and the attachments (module docstring)."""
    J, meta, t0 = _meta_text, v.meta, _ns(v.t[0])
    writer.write_metadata("scenario", {str(k): J(x) for k, x in meta.items()} or {"empty": J(True)})
    writer.write_metadata("lemma1", {
        "c0": J(meta.get("c0")), "c1": J(meta.get("c1")), "G_B_I0": J(meta.get("G_B_I0")),
        "G_B_I0_description": J("^{G[B]}I_0 = ^{G[B]}I(t=0) (15), 3x3 nested rows [kg m^2]"),
        "V_formula": J(V_FORMULA), "controller": J(meta.get("controller"))})
    writer.write_metadata("jetcub", {
        "writer": J("reports.mcap_writer.write_mcap"), "steps": J(v.N),
        "log_time": J("simulation time t since t = 0 [ns]"), "world_frame": J(WORLD),
        "thrust_arrow_m_per_N": J(THRUST_ARROW_M_PER_N), "dT_source": J(v.dT_source),
        "missing_rows": J(v.missing), "V_recomputable": J(not [x for x in v.missing if x != "assumptions_hold"])})
    if ver is not None:
        vd = ver.to_dict()
        writer.write_metadata("verdicts", {
            "suite_version": json.dumps(ver.suite_version), "passed": json.dumps(ver.passed),
            "exit_code": json.dumps(vd["exit_code"]),
            **{r["id"]: json.dumps({k: r[k] for k in ("status", "title", "source", "threshold", "measured", "value",
                                                      "evidence", "reason") if k in r})
               for r in vd["requirements"]}})
        writer.write_metadata("provenance", {k: J(x) for k, x in vd["provenance"].items()})
    if urdf_bytes is not None:
        writer.attach(log_time=t0, create_time=t0, name=Path(urdf_path).name, media_type="application/xml",
                      data=urdf_bytes)
    writer.attach(log_time=t0, create_time=t0, name="jetcub.layout.json", media_type="application/json",
                  data=layout_json().encode("utf-8"))


def _log_verdicts(log_ch, v: _View, ver: Verdicts | None) -> None:
    """The verdicts as Log messages at the first step (one per requirement, plus the overall one)."""
    from foxglove.messages import Log, LogLevel, Timestamp

    lt = _ns(v.t[0])
    ts0 = Timestamp(lt // 10**9, lt % 10**9)
    if ver is not None:
        overall = {0: "PASS", 1: "FAIL", 3: "ERROR"}[ver.exit_code]
        log_ch.log(Log(timestamp=ts0, level=LogLevel.Info if ver.passed else LogLevel.Error,
                       message=f"overall: {overall} (suite {ver.suite_version}, {len(ver.requirements)} requirements)",
                       name="jetcub.verdicts"), log_time=lt)
        for r in ver.requirements:
            level = {"pass": LogLevel.Info, "fail": LogLevel.Error, "info": LogLevel.Warning, "error": LogLevel.Error,
                     "n/a": LogLevel.Debug}[r.status]
            why = f" [{r.reason}]" if r.reason else ""
            log_ch.log(Log(timestamp=ts0, level=level, name=r.id,
                           message=f"{r.id} {r.status.upper()}: {r.title} — measured {json.dumps(r.measured)} "
                                   f"(threshold {json.dumps(r.threshold)}; {r.source}){why}"), log_time=lt)
    if v.missing:
        log_ch.log(Log(timestamp=ts0, level=LogLevel.Warning, name="jetcub.evidence",
                       message="Trace rows not recorded: " + ", ".join(v.missing)), log_time=lt)


def _transform(ts, name: str, p, q):
    from foxglove.messages import FrameTransform, Quaternion, Vector3

    return FrameTransform(timestamp=ts, parent_frame_id=WORLD, child_frame_id=name,
                          translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                          rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _tf_message(v: _View, k: int, ts):
    """/tf at step k: every link (or the base alone), the CoM, its reference and R_d at the base."""
    from foxglove.messages import FrameTransforms

    if v.have_links:
        assert v.link_p is not None and v.link_q is not None  # have_links
        tfs = [_transform(ts, name, v.link_p[k, i], v.link_q[k, i]) for i, name in enumerate(v.link_names)]
    else:
        tfs = [_transform(ts, v.base_name, v.rows["I_p_B"][k], v.I_q_B[k])]
    idq = (0.0, 0.0, 0.0, 1.0)
    extra = [("com", v.row("I_p_G", k, None), idq), ("com_ref", v.row("I_p_G_ref", k, None), idq)]
    if v.I_q_d is not None:
        extra.append(("root_link_desired", v.rows["I_p_B"][k], v.I_q_d[k]))
    tfs += [_transform(ts, name, p, q) for name, p, q in extra if p is not None]
    return FrameTransforms(transforms=tfs)


def _pose(p, q=(0.0, 0.0, 0.0, 1.0)):
    from foxglove.messages import Pose, Quaternion, Vector3

    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _scene_message(v: _View, k: int, ts):
    """/thrust at step k: the thrust arrows, the stick figure, the CoM spheres."""
    from foxglove.messages import (
        ArrowPrimitive,
        Color,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        Vector3,
    )

    entities = []
    if v.jet_p is not None and v.jet_l is not None and v.T is not None:
        arrows = []
        for j in range(v.m):
            c = JET_COLORS[j % len(JET_COLORS)]
            arrows.append(ArrowPrimitive(pose=_pose(v.jet_p[k, j], quat_x_to(v.jet_l[k, j])),
                                         shaft_length=THRUST_ARROW_M_PER_N * max(float(v.T[k, j]), 0.0),
                                         shaft_diameter=0.03, head_length=0.08, head_diameter=0.07,
                                         color=Color(r=c[0], g=c[1], b=c[2], a=0.9)))
        entities.append(SceneEntity(timestamp=ts, frame_id=WORLD, id="thrust", arrows=arrows))
    if v.have_links:
        assert v.link_p is not None  # have_links
        pts = []
        for i, parent in enumerate(v.link_parents):
            if parent is None or parent not in v.link_names:
                continue
            a, b = v.link_p[k, v.link_names.index(parent)], v.link_p[k, i]
            pts += [Point3(x=float(a[0]), y=float(a[1]), z=float(a[2])), Point3(x=float(b[0]), y=float(b[1]),
                                                                               z=float(b[2]))]
        entities.append(SceneEntity(timestamp=ts, frame_id=WORLD, id="stick_figure", lines=[
            LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.025, points=pts,
                          color=Color(r=0.35, g=0.35, b=0.35, a=1.0), pose=_pose((0.0, 0.0, 0.0)))]))
    spheres = [SpherePrimitive(pose=_pose(v.rows[name][k]), size=Vector3(x=size, y=size, z=size), color=color)
               for name, color, size in (("I_p_G", Color(r=0.1, g=0.3, b=0.9, a=1.0), 0.08),
                                         ("I_p_G_ref", Color(r=0.1, g=0.7, b=0.2, a=0.5), 0.1)) if name in v.rows]
    if spheres:
        entities.append(SceneEntity(timestamp=ts, frame_id=WORLD, id="com", spheres=spheres))
    return SceneUpdate(entities=entities)


def _json_messages(v: _View, k: int) -> dict[str, dict]:
    """topic -> message (without t) of the JSON channels at step k."""
    row, rows = v.row, v.rows
    nan3, nanm, nann = v.nan3, v.nanm, v.nann
    out = {
        "/state/base": {"I_p_B": _vals(rows["I_p_B"][k]), "I_q_B": _vals(v.I_q_B[k]),
                        "I_v_B": _vals(row("I_v_B", k, nan3)), "I_omega_B": _vals(row("I_omega_B", k, nan3))},
        "/state/com": {"I_p_G": _vals(row("I_p_G", k, nan3)), "I_v_G": _vals(row("I_v_G", k, nan3)),
                       "com_error": _vals(row("com_error", k, nan3))},
        "/state/joints": {"s": _vals(row("s", k, nann)), "ds": _vals(row("ds", k, nann))},
        "/state/thrust": {"T": _vals(row("T", k, nanm)), "dT": _vals(v.dT[k] if v.dT is not None else nanm)},
        "/reference/com": {"I_p_G_ref": _vals(row("I_p_G_ref", k, nan3)),
                           "I_v_G_ref": _vals(row("I_v_G_ref", k, nan3))},
        "/inputs": {"u1": _vals(row("u1", k, nanm)), "u2": _vals(row("u2", k, nann))},
    }
    if v.have_momentum:
        out["/state/momentum"] = {"G_B_h_w": _vals(rows["G_B_h_w"][k]), "G_B_h_w_dot": _vals(rows["G_B_h_w_dot"][k])}
    if v.I_q_d is not None:
        out["/reference/attitude"] = {"I_q_d": _vals(v.I_q_d[k]), "d_omega_d": _vals(row("omega_d", k, nan3)),
                                      "d_omega_d_dot": _vals(row("omega_d_dot", k, nan3))}
    if v.act_deg is not None and v.ref_deg is not None:  # both or neither
        out["/attitude"] = {**{a: float(v.act_deg[k, i]) for i, a in enumerate(("roll", "pitch", "yaw"))},
                            **{f"{a}_ref": float(v.ref_deg[k, i]) for i, a in enumerate(("roll", "pitch", "yaw"))}}
    hold, ba = rows.get("assumptions_hold"), rows.get("bounds_active")
    out["/lemma1"] = {
        **{x: _vals(row(x, k)) for x in ("V", "V1", "V2", "V3", "Vdot", "Vdot_closed", "eq15_residual")},
        "eq20_residual": _vals(row("eq20_residual", k, row("residual", k))),
        "assumptions_hold": None if hold is None else bool(hold[k]),
        "bounds_active": None if ba is None else bool(ba[k]),
        **{x: _vals(row(x, k, nan3)) for x in ("h_tilde_w", "h_tilde_w_dot", "skv")}}
    out["/feasibility"] = {"sigma_A_Bbar": _vals(row("sv_A_B", k, np.full(6, np.nan))),
                           "sigma_Jw": _vals(row("sv_Jw", k, nan3))}
    qs, qi = rows.get("qp_status"), rows.get("qp_iterations")
    out["/qp"] = {"status": None if qs is None else int(qs[k]), "iterations": None if qi is None else int(qi[k]),
                  "solve_time_us": _vals(1e6 * float(row("qp_solve_time_s", k)))}
    return out


def write_mcap(trace: Trace, path: str | Path, verdicts: Verdicts | Mapping | None = None,
               urdf_path: str | Path | None = None, *, layout: bool = True,
               extra: Mapping[str, tuple[dict, np.ndarray, list[dict]]] | None = None) -> Path:
    """Write ``trace`` as an MCAP at ``path`` (module docstring), atomically; return ``path``.

    ``verdicts``: the verdicts (a verdicts.json dict or :class:`~reports.verdicts.Verdicts`), logged
    on /verdicts and stored as metadata. ``urdf_path``: the robot URDF, attached. ``layout``:
    also write ``<stem>.layout.json`` beside the file. ``extra``: further JSON channels,
    {topic: (JSON schema, times [s], messages)} (e.g. /robustness from the STL monitors). Raises
    :class:`~reports.validation.SchemaError` on a malformed Trace or verdicts, FileNotFoundError
    for a missing URDF."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
    from foxglove.messages import Timestamp

    path = Path(path)
    ver, urdf_bytes = _check_inputs(trace, verdicts, urdf_path)
    v = _View(trace)
    schemas = channel_schemas(v.m, v.n)
    with atomic_path(path) as tmp:
        ctx = foxglove.Context()
        writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx)
        try:
            ch = {topic: foxglove.Channel(topic, schema=sch, context=ctx) for topic, sch in schemas.items()
                  if topic != "/state/momentum" or v.have_momentum}
            tf_ch = FrameTransformsChannel("/tf", context=ctx)
            scene_ch = SceneUpdateChannel("/thrust", context=ctx)
            log_ch = LogChannel("/verdicts", context=ctx)
            _write_metadata(writer, v, ver, urdf_path, urdf_bytes)
            _log_verdicts(log_ch, v, ver)
            for k in range(v.N):
                lt = _ns(v.t[k])
                ts = Timestamp(lt // 10**9, lt % 10**9)
                tf_ch.log(_tf_message(v, k, ts), log_time=lt)
                scene_ch.log(_scene_message(v, k, ts), log_time=lt)
                for topic, msg in _json_messages(v, k).items():
                    if topic in ch:
                        ch[topic].log(_dump({"t": float(v.t[k]), **msg}), log_time=lt)
            for topic, (schema, times, messages) in (extra or {}).items():
                c = foxglove.Channel(topic, schema=schema, context=ctx)
                for tk, msg in zip(times, messages):
                    c.log(_dump({"t": float(tk), **_plain(msg)}), log_time=_ns(tk))
        finally:
            writer.close()
    if layout:
        atomic_write_text(layout_path_for(path), layout_json())
    return path


def layout_path_for(mcap_path: str | Path) -> Path:
    """Where :func:`write_mcap` puts the layout of ``mcap_path``: ``<stem>.layout.json`` beside it."""
    p = Path(mcap_path)
    return p.with_name(p.stem + ".layout.json")
