"""The plant-side imperfections of PlantConfig (real DART): jet lag and second-order response
against their closed forms, the actual-thrust rate limit, band-limited thrust noise (std,
bandwidth, seeding), weak / flamed-out jets, a frozen joint, and bit-identity with every
imperfection off (a closed loop with the default PlantConfig equals one with every imperfection
set to zero explicitly, every Trace row)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.dart_plant import JetPlant, PlantConfig

START = {"I_p_B": np.array([0.0, 0.0, 5.0])}
T0 = np.array([60.0, 70.0, 120.0, 110.0])  # [N], away from every bound
#: every imperfection explicitly at its "off" value
ALL_ZERO = {"thrust_tau": 0.0, "thrust_omega_n": 0.0, "thrust_zeta": 1.0, "thrust_rate_limit": 0.0,
            "thrust_noise_std": 0.0, "thrust_noise_bandwidth": 10.0, "seed": 0, "fault_jet": "",
            "fault_jet_T_max_fraction": 0.0, "fault_jet_t": 0.0, "fault_joint": "", "fault_joint_t": 0.0}


def thrust_history(plant: JetPlant, calls, u1=None, u2=None) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], T [N]) after every call of advance(u1, u2, n) for n in ``calls`` (start included)."""
    u1 = np.zeros(plant.m) if u1 is None else u1
    u2 = np.zeros(plant.n) if u2 is None else u2
    t, T = [plant.state().t], [plant.state().T]
    for n in calls:
        plant.advance(u1, u2, n)
        st = plant.state()
        t.append(st.t)
        T.append(st.T)
    return np.array(t), np.array(T)


