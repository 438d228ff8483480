"""plant.sensors: the interface between plant and controller (measurement delay, white sensor
noise, sensor freeze, command delay), fed with real DART plant states."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from plant.dart_plant import JetPlant, PlantState
from plant.sensors import Interface, InterfaceConfig, small_rotation
from plant.skeleton import _log_so3

START = {"I_p_B": np.array([0.0, 0.0, 5.0])}
FIELDS = ("t", "I_p_B", "I_R_B", "I_v_B", "I_omega_B", "s", "ds", "T")


def plant_states(plant: JetPlant, n: int, n_sub: int = 10) -> list[PlantState]:
    """n states of a moving plant, one per control period of n_sub physics steps."""
    plant.trim(**START)
    u1 = np.array([20.0, -15.0, 10.0, -5.0])
    u2 = 0.2 * np.sin(np.arange(plant.n))
    out = [plant.state()]
    for _ in range(n - 1):
        plant.advance(u1, u2, n_sub)
        out.append(plant.state())
    return out


def same(a: PlantState, b: PlantState) -> bool:
    """Every field bit for bit."""
    return all(np.asarray(getattr(a, f)).tobytes() == np.asarray(getattr(b, f)).tobytes() for f in FIELDS)


def test_perfect_interface_passes_the_same_objects(plant):
    iface = Interface()
    for st in plant_states(plant, 5):
        assert iface.measure(st) is st
    u1, u2 = np.ones(4), np.ones(25)
    v1, v2 = iface.actuate(u1, u2)
    assert v1 is u1 and v2 is u2
    assert InterfaceConfig().perfect and InterfaceConfig(freeze_t=None, seed=4).perfect


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_a_k_period_delay_shifts_the_measurement_by_exactly_k_periods(plant, k):
    states = plant_states(plant, 12)
    iface = Interface(InterfaceConfig(measurement_delay=k))
    seen = [iface.measure(st) for st in states]
    for j, m in enumerate(seen):
        assert same(m, states[max(0, j - k)]), j
    assert seen[-1].t == pytest.approx(states[-1].t - k * 0.01)


def test_delay_and_noise_together_delay_the_noisy_reading(plant):
    """The noise is drawn when the reading is taken: delayed by 2, the controller sees at call j
    exactly what an undelayed interface with the same seed saw at call j − 2."""
    states = plant_states(plant, 10)
    noise = {"attitude_noise_deg": 0.5, "omega_noise": 0.01, "joint_position_noise": 1e-3, "thrust_noise": 0.5,
             "seed": 9}
    ref_iface = Interface(InterfaceConfig(**noise))
    now = [ref_iface.measure(st) for st in states]
    late = Interface(InterfaceConfig(measurement_delay=2, **noise))
    for j, st in enumerate(states):
        assert same(late.measure(st), now[max(0, j - 2)])


def test_command_delay_applies_the_previous_command(plant):
    iface = Interface(InterfaceConfig(command_delay=1))
    cmds = [(np.full(4, float(i)), np.full(25, 0.01 * i)) for i in range(1, 6)]
    applied = [iface.actuate(*c) for c in cmds]
    assert not applied[0][0].any() and not applied[0][1].any()  # nothing held yet: rest
    for j in range(1, 5):
        np.testing.assert_array_equal(applied[j][0], cmds[j - 1][0])
        np.testing.assert_array_equal(applied[j][1], cmds[j - 1][1])
    start = (np.full(4, 3.0), np.zeros(25))
    first = Interface(InterfaceConfig(command_delay=1), initial_command=start).actuate(*cmds[0])
    assert first[0] is start[0]
    u1 = np.zeros(4)
    held = Interface(InterfaceConfig(command_delay=1))
    held.actuate(u1, np.zeros(25))
    u1[:] = 7.0  # the caller reuses its array: the held command is a copy
    assert not held.actuate(u1, np.zeros(25))[0].any()


def test_a_frozen_sensor_holds_its_last_reading(plant):
    """freeze_t = 0.05 s (control period 10 ms): readings at t < 0.05 pass, from t = 0.05 on the
    controller sees the reading of t = 0.04 (noise included), unchanged; with a 1-period delay the
    hold starts one period later."""
    states = plant_states(plant, 12)
    iface = Interface(InterfaceConfig(freeze_t=0.05, thrust_noise=0.3, seed=1))
    seen = [iface.measure(st) for st in states]
    assert seen[4].t == pytest.approx(0.04)
    for j in range(4):
        assert seen[j].t == states[j].t and np.abs(seen[j].T - states[j].T).max() > 0
    for m in seen[5:]:
        assert m is seen[4]
    assert np.abs(states[-1].s - states[4].s).max() > 1e-3  # the plant did move on
    late = Interface(InterfaceConfig(freeze_t=0.05, measurement_delay=1))
    seen = [late.measure(st) for st in states]
    assert all(same(seen[j], states[j - 1]) for j in range(1, 6)) and all(m is seen[5] for m in seen[6:])
    frozen_at_once = Interface(InterfaceConfig(freeze_t=0.0))
    assert all(frozen_at_once.measure(st) is states[0] for st in states)


def test_sensor_noise_has_the_stated_std_and_is_seeded(plant):
    """4000 readings of one state: every field's error has its stated std within 5 % (attitude: the
    body-frame rotation vector of R_trueᵀ R_meas, per component, in degrees), zero mean; the same
    seed gives the same bits, another seed other numbers, reset() starts over."""
    cfg = InterfaceConfig(attitude_noise_deg=0.8, position_noise=0.01, velocity_noise=0.02, omega_noise=0.03,
                          joint_position_noise=0.002, joint_velocity_noise=0.04, thrust_noise=1.5, seed=3)
    st = plant_states(plant, 2)[1]
    iface = Interface(cfg)
    readings = [iface.measure(st) for _ in range(4000)]
    err = {"I_R_B": np.degrees([_log_so3(st.I_R_B.T @ r.I_R_B) for r in readings])}
    for f in ("I_p_B", "I_v_B", "I_omega_B", "s", "ds", "T"):
        err[f] = np.array([getattr(r, f) - getattr(st, f) for r in readings])
    sigma = {"I_R_B": 0.8, "I_p_B": 0.01, "I_v_B": 0.02, "I_omega_B": 0.03, "s": 0.002, "ds": 0.04, "T": 1.5}
    for f, e in err.items():
        std = e.std(axis=0)
        assert np.all(np.abs(std / sigma[f] - 1) < 0.05), (f, std)
        assert np.all(np.abs(e.mean(axis=0)) < 0.1 * sigma[f]), f
    for r in readings[:5]:
        assert r.t == st.t and np.abs(r.I_R_B.T @ r.I_R_B - np.eye(3)).max() < 1e-14  # still a rotation
    again = Interface(cfg)
    assert all(same(again.measure(st), r) for r in readings[:20])
    iface.reset()
    assert same(iface.measure(st), readings[0])
    other = Interface(InterfaceConfig(**{**cfg.__dict__, "seed": 4})).measure(st)
    assert np.abs(other.T - readings[0].T).min() > 0


def test_zero_std_fields_pass_unchanged_beside_noisy_ones(plant):
    st = plant_states(plant, 2)[1]
    m = Interface(InterfaceConfig(thrust_noise=1.0)).measure(st)
    for f in FIELDS:
        if f != "T":
            assert getattr(m, f) is getattr(st, f), f
    assert np.abs(m.T - st.T).max() > 0


def test_small_rotation_is_rodrigues():
    d = np.array([0.01, -0.02, 0.015])
    R = small_rotation(d)
    np.testing.assert_allclose(_log_so3(R), d, atol=1e-15)
    assert math.isclose(np.degrees(np.arccos((np.trace(R) - 1) / 2)), np.degrees(np.linalg.norm(d)), rel_tol=1e-9)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"measurement_delay": 4}, "measurement_delay"), ({"measurement_delay": 1.0}, "measurement_delay"),
     ({"command_delay": 2}, "command_delay"), ({"command_delay": True}, "command_delay"),
     ({"attitude_noise_deg": -1.0}, "attitude_noise_deg"), ({"omega_noise": float("nan")}, "omega_noise"),
     ({"joint_position_noise": math.inf}, "joint_position_noise"), ({"thrust_noise": "1"}, "thrust_noise"),
     ({"freeze_t": -0.1}, "freeze_t"), ({"seed": -2}, "seed")],
)
def test_bad_interface_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"InterfaceConfig: field '{field}' = .*; expected"):
        InterfaceConfig(**kwargs)


def test_sensors_module_imports_numpy_only():
    code = ("import sys; import plant.sensors; bad = [m for m in ('dartpy', 'pinocchio', 'controller') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stdout + done.stderr
