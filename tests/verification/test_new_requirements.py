"""REFERENCES, FMU-STATE and PLANT-ORACLE's momentum rate: each registered, measured by jetcub
verify, made to pass on the code and to fail on a reference, an FMU or a plant that is wrong
(wrong reference rows built here; a wrong FMU or plant is a catalog mutant applied to a copy of
the packages, run in a subprocess — the same isolation as ``jetcub mutants``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controller.jets import smoothstep
from controller.paper import CHIRP_AMPLITUDE, CHIRP_F0, CHIRP_K
from controller.references import RAMP_DURATION, make_reference
from reports.trace import Trace
from verification.pipeline.mutants import catalog as cat
from verification.pipeline.mutants import runner
from verification.requirements import references as R
from verification.requirements.registry import BY_ID

DT = 0.01


def _trace(name: str, warp=lambda t: t, rpy=None, v=None) -> Trace:
    """The reference rows of ``name`` at 100 Hz over its duration: t, rpy_ref, I_v_G_ref (from the
    real reference sampled at warp(t)); ``rpy``/``v``: functions (t, sample) -> rows, to corrupt them."""
    ref = make_reference(name)
    tr = Trace(meta={"scenario": name})
    for k in range(round(ref.duration / DT) + 1):
        t = k * DT
        s = ref.sample(warp(t))
        tr.append(t=t, rpy_ref=s.rpy if rpy is None else rpy(t, s), I_v_G_ref=s.I_v_G if v is None else v(t, s))
    return tr.finish()


def _refs(**override) -> dict:
    traces = {n: _trace(n) for n in ("task1", "task2", "task3", "chirp")}
    traces.update(override)
    return traces


def test_references_are_registered_and_pass_on_the_papers_references():
    assert "REFERENCES" in BY_ID and "FMU-STATE" in BY_ID and "BASELINE-TASKS" in BY_ID
    v = R.check_references(_refs())
    assert v.status == "pass", v.measured
    assert "roll amplitude 15°" in v.measured and "stop from 30 km/h to rest 5 s" in v.measured
    assert "f0 + k t within" in v.measured and v.value == 0.0


def _failed(v) -> list[str]:
    assert v.status == "fail", v.measured
    return [f"{s}: {p}" for s, p, *_ in v.violations]


def test_references_fail_on_a_wrong_amplitude_frequency_or_yaw_rate():
    half = _trace("task1", rpy=lambda t, s: np.array([0.5 * s.rpy[0], s.rpy[1], s.rpy[2]]))
    assert _failed(R.check_references(_refs(task1=half))) == ["task1: roll amplitude [deg]"]
    slow = _trace("task1", rpy=lambda t, s: np.array([s.rpy[0], s.rpy[1], 0.9 * s.rpy[2]]))
    assert _failed(R.check_references(_refs(task1=slow))) == ["task1: yaw rate [rad/s]"]
    fast = _trace("task1", warp=lambda t: 1.01 * t)  # every frequency 1 % high
    assert set(_failed(R.check_references(_refs(task1=fast)))) >= {"task1: roll frequency [Hz]",
                                                                    "task1: yaw rate [rad/s]"}


def test_references_fail_on_a_wrong_speed_stop_or_turn():
    slow = _trace("task2", v=lambda t, s: s.I_v_G / 3.6)
    assert "task2: cruise speed [km/h]" in _failed(R.check_references(_refs(task2=slow)))
    quick_stop = _trace("task2", warp=lambda t: t if t < 2.0 else 2.0 + 1.25 * (t - 2.0))  # the stop in 4 s
    assert "task2: stop from 30 km/h to rest [s]" in _failed(R.check_references(_refs(task2=quick_stop)))
    crooked = _trace("task3", rpy=lambda t, s: s.rpy + np.array([0.0, 0.0, math.radians(1.0)]))
    assert _failed(R.check_references(_refs(task3=crooked))) == ["task3: yaw minus heading [deg]"]
    tilted = _trace("task3", rpy=lambda t, s: s.rpy + np.array([0.0, math.radians(0.1), 0.0]))
    assert _failed(R.check_references(_refs(task3=tilted))) == ["task3: pitch throughout [deg]"]


def test_references_fail_on_a_chirp_that_sweeps_too_fast():
    def wrong(t, s):  # the phase 2π(f0 t + k t²): instantaneous frequency f0 + 2 k t
        a = CHIRP_AMPLITUDE * smoothstep(t / RAMP_DURATION) * math.sin(2 * math.pi * (CHIRP_F0 * t + CHIRP_K * t * t))
        return np.array([a, a, a])

    failed = _failed(R.check_references(_refs(chirp=_trace("chirp", rpy=wrong))))
    assert failed == ["chirp: roll frequency [Hz]", "chirp: pitch frequency [Hz]", "chirp: yaw frequency [Hz]"]


def test_references_without_a_trace_or_its_rows_is_an_error():
    traces = _refs()
    del traces["chirp"]
    assert R.check_references(traces).status == "error"
    bare = Trace(meta={}, rows={"t": np.arange(5) * DT})
    assert R.check_references(_refs(task3=bare)).status == "error"
    diverged = _trace("task2")
    diverged.meta["duration_s"] = 30.0  # the run stopped before its planned end: not measurable, not a wrong reference
    v = R.check_references(_refs(task2=diverged))
    assert v.status == "error" and "ended at t = 18.00 s" in v.reason


def test_zero_crossings_are_interpolated():
    t = np.arange(0, 2.0001, 0.01)
    z = R.zero_crossings(t, np.sin(2 * np.pi * 0.7 * t + 0.1))
    want = (np.arange(1, 3) * np.pi - 0.1) / (2 * np.pi * 0.7)
    assert np.allclose(z, want, atol=1e-5)


# --- FMU-STATE and PLANT-ORACLE, on the code and on a mutant copy -------------------------------------

@pytest.fixture(scope="module")
def snapshot(tmp_path_factory):
    return runner.snapshot_sources(tmp_path_factory.mktemp("snapshot") / "src")


_STATE = ("import json, sys; from pathlib import Path; from fmus.build import build_fmu; "
          "from verification.robot.urdf import urdf_path; "
          "from verification.requirements.fmu_checks import state_verdict; "
          "out = Path(sys.argv[1]); build_fmu('controller', urdf_path(), out / 'fmus'); "
          "v = state_verdict(out, True); print(json.dumps({'status': v.status, 'measured': v.measured}))")
_ORACLE = ("import json; from verification.requirements.oracles import plant_oracle, RATE_NAME; "
           "from verification.robot.urdf import urdf_path; r = plant_oracle(urdf_path(), 2, 7); "
           "print(json.dumps({'passed': r['passed'], 'rate': r['worst_rate'], 'rest': r['worst']}))")


def _in_copy(snapshot, name, code, tmp_path, *args) -> dict:
    mutant = None if name is None else {m.name: m for m in cat.load_catalog()}[name]
    log = tmp_path / f"{name}.log"
    rc = runner.run_in_copy(snapshot, mutant, ["-c", code, *args], log, 600)
    assert rc == 0, log.read_text()[-3000:]
    return json.loads(log.read_text().strip().splitlines()[-1])


def test_fmu_state_passes_on_the_code(tmp_path):
    from fmus.build import build_fmu
    from verification.requirements.fmu_checks import state_verdict
    from verification.robot.urdf import urdf_path

    build_fmu("controller", urdf_path(), tmp_path / "fmus")
    v = state_verdict(tmp_path, True)
    assert v.status == "pass", v.measured
    assert "bit-identical" in v.measured and "warm start x[29]" in v.measured and "|I_lin| =" in v.measured


@pytest.mark.parametrize("name", ["fmu-restore-no-warm-start", "fmu-restore-no-integral"])
def test_fmu_state_fails_on_a_restore_that_forgets_part_of_the_state(snapshot, tmp_path, name):
    res = _in_copy(snapshot, name, _STATE, tmp_path, str(tmp_path / "out"))
    assert res["status"] == "fail" and "differs from step 50" in res["measured"], res


def test_fmu_state_without_an_fmu_is_an_error(tmp_path):
    from verification.requirements.fmu_checks import state_verdict

    assert state_verdict(tmp_path, True).status == "error"


def test_the_plant_oracle_sees_what_the_jets_and_gravity_do(snapshot, tmp_path, urdf):
    from verification.requirements.oracles import RATE_NAME, plant_oracle
    from verification.requirements.registry import ORACLE_RATE_TOL

    r = plant_oracle(urdf, 2, 7)
    assert r["passed"] and r["worst_rate"] < 1e-2 * ORACLE_RATE_TOL and RATE_NAME in r["max_abs_difference"]
    for name, least in (("plant-gravity-standard", 0.1), ("plant-jet-offset", 1.0), ("plant-physics-step", 10.0)):
        res = _in_copy(snapshot, name, _ORACLE, tmp_path)
        assert not res["passed"] and res["rate"] > least, (name, res)
        assert res["rest"] < 1e-9, (name, res)  # the kinematics agree: only the momentum rate sees these


def test_the_non_stl_thresholds_are_written_from_the_constants_the_checks_use():
    """L1-REDUCED, L1-LOCAL, L1-CLOSED-LOOP, FIG2-COMPARISON and STABLE-RANGE state their thresholds
    from the checks' constants: changed constants change the prose (in a fresh interpreter)."""
    import subprocess
    import sys

    code = (
        "import math\n"
        "from verification.lemma1 import checks, sampled\n"
        "import controller.paper as paper\n"
        "checks.VDOT_TOL = 3e-7; checks.LOCAL_RATE_MARGIN = 2.5; checks.REDUCED_MAX_INITIAL = math.radians(100)\n"
        "sampled.ROUNDING_ULPS = 128\n"
        "paper.STABLE_RANGES = dict(paper.STABLE_RANGES, c2=(25.0, 55.0))\n"
        "import verification.requirements.figures as fig; fig.FIG2_WINDOW = 4.0\n"
        "from verification.requirements.registry import REQUIREMENTS\n"
        "by = {r.id: r.threshold for r in REQUIREMENTS}\n"
        "print(by['L1-REDUCED']); print(by['L1-LOCAL']); print(by['L1-CLOSED-LOOP']); print(by['FIG2-COMPARISON'])\n"
        "print(by['STABLE-RANGE'])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "V̇ <= 3e-07·max(1,V)" in out and "errors up to 100°" in out
    assert "<= 2.5 × ln(θ0/1°)" in out and "128ε|V|" in out and "every 4 s window" in out
    assert "25 <= c2 <= 55" in out