# --- configuration ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, field",
    [({"thrust_tau": -0.1}, "thrust_tau"), ({"thrust_tau": math.inf}, "thrust_tau"),
     ({"thrust_omega_n": float("nan")}, "thrust_omega_n"), ({"thrust_tau": 0.05, "thrust_omega_n": 30.0},
                                                            "thrust_omega_n"),
     ({"thrust_zeta": 0.0}, "thrust_zeta"), ({"thrust_rate_limit": -5.0}, "thrust_rate_limit"),
     ({"thrust_noise_std": 1.0}, "thrust_noise_std"), ({"thrust_noise_std": -0.01}, "thrust_noise_std"),
     ({"thrust_noise_bandwidth": 0.0}, "thrust_noise_bandwidth"),
     ({"thrust_noise_bandwidth": 501.0}, "thrust_noise_bandwidth"), ({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"),
     ({"seed": True}, "seed"), ({"fault_jet": None}, "fault_jet"), ({"fault_jet_T_max_fraction": 1.5},
                                                                   "fault_jet_T_max_fraction"),
     ({"fault_jet_t": -1.0}, "fault_jet_t"), ({"fault_joint_t": float("nan")}, "fault_joint_t"),
     ({"fault_joint": 3}, "fault_joint")],
)
def test_bad_imperfection_parameters_name_the_field_the_value_and_the_range(kwargs, field):
    with pytest.raises(ValueError, match=f"PlantConfig: field '{field}' = .*; expected"):
        PlantConfig(**kwargs)


def test_unknown_fault_names_are_rejected_with_the_names_of_the_urdf(urdf):
    with pytest.raises(ValueError, match=r"field 'fault_jet' = 'nose'; expected '' or one of \['left_arm'"):
        JetPlant(urdf, PlantConfig(fault_jet="nose"))
    with pytest.raises(ValueError, match=r"field 'fault_joint' = 'neck_pitch'; expected '' or one of the 25"):
        JetPlant(urdf, PlantConfig(fault_joint="neck_pitch"))


def test_every_imperfection_is_off_by_default():
    assert PlantConfig() == PlantConfig(**ALL_ZERO)
    assert not PlantConfig().jet_imperfect
    assert PlantConfig(thrust_tau=0.05).jet_imperfect and PlantConfig(fault_jet="left_arm").jet_imperfect


def test_T_cmd_needs_a_jet_imperfection(plant):
    with pytest.raises(ValueError, match="'T_cmd': differs from 'T'"):
        plant.reset(T=T0, T_cmd=T0 + 1.0, **START)
    plant.reset(T=T0, T_cmd=T0, **START)  # the same: fine
    assert plant.T_cmd is plant.T


# --- bit-identity with everything off ----------------------------------------------------------
def _rows(trace) -> dict:
    return {k: np.asarray(v) for k, v in trace.rows.items() if not k.endswith("time_s")}  # wall-clock rows differ


def test_closed_loop_with_imperfections_explicitly_zero_is_bit_identical(urdf):
    """Task 1, 0.5 s, task-based controller: PlantConfig() and PlantConfig(every imperfection 0)
    give the same Trace, every row bit for bit; so does a plant whose jet model runs but is inert
    (a 'fault' to 100 % of T_max from t = 0, a rate limit no command reaches), and a joint fault
    after the end of the run."""
    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.closed_loop import run_closed_loop

    ref = make_reference("task1", START["I_p_B"])
    configs = [PlantConfig(), PlantConfig(**ALL_ZERO),
               PlantConfig(fault_jet="left_foot", fault_jet_T_max_fraction=1.0, thrust_rate_limit=1e6),
               PlantConfig(fault_joint="l_elbow", fault_joint_t=10.0)]
    runs = [_rows(run_closed_loop(urdf, ref, ControllerParams(), 0.5, cfg, record_links=False)) for cfg in configs]
    assert len(runs[0]["t"]) == 51
    # a configured (if inert) jet model or fault makes an imperfect loop, which also records the rows its
    # checks need (verification.loops.closed_loop.record_imperfect_row); every imperfection 0 records none
    imperfect_rows = {"T_cmd", "T_lo", "T_hi", "plant_thrust_rate_limits", "plant_thrust_bound_clips", "u1_applied",
                      "u2_applied", "meas_t", "meas_I_p_B", "meas_I_R_B"}
    assert runs[1].keys() == runs[0].keys()
    for cfg, rows in zip(configs[1:], runs[1:]):
        assert set(rows) - set(runs[0]) in (set(), imperfect_rows) and set(runs[0]) <= set(rows)
        diff = [k for k in runs[0] if rows[k].tobytes() != runs[0][k].tobytes()]
        assert not diff, f"{cfg}: rows {diff} differ from the default plant's"
        if "T_cmd" in rows:  # the inert jet model: its command is its actual thrust, bit for bit
            assert rows["T_cmd"].tobytes() == rows["T"].tobytes()


@pytest.mark.parametrize("mode", ["ideal", "torque"])
def test_inert_jet_model_equals_the_perfect_plant_bit_for_bit(urdf, mode):
    """The jet model's per-step path with nothing to do (lag of 1e-9 s << dt, rate limit above
    every command) against the perfect plant's planned path: the same state and counters, with
    thrusts clipping at both bounds and random rates, in calls of 1, 3 and 10 steps."""
    rng = np.random.default_rng(4)
    push = np.array([150.0, -150.0, 0.0, 150.0])  # jets 0 and 3 into T_max, jet 1 into T_min
    inputs = [(push + rng.uniform(-100, 100, 4), rng.uniform(-0.5, 0.5, 25), [10, 1, 3][i % 3]) for i in range(30)]
    out = []
    for cfg in (PlantConfig(joint_mode=mode), PlantConfig(joint_mode=mode, thrust_tau=1e-9, thrust_rate_limit=1e6)):
        plant = JetPlant(urdf, cfg)
        plant.reset(T=np.array([128.0, 2.0, 100.0, 218.0]), **START)
        rows = []
        for u1, u2, n in inputs:
            plant.advance(u1, u2, n)
            st = plant.state()
            rows.append(np.concatenate([st.I_p_B, st.I_R_B.ravel(), st.nu, st.s, st.T, plant.T_cmd,
                                        plant.thrust_clip_count, plant.thrust_clip_max, [plant.rate_saturations]]))
        out.append(np.array(rows))
    assert out[0][-1, -9:-5][[0, 1, 3]].all()  # the command did clip
    assert out[1].tobytes() == out[0].tobytes()


# --- jet dynamics ------------------------------------------------------------------------------
def test_first_order_lag_step_response_matches_the_closed_form(urdf):
    """Command stepped from T0 to T1 (reset with T_cmd = T1, u1 = 0): the actual thrust is
    T1 + (T0 − T1) exp(−t/τ) at every state (exact discretization: to round-off); PlantState.T
    is that actual thrust, T_cmd stays T1."""
    tau = 0.04
    plant = JetPlant(urdf, PlantConfig(thrust_tau=tau))
    T1 = T0 + np.array([30.0, -40.0, 50.0, 0.0])
    plant.reset(T=T0, T_cmd=T1, **START)
    t, T = thrust_history(plant, [1, 1, 3, 10, 10, 25, 50, 100, 200])
    expected = T1 + (T0 - T1) * np.exp(-t[:, None] / tau)
    np.testing.assert_allclose(T, expected, rtol=1e-12, atol=1e-11)
    assert abs(T[-1] - T1).max() < 1e-2 and abs(T[1] - T0)[:3].min() > 0.5  # it moved, and lags
    np.testing.assert_array_equal(plant.T_cmd, T1)


def test_second_order_step_response_matches_the_closed_form(urdf):
    """ω_n = 40 rad/s, ζ = 0.3 (underdamped): T1 − (T1 − T0) e^{−ζω_n t} (cos ω_d t + ζ/√(1−ζ²)
    sin ω_d t), ω_d = ω_n √(1−ζ²), at every state; the overshoot is ~37 % of the step."""
    w, z = 40.0, 0.3
    plant = JetPlant(urdf, PlantConfig(thrust_omega_n=w, thrust_zeta=z))
    T1 = T0 + np.array([20.0, -30.0, 40.0, 0.0])
    plant.reset(T=T0, T_cmd=T1, **START)
    t, T = thrust_history(plant, [1, 2, 7, 10, 10, 20, 30, 50, 100])
    wd = w * math.sqrt(1 - z * z)
    shape = np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z) * np.sin(wd * t))
    np.testing.assert_allclose(T, T1 - (T1 - T0) * shape[:, None], rtol=1e-10, atol=1e-9)
    assert plant.thrust_bound_clip_count.sum() == 0
    # overshoot on the way: sample densely
    plant.reset(T=T0, T_cmd=T1, **START)
    _, T = thrust_history(plant, [1] * 120)
    peak = (T[:, 0].max() - T1[0]) / (T1[0] - T0[0])
    assert abs(peak - math.exp(-z * math.pi / math.sqrt(1 - z * z))) < 0.01, peak


