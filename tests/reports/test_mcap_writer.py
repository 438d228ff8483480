"""reports.mcap_writer: the MCAP reads back with CRC validation, passes `pymcap-cli doctor`,
carries what Foxglove needs, and its /state + /reference channels alone reproduce /lemma1's V."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from mcap_read import pymcap_doctor, read_mcap
from report_inputs import make_verdicts

from reports.foxglove_layout import LAYOUT_PATH, build_layout, layout_json
from reports.mcap_writer import THRUST_ARROW_M_PER_N, layout_path_for, write_mcap
from reports.trace import Trace
from reports.validation import SchemaError

JSON_TOPICS = {"/state/base", "/state/com", "/state/momentum", "/state/joints", "/state/thrust", "/reference/com",
               "/reference/attitude", "/attitude", "/inputs", "/lemma1", "/feasibility", "/qp"}


@pytest.fixture(scope="module")
def written(tmp_path_factory, task1_full, hover_momentum_trace, urdf):
    d = tmp_path_factory.mktemp("mcap")
    verdicts = make_verdicts(task1_full, hover_momentum_trace)
    path = write_mcap(task1_full, d / "task1.mcap", verdicts=verdicts, urdf_path=urdf)
    return path, read_mcap(path), verdicts


def test_reads_back_with_crc_validation_and_every_channel(written, task1_full):
    path, mc, _ = written
    n = task1_full["t"].size
    assert set(mc.schemas) == JSON_TOPICS | {"/tf", "/thrust", "/verdicts"}
    assert mc.schemas["/tf"][:2] == ("foxglove.FrameTransforms", "protobuf")
    assert mc.schemas["/thrust"][:2] == ("foxglove.SceneUpdate", "protobuf")
    assert mc.schemas["/verdicts"][:2] == ("foxglove.Log", "protobuf")
    for topic in JSON_TOPICS:
        name, enc, msg_enc = mc.schemas[topic]
        assert name.startswith("jetcub.") and enc == "jsonschema" and msg_enc == "json", topic
        assert len(mc.json[topic]) == n, topic
        schema = mc.json_schemas[topic]
        for fld, spec in schema["properties"].items():  # named fields with a description (unit, frame)
            assert spec.get("description"), (topic, fld)
        assert set(mc.json[topic][0][1]) == set(schema["properties"]), topic
    assert len(mc.proto["/tf"]) == n and len(mc.proto["/thrust"]) == n
    # log times are the simulation times
    assert [lt for lt, _ in mc.json["/state/base"]] == [int(round(t * 1e9)) for t in task1_full["t"]]


def test_metadata_attachments_and_layout(written, task1_full, urdf):
    path, mc, verdicts = written
    assert {"scenario", "lemma1", "jetcub", "verdicts", "provenance"} <= set(mc.metadata)
    assert json.loads(mc.metadata["scenario"]["scenario"]) == "task1"
    assert json.loads(mc.metadata["scenario"]["jet_names"]) == task1_full.meta["jet_names"]
    v = mc.metadata["verdicts"]
    assert json.loads(v["passed"]) is False and json.loads(v["TASK1-COM"])["status"] == "pass"
    assert json.loads(mc.metadata["provenance"]["git_commit"]) == verdicts["provenance"]["git_commit"]
    assert json.loads(mc.metadata["jetcub"]["V_recomputable"]) is True
    media, data = mc.attachments[urdf.name]
    assert media == "application/xml" and data == urdf.read_bytes()
    assert json.loads(mc.attachments["jetcub.layout.json"][1]) == build_layout()
    beside = layout_path_for(path)
    assert beside.name == "task1.layout.json" and json.loads(beside.read_text()) == build_layout()


def test_verdicts_are_log_messages(written):
    _, mc, verdicts = written
    logs = [m for _, m in mc.proto["/verdicts"]]
    by_name = {m.name: m for m in logs}
    assert logs[0].name == "jetcub.verdicts" and "FAIL" in logs[0].message
    for r in verdicts["requirements"]:
        m = by_name[r["id"]]
        assert r["status"].upper() in m.message and r["title"] in m.message
        assert m.level == {"pass": 2, "fail": 4, "info": 3}[r["status"]]  # foxglove.LogLevel INFO/ERROR/WARNING


def test_tf_has_every_link_and_thrust_arrows_scale_with_thrust(written, task1_full):
    from controller.frames import quat_xyzw_to_R

    _, mc, _ = written
    names, parents = task1_full.meta["link_names"], task1_full.meta["link_parents"]
    for k in (0, len(mc.proto["/tf"]) // 2, len(mc.proto["/tf"]) - 1):
        lt, tf = mc.proto["/tf"][k]
        by_child = {x.child_frame_id: x for x in tf.transforms}
        assert set(names) | {"com", "com_ref", "root_link_desired"} == set(by_child)
        for i, name in enumerate(names):
            x = by_child[name]
            assert x.parent_frame_id == "world" and x.timestamp.ToNanoseconds() == lt
            np.testing.assert_allclose([x.translation.x, x.translation.y, x.translation.z],
                                       task1_full["link_p"][k, i], atol=1e-12)
            np.testing.assert_allclose([x.rotation.x, x.rotation.y, x.rotation.z, x.rotation.w],
                                       task1_full["link_q"][k, i], atol=1e-12)
        _, scene = mc.proto["/thrust"][k]
        ent = {e.id: e for e in scene.entities}
        arrows = ent["thrust"].arrows
        assert len(arrows) == task1_full["T"].shape[1]
        for j, a in enumerate(arrows):
            assert a.shaft_length == pytest.approx(THRUST_ARROW_M_PER_N * task1_full["T"][k, j], rel=1e-12)
            o = a.pose.orientation  # the arrow's +x is the thrust direction (force on the robot)
            R = quat_xyzw_to_R(np.array([o.x, o.y, o.z, o.w]))  # oracle: controller.frames
            np.testing.assert_allclose(R[:, 0], task1_full["jet_l"][k, j], atol=1e-12)
            np.testing.assert_allclose([a.pose.position.x, a.pose.position.y, a.pose.position.z],
                                       task1_full["jet_p"][k, j], atol=1e-12)
        pts = ent["stick_figure"].lines[0].points
        assert len(pts) == 2 * sum(p is not None for p in parents)


def test_state_quaternions_match_rotations_oracle_controller_frames(written, task1_full):
    from controller.frames import quat_xyzw_to_R

    _, mc, _ = written
    for k, (_, base) in enumerate(mc.json["/state/base"]):
        np.testing.assert_allclose(quat_xyzw_to_R(np.array(base["I_q_B"])), task1_full["I_R_B"][k], atol=1e-13)
        _, att = mc.json["/reference/attitude"][k]
        np.testing.assert_allclose(quat_xyzw_to_R(np.array(att["I_q_d"])), task1_full["I_R_d"][k], atol=1e-13)


def test_V_recomputed_from_state_and_reference_channels_matches_lemma1(written):
    """Eq. (21) from /state/base, /state/momentum, /reference/attitude and the lemma1 metadata only."""
    from controller.frames import quat_xyzw_to_R

    _, mc, _ = written
    md = mc.metadata["lemma1"]
    c0, c1, I0 = json.loads(md["c0"]), json.loads(md["c1"]), np.array(json.loads(md["G_B_I0"]))
    assert I0.shape == (3, 3)
    streams = [mc.json[t] for t in ("/state/base", "/state/momentum", "/reference/attitude", "/lemma1")]
    V_re, V_log, skv_re, skv_log = [], [], [], []
    for (lt, base), (lt1, mom), (lt2, att), (lt3, lem) in zip(*streams):
        assert lt == lt1 == lt2 == lt3
        R, Rd = quat_xyzw_to_R(np.array(base["I_q_B"])), quat_xyzw_to_R(np.array(att["I_q_d"]))
        E = Rd.T @ R
        h = np.array(mom["G_B_h_w"]) - I0 @ np.array(att["d_omega_d"])  # (17a)
        hd = np.array(mom["G_B_h_w_dot"]) - I0 @ np.array(att["d_omega_d_dot"])
        S = 0.5 * (E - E.T)
        skv = np.array([S[2, 1], S[0, 2], S[1, 0]])  # (18b)
        V = (0.5 * (c0 + c1) * np.trace(np.eye(3) - E) + 0.5 * (c0 + c1) * h @ np.linalg.solve(I0, h)
             + 0.5 * np.sum((hd + skv + h) ** 2))  # (21)
        V_re.append(V)
        V_log.append(lem["V"])
        skv_re.append(skv)
        skv_log.append(lem["skv"])
    V_re, V_log = np.array(V_re), np.array(V_log, dtype=float)
    assert np.all(np.isfinite(V_log)) and V_log.max() > 1e-6  # a non-trivial run
    np.testing.assert_allclose(V_re, V_log, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(skv_re, skv_log, atol=1e-12)


def test_pymcap_doctor_passes_and_rejects_a_truncated_copy(written, tmp_path):
    path, _, _ = written
    ok = pymcap_doctor(path)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    bad = pymcap_doctor(cut)
    assert bad.returncode != 0, bad.stdout


def test_crc_validation_catches_corruption(written, tmp_path):
    from mcap.stream_reader import CRCValidationError
    from zstandard import ZstdError

    path, _, _ = written
    data = path.read_bytes()
    # a byte of an uncompressed record in the data section (a metadata value): only the CRC can tell
    i = data.index(b"reports.mcap_writer.write_mcap")
    bad = tmp_path / "metadata-flipped.mcap"
    bad.write_bytes(data[:i] + b"R" + data[i + 1:])
    with pytest.raises(CRCValidationError, match="DataEnd|data section"):
        read_mcap(bad)
    # a byte inside the compressed chunks: the chunk CRC (or the decompressor) rejects it
    mid = bytearray(data)
    mid[len(mid) // 2] ^= 0xFF
    (tmp_path / "chunk-flipped.mcap").write_bytes(bytes(mid))
    with pytest.raises((CRCValidationError, ZstdError)):
        read_mcap(tmp_path / "chunk-flipped.mcap")


def without(trace: Trace, *rows: str, meta: tuple[str, ...] = ()) -> Trace:
    """A copy of ``trace`` lacking ``rows`` (and meta keys): what an older or thinner Trace holds."""
    return Trace(meta={k: v for k, v in trace.meta.items() if k not in meta},
                 rows={k: v for k, v in trace.rows.items() if k not in rows})


def test_momentum_based_run_writes_nulls_not_nan(tmp_path, hover_momentum_trace):
    thin = without(hover_momentum_trace, "G_B_h_w", "G_B_h_w_dot", "omega_d_dot", "assumptions_hold", meta=("G_B_I0",))
    path = write_mcap(thin, tmp_path / "hover.mcap", layout=False)
    mc = read_mcap(path)  # strict JSON: NaN would raise
    assert all(m["V"] is None for _, m in mc.json["/lemma1"])
    assert all(m["assumptions_hold"] is None for _, m in mc.json["/lemma1"])
    assert "/state/momentum" not in mc.schemas  # the Trace has no G_B_h_w: no channel, and it is said
    assert json.loads(mc.metadata["jetcub"]["V_recomputable"]) is False
    assert {"G_B_h_w", "G_B_h_w_dot", "omega_d_dot", "meta.G_B_I0", "assumptions_hold"} == set(
        json.loads(mc.metadata["jetcub"]["missing_rows"]))
    warning = [m for _, m in mc.proto["/verdicts"] if m.name == "jetcub.evidence"]
    assert len(warning) == 1 and "G_B_h_w" in warning[0].message
    assert not layout_path_for(path).exists()
    assert pymcap_doctor(path).returncode == 0


def test_dT_is_the_backward_difference_when_the_trace_has_no_dT_row(tmp_path, task1_full):
    mc = read_mcap(write_mcap(without(task1_full, "dT"), tmp_path / "x.mcap", layout=False))
    assert "backward difference" in json.loads(mc.metadata["jetcub"]["dT_source"])
    T, t = task1_full["T"], task1_full["t"]
    k = len(t) // 2
    np.testing.assert_allclose(mc.json["/state/thrust"][k][1]["dT"], (T[k] - T[k - 1]) / (t[k] - t[k - 1]), rtol=1e-12)
    assert mc.json["/state/thrust"][0][1]["dT"] == [None] * T.shape[1]


def test_shipped_layout_is_the_built_one_and_names_written_topics(written):
    _, mc, _ = written
    assert LAYOUT_PATH.read_text() == layout_json(), "run `python -m reports.foxglove_layout`"
    layout = build_layout()
    for panel, cfg in layout["configById"].items():
        for s in cfg.get("paths", []):
            topic = "/" + s["value"].lstrip("/").split(".")[0]
            assert topic in mc.schemas, (panel, s["value"])
            field = s["value"].split(".", 1)[1].split("[")[0]
            assert field in mc.json_schemas[topic]["properties"], (panel, s["value"])
        for key in ("topicToRender", "topicPath"):
            if key in cfg:
                assert cfg[key] in mc.schemas, (panel, cfg[key])


def test_bad_inputs_name_the_field(tmp_path, task1_trace):
    broken = Trace(meta=dict(task1_trace.meta), rows={k: v for k, v in task1_trace.rows.items() if k != "I_R_B"})
    with pytest.raises(SchemaError, match=r"trace\.rows\.I_R_B: missing"):
        write_mcap(broken, tmp_path / "x.mcap")
    short = Trace(meta=dict(task1_trace.meta), rows={**task1_trace.rows, "T": task1_trace["T"][:-1]})
    with pytest.raises(SchemaError, match=r"trace\.rows\.T: expected first dimension 101"):
        write_mcap(short, tmp_path / "x.mcap")
    with pytest.raises(FileNotFoundError, match="urdf_path"):
        write_mcap(task1_trace, tmp_path / "x.mcap", urdf_path=tmp_path / "none.urdf")
    with pytest.raises(SchemaError, match=r"verdicts\.passed: expected true or false, got str 'yes'"):
        write_mcap(task1_trace, tmp_path / "x.mcap", verdicts={"suite_version": "1", "passed": "yes",
                                                                "requirements": [], "provenance": {}})
    assert [p.name for p in tmp_path.iterdir()] == []  # nothing written, no temporary left


def test_rewrite_replaces_the_previous_file(tmp_path, task1_trace, hover_momentum_trace):
    p = write_mcap(task1_trace, tmp_path / "run.mcap")
    write_mcap(hover_momentum_trace, p)
    assert json.loads(read_mcap(p).metadata["scenario"]["scenario"]) == "hover"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run.layout.json", "run.mcap"]
    shutil.rmtree(tmp_path)
