"""A recorded MCAP back as a Trace (:func:`read_trace`), for monitors (``jetcub monitor``): the
inverse of :mod:`reports.mcap_writer` on its JSON channels — an MCAP from jetcub, or from another
simulator or a flight logger writing the same channels (docs/mcap-schema.md).

The mapping, channel.field -> Trace row (:data:`FIELDS`; units and frames as in the writer's
schema descriptions, SI unless stated)::

  /state/base          t -> t [s]; I_p_B [m]; I_q_B (x, y, z, w) -> I_R_B; I_v_B [m/s]; I_omega_B [rad/s]
  /state/com           I_p_G, I_v_G, com_error (= I_p_G − I_p_G_ref) [m, m/s]
  /state/momentum      G_B_h_w [kg m^2/s], G_B_h_w_dot [N m]
  /state/joints        s [rad], ds [rad/s]
  /state/thrust        T [N], dT [N/s]
  /reference/com       I_p_G_ref [m], I_v_G_ref [m/s]
  /reference/attitude  I_q_d -> I_R_d; d_omega_d -> omega_d [rad/s]; d_omega_d_dot -> omega_d_dot [rad/s^2]
  /attitude            roll, pitch, yaw [deg] -> rpy [rad]; roll_ref, pitch_ref, yaw_ref [deg] -> rpy_ref [rad]
  /inputs              u1 [N/s], u2 [rad/s]
  /lemma1              V, V1, V2, V3, Vdot, Vdot_closed, assumptions_hold, bounds_active, eq15_residual,
                       eq20_residual, h_tilde_w, h_tilde_w_dot, skv
  /feasibility         sigma_A_Bbar -> sv_A_B; sigma_Jw -> sv_Jw
  /qp                  status -> qp_status; iterations -> qp_iterations; solve_time_us [µs] -> qp_solve_time_s [s]
  /qp/solution         u1_qp [N/s], u2_qp [rad/s], u1_qp_tol [N/s], u2_qp_tol [rad/s]  (the QP's solution
                       before any clip and OSQP's per-row tolerance: :func:`monitor_channels`)
  /plant/clips         thrust_clips, thrust_clip_max [N], joint_clips, joint_clip_max [rad/s],
                       rate_saturations -> plant_* (the plant's cumulative clip counters: :func:`monitor_channels`)
  derived              rot_error [rad]: the geodesic angle between I_R_B and I_R_d

Metadata record ``scenario``: the Trace meta (each value JSON text). Time base: /state/base (t,
I_p_B and I_q_B required); every other channel is read where its messages' log times are those
of /state/base (one message per control step; a sample it lacks is NaN there — a predicate on
it is violated, never passed — and a channel at other times is left out, with a note). A JSON
null is NaN. Channels with another message encoding (the Foxglove protobuf ones) are not read.
:func:`monitor_channels` writes /qp/solution and /plant/clips (through write_mcap's ``extra``)
so that a jetcub MCAP carries every row the suite's specs read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from controller.frames import quat_xyzw_to_R

from .trace import Trace
from .validation import SchemaError

BASE = "/state/base"
#: channel -> {field: (Trace row, conversion)}; conversions: None (as given), "quat" (x, y, z, w) -> a
#: rotation matrix, "deg" degrees -> rad, "us" microseconds -> s, "bool" (true/false; null not allowed)
FIELDS: dict[str, dict[str, tuple[str, str | None]]] = {
    "/state/base": {"t": ("t", None), "I_p_B": ("I_p_B", None), "I_q_B": ("I_R_B", "quat"),
                    "I_v_B": ("I_v_B", None), "I_omega_B": ("I_omega_B", None)},
    "/state/com": {"I_p_G": ("I_p_G", None), "I_v_G": ("I_v_G", None), "com_error": ("com_error", None)},
    "/state/momentum": {"G_B_h_w": ("G_B_h_w", None), "G_B_h_w_dot": ("G_B_h_w_dot", None)},
    "/state/joints": {"s": ("s", None), "ds": ("ds", None)},
    "/state/thrust": {"T": ("T", None), "dT": ("dT", None)},
    "/reference/com": {"I_p_G_ref": ("I_p_G_ref", None), "I_v_G_ref": ("I_v_G_ref", None)},
    "/reference/attitude": {"I_q_d": ("I_R_d", "quat"), "d_omega_d": ("omega_d", None),
                            "d_omega_d_dot": ("omega_d_dot", None)},
    "/attitude": {**{a: (f"rpy.{i}", "deg") for i, a in enumerate(("roll", "pitch", "yaw"))},
                  **{f"{a}_ref": (f"rpy_ref.{i}", "deg") for i, a in enumerate(("roll", "pitch", "yaw"))}},
    "/inputs": {"u1": ("u1", None), "u2": ("u2", None)},
    "/lemma1": {**{k: (k, None) for k in ("V", "V1", "V2", "V3", "Vdot", "Vdot_closed", "eq15_residual",
                                          "eq20_residual", "h_tilde_w", "h_tilde_w_dot", "skv")},
                "assumptions_hold": ("assumptions_hold", "bool"), "bounds_active": ("bounds_active", "bool")},
    "/feasibility": {"sigma_A_Bbar": ("sv_A_B", None), "sigma_Jw": ("sv_Jw", None)},
    "/qp": {"status": ("qp_status", None), "iterations": ("qp_iterations", None),
            "solve_time_us": ("qp_solve_time_s", "us")},
    "/qp/solution": {k: (k, None) for k in ("u1_qp", "u2_qp", "u1_qp_tol", "u2_qp_tol")},
    "/plant/clips": {k: (f"plant_{k}", None) for k in ("thrust_clips", "thrust_clip_max", "joint_clips",
                                                       "joint_clip_max", "rate_saturations")},
}

#: the channels :func:`monitor_channels` writes: topic -> (schema name, description, {field: (row, description)})
MONITOR_CHANNELS = {
    "/qp/solution": ("jetcub.QpSolution",
                     "The QP (7)'s solution before any clip, and OSQP's stated tolerance per row", {
        "u1_qp": ("u1_qp", "thrust rates of the QP's solution [N/s] (null where the QP failed)"),
        "u2_qp": ("u2_qp", "joint velocities of the QP's solution [rad/s] (null where the QP failed)"),
        "u1_qp_tol": ("u1_qp_tol", "OSQP's tolerance on each u1 row [N/s]"),
        "u2_qp_tol": ("u2_qp_tol", "OSQP's tolerance on each u2 row [rad/s]")}),
    "/plant/clips": ("jetcub.PlantClips", "The plant's clip counters, cumulative since t = 0", {
        "thrust_clips": ("plant_thrust_clips", "thrust clamps per jet (count)"),
        "thrust_clip_max": ("plant_thrust_clip_max", "largest thrust clamp so far per jet [N]"),
        "joint_clips": ("plant_joint_clips", "joint-limit clips per joint (count)"),
        "joint_clip_max": ("plant_joint_clip_max", "largest joint-velocity clip so far per joint [rad/s]"),
        "rate_saturations": ("plant_rate_saturations", "steps at the plant's thrust-rate limit (count)")}),
}


def _vals(a: np.ndarray) -> Any:
    a = np.asarray(a)
    if np.issubdtype(a.dtype, np.integer):
        return a.tolist()
    a = a.astype(float)
    # numpy's stubs have no overload of where() with a None branch (an object array)
    return (np.where(np.isfinite(a), a, None).tolist()  # type: ignore[call-overload]
            if a.ndim else (float(a) if np.isfinite(a) else None))


def monitor_channels(trace: Trace) -> dict[str, tuple[dict, np.ndarray, list[dict]]]:
    """The JSON channels besides write_mcap's own that the suite's specs read (/qp/solution,
    /plant/clips), for write_mcap's ``extra``: {topic: (JSON schema, t [s], messages)}; a channel
    is written when the Trace has at least one of its rows (a missing row: its field is null)."""
    t = np.asarray(trace["t"], dtype=float)
    out = {}
    for topic, (name, desc, fields) in MONITOR_CHANNELS.items():
        have = {f: np.asarray(trace[row]) for f, (row, _) in fields.items() if row in trace.rows}
        if not have:
            continue
        props = {"t": {"type": "number", "description": "simulation time [s] of this control step"},
                 **{f: {"type": ["array", "number", "null"], "description": d} for f, (_, d) in fields.items()}}
        schema = {"title": name, "description": desc, "type": "object", "properties": props, "required": list(props)}
        msgs = [{f: (_vals(have[f][k]) if f in have else None) for f in fields} for k in range(t.size)]
        out[topic] = (schema, t, msgs)
    return out


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------

def _array(values: list, what: str) -> np.ndarray:
    """Per-sample JSON values (numbers, lists of numbers, None) as a float array (None -> NaN)."""
    width = next((len(v) for v in values if isinstance(v, list)), None)
    out: list[Any] = []
    for v in values:
        if v is None:
            out.append(np.full(width, np.nan) if width is not None else np.nan)
        elif isinstance(v, list):
            if len(v) != width:
                raise SchemaError("mcap", [f"{what}: arrays of different lengths ({len(v)} vs {width})"])
            out.append([np.nan if x is None else x for x in v])
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise SchemaError("mcap", [f"{what}: expected numbers, lists of numbers or null, got {v!r}"])
        else:
            out.append(v if width is None else np.full(width, np.nan))
    try:
        return np.asarray(out, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SchemaError("mcap", [f"{what}: not numeric ({exc})"]) from None


def _rotation_error(R_B: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """Geodesic angle between I_R_B and I_R_d [rad] per sample: with M = R_dᵀ R_B,
    θ = atan2(|vee(M − Mᵀ)| / 2, (tr M − 1) / 2) (sin θ and cos θ; well conditioned near 0)."""
    M = np.einsum("kji,kjl->kil", R_d, R_B)
    vee = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1)
    return np.arctan2(0.5 * np.linalg.norm(vee, axis=1), 0.5 * (np.trace(M, axis1=1, axis2=2) - 1.0))


def _read_messages(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, Any]]:
    """The JSON messages of the :data:`FIELDS` channels, {topic: [(log time [ns], message)]} in file
    order, and the ``scenario`` metadata (each value parsed as JSON where it is JSON text)."""
    from mcap.reader import make_reader

    msgs: dict[str, list[tuple[int, Any]]] = {}
    meta: dict[str, Any] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            for _schema, channel, message in reader.iter_messages(topics=list(FIELDS), log_time_order=False):
                if channel.message_encoding != "json" or channel.topic not in FIELDS:
                    continue
                try:
                    msgs.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
                except ValueError as exc:
                    raise SchemaError("mcap", [f"{channel.topic}: a message is not JSON ({exc})"]) from None
            for md in reader.iter_metadata():
                if md.name == "scenario":
                    for k, v in md.metadata.items():
                        try:
                            meta[k] = json.loads(v)
                        except ValueError:
                            meta[k] = v
    except (SchemaError, OSError):
        raise
    except Exception as exc:  # noqa: BLE001 - the mcap reader's errors on a damaged file (McapError, struct.error, ...)
        raise SchemaError("mcap", [f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})"]) from None
    return msgs, meta


def _time_base(path: Path, msgs: dict[str, list[tuple[int, Any]]]) -> dict[int, int]:
    """Log time [ns] -> sample index of the /state/base messages (one per control step, with t,
    I_p_B and I_q_B); SchemaError otherwise."""
    if BASE not in msgs:
        raise SchemaError("mcap", [(f"{path}: no JSON channel {BASE} (the time base: t [s], I_p_B [m], I_q_B "
                                    "(x, y, z, w)); see docs/mcap-schema.md")])
    base = sorted(msgs[BASE], key=lambda x: x[0])
    times = np.array([lt for lt, _ in base], dtype=np.int64)
    if np.any(np.diff(times) <= 0):
        raise SchemaError("mcap", [f"{BASE}: two messages at one log time (one message per control step)"])
    missing = [k for k in ("t", "I_p_B", "I_q_B") if any(k not in m for _, m in base)]
    if missing:
        raise SchemaError("mcap", [f"{BASE}: messages without the field(s) {missing} (required)"])
    return {int(lt): i for i, lt in enumerate(times)}


def _on_time_base(topic: str, got: list[tuple[int, Any]], index: dict[int, int], notes: list[str]) -> list[int] | None:
    """The sample index of each of ``topic``'s messages; None (with a note) when the channel is not
    used: a message off the time base, or several at one time."""
    N = len(index)
    at = [index.get(int(lt), -1) for lt, _ in got]
    if any(i < 0 for i in at):
        notes.append(f"{topic}: {sum(i < 0 for i in at)} message(s) at times that are not {BASE}'s: channel "
                     "not used")
        return None
    if len(set(at)) != len(at):
        notes.append(f"{topic}: several messages at one time: channel not used")
        return None
    if len(at) < N:
        notes.append(f"{topic}: {N - len(at)} of {N} samples missing (NaN there)")
    return at


def _convert(vals: list[Any], what: str, row: str, conv: str | None, notes: list[str]) -> np.ndarray | None:
    """One field's per-sample values (None where a sample lacks it) as its Trace row, converted as
    :data:`FIELDS` says; None (with a note) for a Boolean field not true/false at every sample."""
    if conv == "bool":
        if any(not isinstance(v, bool) for v in vals):
            notes.append(f"{what}: not true/false at every sample: row {row} absent")
            return None
        return np.asarray(vals, dtype=bool)
    if conv == "quat":
        q = _array(vals, what)
        if q.ndim != 2 or q.shape[1] != 4:
            raise SchemaError("mcap", [f"{what}: expected a quaternion (x, y, z, w) per message"])
        return np.array([quat_xyzw_to_R(x) if np.all(np.isfinite(x)) and np.linalg.norm(x) > 0
                         else np.full((3, 3), np.nan) for x in q])
    a = _array(vals, what)
    if conv == "deg":
        a = np.radians(a)
    elif conv == "us":
        a = 1e-6 * a
    return a


def read_trace(path: str | Path, scenario: str | None = None) -> tuple[Trace, list[str]]:
    """The Trace of a recorded MCAP (module docstring) and notes on what it lacks (channels
    not found or not on the time base, rows derived). ``scenario`` overrides the meta's (a
    recording without jetcub's ``scenario`` metadata). Raises :class:`SchemaError` for a file
    that is no MCAP or has no usable /state/base, OSError when it cannot be read."""
    path = Path(path)
    msgs, meta = _read_messages(path)
    index = _time_base(path, msgs)
    N = len(index)  # the /state/base log times are distinct
    notes: list[str] = []
    rows: dict[str, np.ndarray] = {}
    parts: dict[str, dict[int, np.ndarray]] = {}
    for topic, fields in FIELDS.items():
        if topic not in msgs:
            notes.append(f"no channel {topic}: rows {sorted({r.split('.')[0] for r, _ in fields.values()})} absent")
            continue
        got = msgs[topic]
        at = _on_time_base(topic, got, index, notes)
        if at is None:
            continue
        for fname, (row, conv) in fields.items():
            present = [(i, m[fname]) for i, (_, m) in zip(at, got) if fname in m]
            if not present:
                continue
            vals: list[Any] = [None] * N
            for i, v in present:
                vals[i] = v
            a = _convert(vals, f"{topic}.{fname}", row, conv, notes)
            if a is None:
                continue
            if "." in row:  # one column of a row (the /attitude angles)
                name, col = row.split(".")
                parts.setdefault(name, {})[int(col)] = a
            else:
                rows[row] = a
    for name, cols in parts.items():
        if sorted(cols) == list(range(len(cols))):
            rows[name] = np.stack([cols[i] for i in range(len(cols))], axis=1)
    if "qp_status" in rows and np.all(np.isfinite(rows["qp_status"])):
        rows["qp_status"] = rows["qp_status"].astype(int)
    if "I_R_B" in rows and "I_R_d" in rows:
        rows["rot_error"] = _rotation_error(rows["I_R_B"], rows["I_R_d"])
        notes.append("rot_error derived from /state/base.I_q_B and /reference/attitude.I_q_d (geodesic angle)")
    t = rows["t"]
    if not np.all(np.isfinite(t)):
        raise SchemaError("mcap", [f"{BASE}.t: not finite at every message"])
    if scenario is not None:
        meta["scenario"] = scenario
    if "scenario" not in meta:
        notes.append("no scenario in the metadata (record 'scenario'): only specs for every scenario (\"*\") apply")
    meta.setdefault("duration_s", float(t[-1]))
    if len(t) > 1:
        meta.setdefault("period_s", float((t[-1] - t[0]) / (len(t) - 1)))
    meta.setdefault("source_mcap", str(path))
    return Trace(meta=meta, rows=rows), notes


__all__ = ["FIELDS", "MONITOR_CHANNELS", "monitor_channels", "read_trace"]