def test_second_order_overshoot_is_clipped_at_T_max_and_counted(urdf):
    """A step to T_max with ζ = 0.3 would overshoot it: the actual thrust stays <= T_max and the
    bound-clip counter counts the steps held there."""
    plant = JetPlant(urdf, PlantConfig(thrust_omega_n=40.0, thrust_zeta=0.3))
    T_max = np.array([j.T_max for j in plant.jets])
    plant.reset(T=T0, T_cmd=T_max, **START)
    _, T = thrust_history(plant, [1] * 150)
    assert (T <= T_max).all() and (T == T_max).any(axis=0)[:3].all()
    assert plant.thrust_bound_clip_count[:3].min() > 0 and plant.thrust_bound_clip_count[3] > 0


@pytest.mark.parametrize("tau", [0.0, 0.03])
def test_rate_limit_holds_on_the_actual_thrust(urdf, tau):
    """R = 20 N/s on the actual thrust, the command stepped by ±30 N (no lag: the actual thrust
    ramps at exactly R until it meets the command, 1.5 s; with a lag, |ΔT| <= R dt at every
    step, and the counter counts the limited steps). The command's own counters stay 0."""
    R, dt = 20.0, 1e-3
    plant = JetPlant(urdf, PlantConfig(thrust_tau=tau, thrust_rate_limit=R))
    step = np.array([30.0, -30.0, 30.0, 0.0])
    plant.reset(T=T0, T_cmd=T0 + step, **START)
    t, T = thrust_history(plant, [1] * 300 + [100] * 25)
    dT = np.diff(T[:301], axis=0)
    assert np.abs(dT).max() <= R * dt * (1 + 1e-9)
    if tau == 0.0:
        ramp = T0 + np.sign(step) * np.minimum(R * t[:, None], np.abs(step))
        np.testing.assert_allclose(T, ramp, rtol=0, atol=1e-9)
        assert set(plant.thrust_rate_limit_count[:3]) <= {1499, 1500} and plant.thrust_rate_limit_count[3] == 0
    else:
        assert 1000 < plant.thrust_rate_limit_count[0] < 1600 and plant.thrust_rate_limit_count[3] == 0
        np.testing.assert_allclose(T[-1], T0 + step, atol=1e-6)
    assert plant.thrust_clip_count.sum() == 0 and plant.rate_saturations == 0


