"""``jetcub verify --quick`` end to end (real FMUs, DART, OSQP), and what a broken checker does:
a check that raises is an ``error`` and exit 3, never an ordinary failure; an exception outside
every check still leaves verdicts.json (the rest ``error``) and exits 3 with its traceback in a
log file. The broken checkers are jetcub's own functions replaced by raising ones — the
simulators are the real ones."""

from __future__ import annotations

import json

import pytest

from reports.verdicts import validate_verdicts
from verification.cli import main
from verification.pipeline import verify
from verification.requirements import tasks as checks
from verification.search import explore


def _broken(*_args, **_kw):
    raise ZeroDivisionError("a checker bug")


USER_SPEC = """format = 1
[constants]
COM_5CM = { value = 0.05, unit = "m" }
HEADROOM = { value = 5.0, unit = "N" }
[signals]
com_error_norm = { from = "norm(com_error)", unit = "m" }
headroom = { from = "meta(plant_T_max, T_max) - T", unit = "N", components = "jet_names" }
[[requirement]]
id = "USER-COM-5CM"
title = "The CoM error stays below 5 cm in every task"
source = "ours (test)"
  [[requirement.spec]]
  name = "every-task"
  scenarios = ["*"]
  signals = { com_error_norm = "m" }
  formula = "always (com_error_norm < COM_5CM)"
[[requirement]]
id = "USER-HEADROOM"
title = "Every jet keeps 5 N below its maximum"
source = "ours (test)"
  [[requirement.spec]]
  name = "every-jet"
  scenarios = ["*"]
  signals = { headroom = "N" }
  formula = "always (headroom >= HEADROOM)"
"""


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """One quick verification with INERTIA-DRIFT's check broken and a user's spec file (--spec);
    (exit code, out dir)."""
    out = tmp_path_factory.mktemp("verify")
    spec = out.parent / f"{out.name}-user.toml"
    spec.write_text(USER_SPEC)
    mp = pytest.MonkeyPatch()
    mp.setattr(checks, "check_inertia_drift", _broken)
    try:
        code = main(["verify", "--quick", "--no-progress", "--jobs", "2", "--out", str(out),
                     "--junit", str(out / "junit.xml"), "--spec", str(spec)])
    finally:
        mp.undo()
    return code, out


@pytest.mark.slow
def test_quick_verify_writes_every_output_and_a_broken_check_is_an_error_with_exit_3(quick_run):
    code, out = quick_run
    assert code == 3
    doc = json.loads((out / "verdicts.json").read_text())
    v = validate_verdicts(doc)
    assert v.exit_code == 3 and not v.passed
    by = {r["id"]: r for r in doc["requirements"]}
    assert by["INERTIA-DRIFT"]["status"] == "error"
    assert "ZeroDivisionError: a checker bug" in by["INERTIA-DRIFT"]["reason"]
    # the rest was measured: no other error (but the baseline comparison, which misses the figures
    # the broken check did not produce, and says which), and the landed controller's verdicts
    assert [r["id"] for r in doc["requirements"] if r["status"] == "error"] == ["INERTIA-DRIFT", "BASELINE-TASKS"]
    assert "task1.inertia_drift" in by["BASELINE-TASKS"]["reason"]
    for rid in ("TASK1-COM", "TASK2-COM", "TASK3-COM", "INPUT-BOUNDS", "THRUST-LIMITS", "FMU-VALID", "FMU-EQUIVALENT"):
        assert by[rid]["status"] == "pass", (rid, by[rid]["measured"])
    # judged either way: on some machines' rounding one held period of Task 3 rises above the
    # residual allowance by ~2e-5 (the verdict is the measurement's, not the test's)
    assert by["L1-CLOSED-LOOP"]["status"] in ("pass", "fail"), by["L1-CLOSED-LOOP"]
    assert doc["provenance"]["quick"] is True and doc["provenance"]["tasks_via_fmu"] is True
    for name in ("report.html", "results.json", "requirement_details.json", "campaign.json", "junit.xml",
                 "task1.mcap", "task2.mcap", "task3.mcap", "traces/task2.npz"):
        assert (out / name).is_file(), name
    assert not list(out.glob("**/*.tmp")) and not (out / "verify.log").exists()
    assert "<error" in (out / "junit.xml").read_text()


