"""reports.mcap_trace: an MCAP back as a Trace (the inverse of write_mcap on its JSON channels and
of the monitor channels), recordings from a plain `mcap` writer, bad files; the verdicts'
``robustness`` field (schema and report table)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from report_inputs import make_verdicts

from controller.frames import R_to_quat_xyzw
from reports.html.tables import _robustness_cell
from reports.mcap_trace import monitor_channels, read_trace
from reports.mcap_writer import write_mcap
from reports.validation import SchemaError
from reports.verdicts import validate_verdicts, verdicts_problems


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, task1_full):
    d = tmp_path_factory.mktemp("mcap_trace")
    path = write_mcap(task1_full, d / "task1.mcap", extra=monitor_channels(task1_full), layout=False)
    return path, read_trace(path)


def test_the_suite_mcap_reads_back_as_its_trace(recorded, task1_full):
    """Every row the JSON channels carry comes back (bit for bit, angles up to the degree
    conversion and the 2π branch, rotations through the quaternion), with the Trace meta;
    rot_error is derived from the two quaternions."""
    _, (tr, notes) = recorded
    for row in ("t", "I_p_B", "I_v_B", "I_omega_B", "I_p_G", "com_error", "s", "ds", "T", "u1", "u2", "sv_A_B",
                "sv_Jw", "qp_status", "u1_qp", "u2_qp", "u1_qp_tol", "u2_qp_tol", "plant_thrust_clip_max",
                "plant_joint_clip_max", "plant_rate_saturations", "V", "omega_d"):
        a, b = np.asarray(task1_full[row], dtype=float), np.asarray(tr[row], dtype=float)
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), row
    np.testing.assert_allclose(tr["I_R_B"], task1_full["I_R_B"], atol=1e-15)
    np.testing.assert_allclose(tr["qp_solve_time_s"], task1_full["qp_solve_time_s"], rtol=1e-12)
    d = (tr["rpy"] - task1_full["rpy"] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(d)) < 1e-12
    assert np.max(np.abs(tr["rot_error"] - task1_full["rot_error"])) < 1e-7  # arccos near 0 in the original
    assert tr["assumptions_hold"].dtype == bool
    assert np.array_equal(tr["assumptions_hold"], task1_full["assumptions_hold"])
    assert tr.meta["scenario"] == "task1" and tr.meta["joint_names"] == task1_full.meta["joint_names"]
    assert any("rot_error derived" in n for n in notes) and not any("no channel" in n for n in notes)


def _plain_mcap(path, trace, channels: dict, metadata: dict | None = None):
    """An MCAP written with the plain `mcap` writer (no jetcub code): JSON channels, no schema."""
    from mcap.writer import Writer

    t = np.asarray(trace["t"], dtype=float)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        for topic, fields in channels.items():
            cid = w.register_channel(topic=topic, message_encoding="json", schema_id=0)
            for k, tk in enumerate(t):
                msg = {"t": float(tk), **{name: fn(k) for name, fn in fields.items()}}
                w.add_message(channel_id=cid, log_time=round(tk * 1e9), publish_time=round(tk * 1e9),
                              data=json.dumps(msg).encode())
        for name, md in (metadata or {}).items():
            w.add_metadata(name, md)
        w.finish()
    return path


def test_a_plain_mcap_writer_recording(tmp_path, task1_trace):
    """A recording with /state/base and /state/com only, written by the `mcap` package alone: the
    rows it has, notes for the rest; a channel at other times is left out; a missing sample is NaN."""
    tr = task1_trace
    base = {"I_p_B": lambda k: tr["I_p_B"][k].tolist(), "I_q_B": lambda k: R_to_quat_xyzw(tr["I_R_B"][k]).tolist()}
    com = {"com_error": lambda k: None if k == 7 else tr["com_error"][k].tolist()}
    path = _plain_mcap(tmp_path / "plain.mcap", tr, {"/state/base": base, "/state/com": com})
    back, notes = read_trace(path)
    assert np.array_equal(back["t"], tr["t"]) and np.array_equal(back["I_p_B"], tr["I_p_B"])
    assert np.isnan(back["com_error"][7]).all() and np.array_equal(back["com_error"][8:], tr["com_error"][8:])
    assert "rot_error" not in back.rows and any("no channel /inputs" in n for n in notes)
    assert any("no scenario in the metadata" in n for n in notes) and back.meta["duration_s"] == float(tr["t"][-1])
    assert read_trace(path, scenario="task1")[0].meta["scenario"] == "task1"
    from mcap.writer import Writer  # a second file: /inputs half a period off the time base

    with open(tmp_path / "half.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        b = w.register_channel(topic="/state/base", message_encoding="json", schema_id=0)
        u = w.register_channel(topic="/inputs", message_encoding="json", schema_id=0)
        for k, tk in enumerate(tr["t"][:10]):
            ns = round(tk * 1e9)
            w.add_message(channel_id=b, log_time=ns, publish_time=ns,
                          data=json.dumps({"t": tk, **{n: fn(k) for n, fn in base.items()}}).encode())
            w.add_message(channel_id=u, log_time=ns + 5_000_000, publish_time=ns,
                          data=json.dumps({"t": tk, "u1": [0.0] * 4}).encode())
        w.finish()
    back, notes = read_trace(tmp_path / "half.mcap")
    assert "u1" not in back.rows and any("/inputs: 10 message(s) at times that are not" in n for n in notes)


def test_files_that_are_no_usable_recording(tmp_path, task1_trace):
    (tmp_path / "junk.mcap").write_bytes(b"this is no mcap")
    with pytest.raises(SchemaError, match="not a readable MCAP"):
        read_trace(tmp_path / "junk.mcap")
    path = _plain_mcap(tmp_path / "nobase.mcap", task1_trace, {"/inputs": {"u1": lambda k: [0.0] * 4}})
    with pytest.raises(SchemaError, match="no JSON channel /state/base"):
        read_trace(path)
    path = _plain_mcap(tmp_path / "noq.mcap", task1_trace, {"/state/base": {"I_p_B": lambda k: [0.0, 0.0, 1.0]}})
    with pytest.raises(SchemaError, match=r"without the field\(s\) \['I_q_B'\]"):
        read_trace(path)


# --- the robustness field ----------------------------------------------------------------------------

ROB = {"value": 0.0547, "unit": "m", "t": 16.27, "spec": "TASK1-COM.throughout", "task": "task1", "text": "+0.0547 m"}


def _doc(task1_full, hover_momentum_trace, rob=ROB, status="pass"):
    d = copy.deepcopy(make_verdicts(task1_full, hover_momentum_trace))
    r = d["requirements"][0]
    r["status"], r["robustness"] = status, rob
    if status == "fail":
        d["passed"] = False
        d.pop("exit_code", None)
    return d


def test_the_robustness_field_is_validated(task1_full, hover_momentum_trace):
    """null or {value, unit, t, spec, task, text}; each field's type checked; a passing verdict
    with ρ < 0 (or a failing one with ρ > 0) is refused; validated files keep the field."""
    v = validate_verdicts(_doc(task1_full, hover_momentum_trace))
    assert v.requirements[0].robustness == ROB and v.to_dict()["requirements"][0]["robustness"] == ROB
    assert not verdicts_problems(_doc(task1_full, hover_momentum_trace, None))
    assert "robustness" not in validate_verdicts(_doc(task1_full, hover_momentum_trace, None)).to_dict()[
        "requirements"][0]
    bad = dict(ROB, value="0.05", t=None, spec="", extra=1)
    del bad["unit"]
    probs = verdicts_problems(_doc(task1_full, hover_momentum_trace, bad))
    text = "\n".join(probs)
    for field in ("robustness.value: expected a finite number", "robustness.unit: missing",
                  "robustness.spec: expected a non-empty string", "unknown"):
        assert field in text, (field, probs)
    sign = verdicts_problems(_doc(task1_full, hover_momentum_trace, dict(ROB, value=-0.01)))
    assert any("robustness.value: expected >= 0 for a verdict with status 'pass'" in p for p in sign), sign
    sign = verdicts_problems(_doc(task1_full, hover_momentum_trace, ROB, status="fail"))
    assert any("expected <= 0 for a verdict with status 'fail'" in p for p in sign), sign
    assert verdicts_problems(_doc(task1_full, hover_momentum_trace, [1, 2]))


def test_the_report_table_shows_rho_with_unit_and_time(tmp_path, task1_full, hover_momentum_trace):
    from reports.html import render_report

    cell = _robustness_cell(ROB)
    assert "ρ = +0.0547 m at t = 16.27 s" in cell and "task1, TASK1-COM.throughout" in cell
    assert "ρ = -inf (a Boolean" in _robustness_cell(dict(ROB, value=None, text="-inf (a Boolean violation)"))
    assert _robustness_cell(None) == "—" and "+0.5 at" in _robustness_cell(dict(ROB, value=0.5, unit="1"))
    page = render_report({"schema": "jetcub-results/1", "verdicts": _doc(task1_full, hover_momentum_trace)},
                         tmp_path).read_text()
    assert "<th>Robustness (STL)</th>" in page and "ρ = +0.0547 m at t = 16.27 s" in page