def test_thrust_noise_has_the_stated_std_bandwidth_and_is_seeded(urdf):
    """σ = 2 %, f_c = 40 Hz, u1 = 0 at the hover trim T_0: over 8 s the relative error T/T_0 − 1
    of every jet has std σ within 5 % and lag-1 autocorrelation exp(−2π f_c dt) within 0.02;
    the same seed gives the same bits (also across a reset), another seed other numbers."""
    sigma, fc, dt = 0.02, 40.0, 1e-3
    plant = JetPlant(urdf, PlantConfig(thrust_noise_std=sigma, thrust_noise_bandwidth=fc, seed=7))
    plant.trim(**START)
    T_trim = plant.T.copy()
    _, T = thrust_history(plant, [1] * 8000)
    n = T[200:] / T_trim - 1.0  # past the start from n = 0 (0.2 s = 50 filter time constants)
    std = n.std(axis=0)
    assert np.all(np.abs(std / sigma - 1) < 0.05), std
    rho = np.array([np.corrcoef(n[:-1, k], n[1:, k])[0, 1] for k in range(4)])
    assert np.all(np.abs(rho - math.exp(-2 * math.pi * fc * dt)) < 0.02), rho
    assert abs(n.mean()) < 0.2 * sigma
    # seeding: the same seed, a reset, and another seed
    first = T[:60]
    plant.trim(**START)
    _, again = thrust_history(plant, [1] * 59)
    assert again.tobytes() == first.tobytes()
    other = JetPlant(urdf, PlantConfig(thrust_noise_std=sigma, thrust_noise_bandwidth=fc, seed=8))
    other.trim(**START)
    _, T8 = thrust_history(other, [1] * 59)
    assert np.abs(T8[1:] - first[1:]).min() > 0


def test_a_weak_and_a_flamed_out_jet_never_exceed_their_new_limit(urdf):
    """Jet 0 weakens to 40 % of T_max at t_f = 0.1 s, then (another plant) jet 2 flames out (0 N):
    from t_f on the actual thrust is <= f T_max at every physics step (lag, noise and a command
    ramping up at full rate included), before t_f it is above that; the other jets are unchanged
    by the fault, and the commanded thrust does not know of it."""
    for jet, f in ((0, 0.4), (2, 0.0)):
        kw = {"thrust_tau": 0.02, "thrust_noise_std": 0.01, "thrust_noise_bandwidth": 30.0, "seed": 3}
        name = ["left_arm", "right_arm", "left_foot", "right_foot"][jet]
        plant = JetPlant(urdf, PlantConfig(fault_jet=name, fault_jet_T_max_fraction=f, fault_jet_t=0.1, **kw))
        ref = JetPlant(urdf, PlantConfig(**kw))
        T_max = plant.jets[jet].T_max
        start = T0.copy()
        start[jet] = 0.5 * T_max
        u1 = np.full(4, 100.0)
        for p in (plant, ref):
            p.reset(T=start, **START)
        t, T = thrust_history(plant, [1] * 300, u1=u1)
        _, T_ref = thrust_history(ref, [1] * 300, u1=u1)
        after = t >= 0.1 - 1e-12
        assert T[after, jet].max() <= f * T_max and T[~after, jet].min() > f * T_max
        assert T[after, jet].max() == f * T_max or f == 0.0
        others = [k for k in range(4) if k != jet]
        np.testing.assert_array_equal(T[:, others], T_ref[:, others])  # the same noise draws and lag
        assert plant.T_cmd[jet] == ref.T_cmd[jet] > f * T_max
        assert plant.thrust_bound_clip_count[jet] == 201 and plant.thrust_bound_clip_count[others].sum() == 0
        lo, hi = plant.thrust_bounds()
        assert hi[jet] == f * T_max and lo[jet] == 0.0 and plant.thrust_bounds(0.05)[1][jet] == T_max