@pytest.mark.slow
def test_quick_verify_judges_the_users_spec_and_gives_every_stl_verdict_its_robustness(quick_run):
    """--spec: the user's requirements are rows with their own ids after the registry's (one
    passes, one fails); every requirement the suite's spec file states carries its worst spec's
    robustness (null elsewhere), and the report's table shows it."""
    from verification.requirements.registry import STL_REQUIREMENTS

    _, out = quick_run
    doc = json.loads((out / "verdicts.json").read_text())
    by = {r["id"]: r for r in doc["requirements"]}
    assert [r["id"] for r in doc["requirements"][-2:]] == ["USER-COM-5CM", "USER-HEADROOM"]
    assert by["USER-COM-5CM"]["status"] == "pass" and by["USER-HEADROOM"]["status"] == "fail"
    assert by["USER-HEADROOM"]["robustness"]["value"] < 0 and by["USER-HEADROOM"]["robustness"]["unit"] == "N"
    assert by["USER-COM-5CM"]["threshold"] == "always (com_error_norm < COM_5CM (0.05 m))"
    for rid, r in by.items():
        if rid in STL_REQUIREMENTS:
            assert r["robustness"]["spec"].startswith(rid + ".") and r["robustness"]["task"], rid
        elif not rid.startswith("USER-"):
            assert r["robustness"] is None, rid
    assert doc["provenance"]["user_specs"] and doc["provenance"]["stl_evaluation_s"] > 0
    assert "Robustness (STL)" in (out / "report.html").read_text()


@pytest.mark.slow
def test_the_mcaps_of_verify_carry_the_verdicts(quick_run):
    from mcap.reader import make_reader

    _, out = quick_run
    with open(out / "task1.mcap", "rb") as f:
        reader = make_reader(f)
        topics = {ch.topic for ch in reader.get_summary().channels.values()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert "/verdicts" in topics and "verdicts" in meta
    assert {"/qp/solution", "/plant/clips", "/robustness/TASK1-COM.throughout", "/robustness/USER-HEADROOM.every-jet"} \
        <= topics


def test_an_exception_outside_the_checks_exits_3_and_keeps_what_was_measured(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(verify, "plan", _broken)
    code = main(["verify", "--quick", "--no-progress", "--out", str(tmp_path)])
    assert code == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("jetcub: internal error: ZeroDivisionError: a checker bug; traceback in ")
    assert "Traceback" in (tmp_path / "verify.log").read_text()
    doc = json.loads((tmp_path / "verdicts.json").read_text())
    by = {r["id"]: r for r in doc["requirements"]}
    assert by["FMU-VALID"]["status"] == "pass"  # measured before the exception
    assert by["TASK1-COM"]["status"] == "error" and "the run stopped" in by["TASK1-COM"]["reason"]
    assert doc["exit_code"] == 3


def test_explore_exit_codes_follow_the_property_statuses(tmp_path, monkeypatch, capsys):
    assert main(["explore", "--examples", "2", "--jobs", "1", "--out", str(tmp_path / "ok")]) == 0
    assert "PASS  L1-REDUCED" in capsys.readouterr().out
    monkeypatch.setattr(explore, "evaluate_rank", _broken)
    assert main(["explore", "--examples", "2", "--jobs", "1", "--out", str(tmp_path / "broken")]) == 3
    summary = json.loads((tmp_path / "broken" / "summary.json").read_text())
    assert summary["properties"]["RANK"]["status"] == "error" and summary["status"] == "error"
