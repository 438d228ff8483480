"""``jetcub monitor`` (verification.pipeline.monitor) and ``jetcub verify --spec`` on real runs
(DART, pinocchio, OSQP): STL requirements judged on MCAPs the suite writes — equal to the
evaluation on the Trace itself, a failing run failing — and on one written by a plain `mcap`
writer; the /robustness channels; bad inputs exit 2 naming what is wrong."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controller.frames import R_to_quat_xyzw
from controller.params import ControllerParams
from controller.references import make_reference
from reports.mcap_writer import write_mcap
from reports.verdicts import load_verdicts
from verification.cli import main
from verification.loops.closed_loop import run_closed_loop
from verification.pipeline.verify_outputs import mcap_channels
from verification.requirements import stl
from verification.requirements.registry import SUITE_SPECS

DURATION = 2.5  # [s]: Task 1's RMS window (from t = 2 s) has samples


def _fly(urdf, offset=None):
    ref = make_reference("task1")
    initial = None if offset is None else {"I_v_B": ref.sample(0).I_v_G + np.asarray(offset)}
    return run_closed_loop(urdf, ref, ControllerParams(), DURATION, initial=initial, record_links=False)


@pytest.fixture(scope="module")
def recordings(urdf, tmp_path_factory):
    """Task 1 as flown (passing) and from a 1 m/s start offset (failing TASK1-COM), each written as
    jetcub verify writes its MCAPs (the extra channels included)."""
    d = tmp_path_factory.mktemp("monitor")
    out = {}
    for name, offset in (("ok", None), ("offset", [1.0, 0.0, 0.0])):
        tr = _fly(urdf, offset)
        out[name] = (tr, write_mcap(tr, d / f"{name}.mcap", extra=mcap_channels(tr, []), layout=False))
    return out


def _monitor(args, capsys):
    code = main(["monitor", *map(str, args)])
    return code, capsys.readouterr()


@pytest.mark.parametrize("name,code", [("ok", 0), ("offset", 1)])
def test_monitor_on_the_suites_mcap_equals_the_trace_evaluation(recordings, tmp_path, capsys, name, code):
    """The suite's specs on the MCAP: every status as on the Trace itself, ρ equal (to 1e-7: the
    rotation error is rebuilt from quaternions), the other tasks' requirements n/a; exit 0 / 1."""
    tr, path = recordings[name]
    got, io = _monitor([path, "--out", tmp_path], capsys)
    assert got == code, io.err
    doc = load_verdicts(tmp_path / "verdicts.json")
    by = {r.id: r for r in doc.requirements}
    assert by["TASK2-COM"].status == by["TASK3-COM"].status == "n/a"
    direct = stl.by_requirement(stl.evaluate_all(SUITE_SPECS, tr))
    for rid, rs in direct.items():
        assert by[rid].status == stl.requirement_status(rs), rid
        want = stl.robustness_summary(rs)
        rob = by[rid].robustness
        assert (rob["spec"], rob["unit"], rob["t"]) == (want["spec"], want["unit"], want["t"]), rid
        if want["value"] is None:
            assert rob["value"] is None and rob["text"] == want["text"]
        else:
            assert rob["value"] == pytest.approx(want["value"], abs=1e-7), rid
    com = by["TASK1-COM"]
    assert (com.status == "pass") == (name == "ok") and f"ρ = {com.robustness['text']}" in io.out
    if name == "offset":
        assert com.robustness["value"] < 0 and com.robustness["t"] is not None
    page = (tmp_path / "report.html").read_text()
    assert "Robustness (STL)" in page and 'id="run-task1"' in page
    details = json.loads((tmp_path / "requirement_details.json").read_text())
    assert {d["id"] for d in details["requirements"]} == set(by)
    assert doc.provenance.extra["samples"] == tr["t"].size


def test_the_mcap_carries_the_running_robustness(recordings):
    """/robustness/<spec id>: one message per control step, ending at the offline ρ; a Boolean
    spec's ρ is ±inf, spelled out in rho_inf."""
    from mcap.reader import make_reader

    tr, path = recordings["offset"]
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs: dict = {}
        for _, ch, m in reader.iter_messages(topics=[f"/robustness/{s.id}" for s in SUITE_SPECS]):
            msgs.setdefault(ch.topic, []).append(json.loads(m.data))
    offline = {r.spec: r for r in stl.evaluate_all(SUITE_SPECS, tr)}
    assert set(msgs) == {f"/robustness/{k}" for k in offline}
    com = msgs["/robustness/TASK1-COM.throughout"]
    assert len(com) == tr["t"].size and com[-1]["rho"] == offline["TASK1-COM.throughout"].robustness < 0
    assert [m["rho"] for m in com] == sorted((m["rho"] for m in com), reverse=True)  # a running minimum
    ok = msgs["/robustness/THRUST-LIMITS.qp-ok"]
    assert ok[-1] == {"t": float(tr["t"][-1]), "rho": None, "rho_inf": "+inf"}