@pytest.mark.parametrize("mode", ["ideal", "torque"])
def test_a_frozen_joint_stays_where_it_was_at_the_fault(urdf, mode):
    """l_elbow freezes at t_f = 0.05 s while commanded at 0.4 rad/s (and every joint moves): from
    t_f on its position equals s(t_f) and its velocity is 0 (DART locks it), whatever u2 says;
    the other joints keep following u2 (ideal mode: exactly; torque mode: the eq. (9) loop)."""
    plant = JetPlant(urdf, PlantConfig(joint_mode=mode, fault_joint="l_elbow", fault_joint_t=0.05))
    i = plant.joint_names.index("l_elbow")
    plant.trim(**START)
    u2 = 0.1 * np.cos(np.arange(plant.n))
    u2[i] = 0.4
    states = []
    for n in [7, 13, 30, 1, 49, 100]:  # 0.007, 0.02, 0.05 (= t_f), 0.051, 0.1, 0.2 s
        plant.advance(np.zeros(plant.m), u2, n)
        states.append(plant.state())
    at_fault = states[2]
    assert at_fault.t == pytest.approx(0.05) and at_fault.s[i] > plant.home[i] + 0.01
    for st in states[3:]:
        assert st.s[i] == at_fault.s[i] and st.ds[i] == 0.0
    others = np.delete(np.arange(plant.n), i)
    moved = states[-1].s[others] - at_fault.s[others]
    if mode == "ideal":
        np.testing.assert_allclose(states[-1].ds[others], u2[others], rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved, 0.15 * u2[others], rtol=0.1, atol=2e-4)
    # a reset before t_f unlocks it again
    plant.trim(**START)
    plant.advance(np.zeros(plant.m), u2, 20)
    assert plant.state().s[i] > plant.home[i] + 0.002


def test_grouping_steps_into_calls_changes_nothing_with_every_imperfection_on(urdf):
    """Lag, rate limit, noise, a weak jet and a frozen joint, with thrusts ramping: one call of
    120 steps, single steps and a mix give the same bits (state, thrusts, counters, noise state)."""
    cfg = PlantConfig(thrust_omega_n=60.0, thrust_zeta=0.7, thrust_rate_limit=60.0, thrust_noise_std=0.01,
                      thrust_noise_bandwidth=20.0, seed=5, fault_jet="right_arm", fault_jet_T_max_fraction=0.3,
                      fault_jet_t=0.037, fault_joint="r_knee", fault_joint_t=0.0505)
    u1 = np.array([100.0, 100.0, -80.0, 30.0])
    u2 = 0.2 * np.sin(np.arange(25) + 1.0)
    out = []
    for calls in ([120], [1] * 120, [5, 33, 1, 1, 60, 20]):
        plant = JetPlant(urdf, cfg)
        plant.reset(T=T0, **START)
        for n in calls:
            plant.advance(u1, u2, n)
        st = plant.state()
        out.append((np.concatenate([plant.skel.getPositions(), plant.skel.getVelocities(), st.T, plant.T_cmd,
                                    plant.thrust_rate_limit_count, plant.thrust_bound_clip_count,
                                    plant.thrust_clip_count]).tobytes(), str(plant.imperfection_state())))
    assert out[1] == out[0] and out[2] == out[0]


def test_imperfection_state_restores_a_run_bit_for_bit(urdf):
    """Save positions, velocities, thrusts, steps and imperfection_state() (what the plant FMU
    saves) before a joint fault, fly past it, restore, fly again: the same bits, the joint
    unlocked again before its t_f and locked after."""
    cfg = PlantConfig(thrust_tau=0.03, thrust_noise_std=0.02, seed=2, fault_joint="l_knee", fault_joint_t=0.03)
    plant = JetPlant(urdf, cfg)
    plant.reset(T=T0, **START)
    u1, u2 = np.full(4, 20.0), np.full(25, 0.05)
    plant.advance(u1, u2, 20)
    snap = (plant.skel.getPositions().copy(), plant.skel.getVelocities().copy(), plant.T.copy(), plant.steps,
            plant.world.getTime(), plant.imperfection_state())
    plant.advance(u1, u2, 40)
    first = (plant.skel.getPositions().tobytes(), plant.T.tobytes(), plant.T_cmd.tobytes())
    plant.skel.setPositions(snap[0])
    plant.skel.setVelocities(snap[1])
    plant.T, plant.steps = snap[2].copy(), snap[3]
    plant.world.setTime(snap[4])
    plant.set_imperfection_state(snap[5])
    assert not plant._locked
    plant.advance(u1, u2, 40)
    assert plant._locked
    assert (plant.skel.getPositions().tobytes(), plant.T.tobytes(), plant.T_cmd.tobytes()) == first
