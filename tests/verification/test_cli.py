"""The jetcub CLI (foundation part): model info and the open-loop hover."""

from __future__ import annotations

import json

import pytest

from verification.cli import main


def test_model_info_json(capsys):
    assert main(["model", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert 39.0 < info["mass_kg"] < 41.0 and len(info["joints"]) == 25 and len(info["jets"]) == 4
    t = info["home_trim"]
    assert t["residual_dart"] < 1e-3 and abs(t["residual_dart"] - t["residual_pinocchio"]) < 1e-9
    assert all(0 < share < 1 for share in t["T_share_of_max"])


def test_model_info_table(capsys):
    assert main(["model", "info"]) == 0
    out = capsys.readouterr().out
    for word in ("mass", "left_arm", "l_hand_dh_frame", "T_max", "residual"):
        assert word in out


def test_simulate_open_loop_hover_writes_result(tmp_path, capsys):
    assert main(["simulate", "hover", "--controller", "none", "--duration", "0.5", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "hover.json").read_text())
    assert result["passed"] and result["com_drift_m"] < 1e-3
    assert [p.name for p in tmp_path.iterdir()] == ["hover.json"]  # no temporary left behind


@pytest.mark.parametrize("controller", ["task-based", "momentum-based"])
def test_simulate_closed_loop_writes_figures_and_trace(tmp_path, capsys, controller):
    from reports.trace import Trace

    assert main(["simulate", "hover", "--controller", controller, "--duration", "0.3", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "hover.json").read_text())
    ids = {f["id"]: f for f in result["figures"]}
    assert result["passed"] and ids["HOVER-COM"]["measured"] < 0.01 and ids["QP-OK"]["passed"]
    trace = Trace.load(tmp_path / "hover.npz")
    assert trace.meta["controller"] == controller and trace["t"][-1] == pytest.approx(0.3)
    assert trace["link_p"].shape[1] == len(trace.meta["link_names"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hover.json", "hover.layout.json", "hover.mcap", "hover.npz"]
    assert "PASS  HOVER-COM" in capsys.readouterr().out


def test_simulate_with_the_controller_fmu_equals_the_direct_call(tmp_path, capsys):
    from reports.trace import Trace

    # 0.3 s does not reach TASK1-ROT-RMS's window (from t = 2 s): exit 3, never a pass on nothing
    assert main(["simulate", "task1", "--fmu", "--duration", "0.3", "--out", str(tmp_path / "fmu")]) == 3
    assert "ERROR TASK1-ROT-RMS" in capsys.readouterr().out
    assert main(["simulate", "task1", "--duration", "0.3", "--out", str(tmp_path / "direct")]) == 3
    assert json.loads((tmp_path / "direct" / "task1.json").read_text())["status"] == "error"
    a, b = Trace.load(tmp_path / "fmu" / "task1.npz"), Trace.load(tmp_path / "direct" / "task1.npz")
    assert json.loads((tmp_path / "fmu" / "task1.json").read_text())["controller_fmu"] is True
    for key in ("I_p_B", "u1", "u2", "T", "V"):
        assert (a[key] == b[key]).all(), key
    assert (tmp_path / "fmu" / "fmus" / "JetcubController.fmu").is_file()


def test_usage_errors_exit_2(tmp_path, capsys):
    assert main(["simulate", "hover", "--duration", "-1"]) == 2
    assert "--duration" in capsys.readouterr().err
    bad = tmp_path / "r.toml"
    bad.write_text("[jets.left_arm]\nmass = -2.0\n")
    assert main(["model", "info", "--robot", str(bad)]) == 2
    assert "field 'mass' = -2.0" in capsys.readouterr().err