USER = '''format = 1
[constants]
COM_BOUND = { from = "controller.paper.COM_ERROR_BOUND", unit = "m" }
TIGHT = { value = 1e-4, unit = "m" }
[signals]
com_error_norm = { from = "norm(com_error)", unit = "m" }
[[requirement]]
id = "LOGGER-COM"
title = "The CoM error stays within the paper's bound"
source = "ours (test)"
  [[requirement.spec]]
  name = "paper"
  scenarios = ["*"]
  signals = { com_error_norm = "m" }
  formula = "always (com_error_norm < COM_BOUND)"
[[requirement]]
id = "LOGGER-TIGHT"
title = "The CoM error stays within a tight bound"
source = "ours (test)"
  [[requirement.spec]]
  name = "tight"
  scenarios = ["*"]
  signals = { com_error_norm = "m" }
  formula = "always (com_error_norm < TIGHT)"
'''


def _plain_recording(path, tr):
    """What another logger might write with the `mcap` package alone: /state/base and /state/com
    as JSON, no schema, no jetcub metadata."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        base = w.register_channel(topic="/state/base", message_encoding="json", schema_id=0)
        com = w.register_channel(topic="/state/com", message_encoding="json", schema_id=0)
        for k, t in enumerate(tr["t"]):
            ns = round(float(t) * 1e9)
            w.add_message(channel_id=base, log_time=ns, publish_time=ns, data=json.dumps(
                {"t": float(t), "I_p_B": tr["I_p_B"][k].tolist(), "I_q_B": R_to_quat_xyzw(tr["I_R_B"][k]).tolist()}
            ).encode())
            w.add_message(channel_id=com, log_time=ns, publish_time=ns, data=json.dumps(
                {"t": float(t), "I_p_G": tr["I_p_G"][k].tolist(), "com_error": tr["com_error"][k].tolist()}).encode())
        w.finish()
    return path


def test_monitor_on_a_recording_from_a_plain_mcap_writer(recordings, tmp_path, capsys):
    """A user's specs on a foreign recording: the one it meets passes, the tight one fails (exit 1)
    with ρ = bound − max |CoM error| at the worst time; the suite's specs, reading rows the
    recording lacks, are errors, never passes (exit 3)."""
    tr, _ = recordings["ok"]
    path = _plain_recording(tmp_path / "logger.mcap", tr)
    spec = tmp_path / "user.toml"
    spec.write_text(USER)
    code, io = _monitor([path, "--spec", spec, "--out", tmp_path / "user"], capsys)
    assert code == 1, io.err
    by = {r.id: r for r in load_verdicts(tmp_path / "user" / "verdicts.json").requirements}
    com = np.linalg.norm(tr["com_error"], axis=1)
    assert by["LOGGER-COM"].status == "pass" and by["LOGGER-TIGHT"].status == "fail"
    rob = by["LOGGER-TIGHT"].robustness
    assert rob["value"] == pytest.approx(1e-4 - com.max(), abs=1e-15) and rob["t"] == float(tr["t"][np.argmax(com)])
    assert by["LOGGER-COM"].threshold == "always (com_error_norm < COM_BOUND (0.06 m))"
    code, io = _monitor([path, "--scenario", "task1", "--out", tmp_path / "suite"], capsys)
    assert code == 3, io.err
    by = {r.id: r for r in load_verdicts(tmp_path / "suite" / "verdicts.json").requirements}
    assert by["INPUT-BOUNDS"].status == "error" and "no row" in by["INPUT-BOUNDS"].reason
    assert by["TASK1-COM"].status == "pass" and by["TASK2-COM"].status == "n/a"
    assert (tmp_path / "suite" / "report.html").is_file()


def test_monitor_with_no_applicable_spec_is_an_error(recordings, tmp_path, capsys):
    """Never a pass on nothing: a recording none of whose requirements apply is exit 3."""
    _, path = recordings["ok"]
    hover = tmp_path / "hover.toml"
    hover.write_text(USER.replace('scenarios = ["*"]', 'scenarios = ["hover"]'))
    code, _ = _monitor([path, "--spec", hover, "--out", tmp_path / "o"], capsys)
    assert code == 3
    assert {r.status for r in load_verdicts(tmp_path / "o" / "verdicts.json").requirements} == {"error"}


def test_bad_inputs_exit_2_and_name_what_is_wrong(recordings, tmp_path, capsys):
    _, path = recordings["ok"]
    bad = tmp_path / "bad.toml"
    bad.write_text(USER.replace("(com_error_norm < TIGHT)", "(com_error_norm < T)"))
    code, io = _monitor([path, "--spec", bad], capsys)
    assert code == 2 and f"--spec {bad}, line 24: requirement LOGGER-TIGHT, spec 'tight'" in io.err
    assert "T (a time of the run) is for windows only" in io.err
    (tmp_path / "junk.mcap").write_text("no mcap")
    code, io = _monitor([tmp_path / "junk.mcap"], capsys)
    assert code == 2 and "not a readable MCAP" in io.err
    code, io = _monitor([tmp_path / "none.mcap"], capsys)
    assert code == 2 and "does not exist" in io.err
    # jetcub verify --spec: checked before anything runs
    code = main(["verify", "--quick", "--spec", str(bad), "--out", str(tmp_path / "v")])
    err = capsys.readouterr().err
    assert code == 2 and "line 24: requirement LOGGER-TIGHT" in err
    assert not (tmp_path / "v").exists()
    code = main(["verify", "--quick", "--spec", str(stl.PAPER_SPECS), "--out", str(tmp_path / "v")])
    assert code == 2 and "one of the suite's own requirements" in capsys.readouterr().err
