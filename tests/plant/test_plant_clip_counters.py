"""JetPlant's clip counters in closed form, and the exactness of advance's per-call planning.

Counters (class docstring of JetPlant), since the last reset: ``thrust_clip_count`` /
``thrust_clip_max`` [N] per jet, ``joint_clip_count`` / ``joint_clip_max`` [rad/s] per joint,
``rate_saturations``. ``advance(u1, u2, n)`` plans the thrusts and joint-limit clipping once per
call and keeps DART's forces and commands between steps: grouping the same physics steps into
different calls must give the same numbers bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from plant.dart_plant import GRAVITY, JetPlant, PlantConfig, PlantDiverged
from plant.joints import DIVERGED_VELOCITY

START = {"I_p_B": np.array([0.0, 0.0, 5.0])}
RATE = 100.0  # [N/s] = rate_max of every jet of the default URDF


def counters(plant: JetPlant) -> dict:
    return {"thrust_clip_count": plant.thrust_clip_count.copy(), "thrust_clip_max": plant.thrust_clip_max.copy(),
            "joint_clip_count": plant.joint_clip_count.copy(), "joint_clip_max": plant.joint_clip_max.copy(),
            "rate_saturations": plant.rate_saturations}


def bounds(plant: JetPlant) -> tuple[np.ndarray, np.ndarray]:
    return np.array([j.T_min for j in plant.jets]), np.array([j.T_max for j in plant.jets])


@pytest.mark.parametrize("calls", [[30], [1] * 30, [2, 1, 20, 7]], ids=["one call", "single steps", "mixed"])
def test_thrust_clips_at_T_max_and_T_min_closed_form(plant, calls):
    """Jet 0 ramps up into T_max, jet 1 down into T_min, from 2.5 steps away: with dT = rate dt
    the update of step k clips iff T0 ± k dT passes the bound, i.e. k >= 3, so N − 2 of N steps
    clip; the first by 0.5 dT, the others by dT (the jet sits at its bound). Jet 3 is commanded
    beyond rate_max (rate_saturations) and jet 2 not at all: neither clips."""
    assert all(j.rate_max == RATE for j in plant.jets)
    T_min, T_max = bounds(plant)
    dT = RATE * plant.config.dt  # 0.1 N per step
    T0 = np.array([T_max[0] - 2.5 * dT, T_min[1] + 2.5 * dT, 100.0, 100.0])
    plant.reset(T=T0, **START)
    u1 = np.array([RATE, -RATE, 0.0, 2.5 * RATE])
    for n in calls:
        plant.advance(u1, np.zeros(plant.n), n)
    N = sum(calls)
    np.testing.assert_array_equal(plant.thrust_clip_count, [N - 2, N - 2, 0, 0])
    np.testing.assert_allclose(plant.thrust_clip_max, [dT, dT, 0.0, 0.0], rtol=1e-9, atol=0)
    np.testing.assert_allclose(plant.T, [T_max[0], T_min[1], 100.0, 100.0 + N * dT], rtol=1e-12)
    assert plant.T[0] == T_max[0] and plant.T[1] == T_min[1]  # clipped onto the bound exactly
    assert plant.rate_saturations == N
    assert plant.joint_clip_count.sum() == 0 and plant.joint_clip_max.max() == 0.0


@pytest.mark.parametrize("calls", [[30], [1] * 30, [4, 11, 15]], ids=["one call", "single steps", "mixed"])
def test_joints_driven_into_their_limits_closed_form(plant, calls):
    """``ideal`` mode: the VELOCITY actuator moves a joint by u dt per step (to round-off), so a
    joint started 10.5 steps below its upper limit has its command clipped at steps 11..N: first
    to 0.5 u, then to ~0 (it rests at the limit), i.e. N − 10 counts with max |change| = u. The
    same 7.5 steps above a lower limit with u < 0: N − 7 counts. No other joint counts."""
    dt = plant.config.dt
    j, k = plant.joint_names.index("l_elbow"), plant.joint_names.index("l_shoulder_pitch")
    u_j, u_k = 1.0, -2.0  # [rad/s]
    s0 = plant.home.copy()
    s0[j] = plant.s_upper[j] - 10.5 * u_j * dt
    s0[k] = plant.s_lower[k] - 7.5 * u_k * dt
    plant.reset(s=s0, **START)
    u2 = np.zeros(plant.n)
    u2[j], u2[k] = u_j, u_k
    for n in calls:
        plant.advance(np.zeros(plant.m), u2, n)
    N = sum(calls)
    expected = np.zeros(plant.n, dtype=int)
    expected[j], expected[k] = N - 10, N - 7
    np.testing.assert_array_equal(plant.joint_clip_count, expected)
    np.testing.assert_allclose(plant.joint_clip_max[[j, k]], [abs(u_j), abs(u_k)], rtol=1e-9)
    assert np.delete(plant.joint_clip_max, [j, k]).max() == 0.0
    st = plant.state()
    assert abs(st.s[j] - plant.s_upper[j]) < 1e-12 and abs(st.s[k] - plant.s_lower[k]) < 1e-12
    assert plant.thrust_clip_count.sum() == 0 and plant.rate_saturations == 0


def test_torque_mode_counts_only_the_joint_at_its_limit(urdf):
    """``torque`` mode clips the eq. (9) reference ds* the same way; the joint approaches its limit
    through the torque loop, so only its count is checked (> 0, and no other joint)."""
    plant = JetPlant(urdf, PlantConfig(joint_mode="torque"))
    j = plant.joint_names.index("l_elbow")
    s0 = plant.home.copy()
    s0[j] = plant.s_upper[j] - 0.01
    plant.reset(s=s0, **START)
    u2 = np.zeros(plant.n)
    u2[j] = 1.0
    plant.advance(np.zeros(plant.m), u2, 60)
    assert plant.joint_clip_count[j] > 0
    assert np.delete(plant.joint_clip_count, j).sum() == 0
    assert 0.0 < plant.joint_clip_max[j] <= 1.0


@pytest.mark.parametrize("mode", ["ideal", "torque"])
def test_hover_counts_nothing_and_reset_clears(urdf, mode):
    """Hover at the trim with small joint motion (the benchmark's inputs): no clip of any kind.
    After clipping, ``reset`` (and ``trim``) clear every counter."""
    plant = JetPlant(urdf, PlantConfig(joint_mode=mode))
    plant.trim(**START)
    u2 = 0.05 * np.sin(np.arange(plant.n))
    for i in range(40 if mode == "ideal" else 10):
        plant.advance(np.zeros(plant.m), u2 if (i // 10) % 2 == 0 else -u2, 10)
    c = counters(plant)
    assert c["rate_saturations"] == 0
    for name in ("thrust_clip_count", "thrust_clip_max", "joint_clip_count", "joint_clip_max"):
        assert not c[name].any(), (name, c[name])
    assert c["thrust_clip_count"].shape == c["thrust_clip_max"].shape == (plant.m,)
    assert c["joint_clip_count"].shape == c["joint_clip_max"].shape == (plant.n,)
    # now clip everything, then reset
    T_min, T_max = bounds(plant)
    plant.reset(T=T_max, **START)
    plant.advance(np.full(plant.m, 500.0), np.full(plant.n, 400.0), 5)  # joints reach limits
    assert plant.thrust_clip_count.all() and plant.joint_clip_count.any() and plant.rate_saturations == 5
    plant.trim(**START)
    for name, v in counters(plant).items():
        assert not np.any(v), name


def _run(plant: JetPlant, start: dict, u1, u2, calls) -> dict:
    plant.reset(**start)
    for n in calls:
        plant.advance(u1, u2, n)
    sk = plant.skel
    out = {"positions": sk.getPositions().tobytes(), "velocities": sk.getVelocities().tobytes(),
           "accelerations": sk.getAccelerations().tobytes(), "T": plant.T.tobytes(), "steps": plant.steps,
           "time": plant.world.getTime(), "dart_inputs": (sk.getForces().tobytes(), sk.getCommands().tobytes(),
                                                         sk.getExternalForces().tobytes())}
    out.update({k: np.asarray(v).tobytes() for k, v in counters(plant).items()})
    return out


@pytest.mark.parametrize("mode", ["ideal", "torque"])
def test_grouping_steps_into_calls_changes_nothing_bit_for_bit(urdf, mode):
    """advance(u1, u2, n) is n physics steps, however they are grouped into calls: one call,
    single steps and a mix give the same state, thrusts, counters and DART inputs bit for bit,
    with thrusts clipping at both bounds, one rate saturating and joints running into limits
    mid-call (per-call thrust plan, joint-limit plan, and forces/commands kept by
    world.step(False) reproduce the step-by-step numbers exactly)."""
    plant = JetPlant(urdf, PlantConfig(joint_mode=mode))
    T_min, T_max = bounds(plant)
    dT = RATE * plant.config.dt
    s0 = plant.home.copy()
    j, k = plant.joint_names.index("l_elbow"), plant.joint_names.index("r_knee")
    s0[j] = plant.s_upper[j] - 0.0213
    s0[k] = plant.s_upper[k] - 0.0371
    start = {**START, "s": s0, "ds": 0.1 * np.cos(np.arange(plant.n)),
             "T": np.array([T_max[0] - 3.3 * dT, T_min[1] + 1.7 * dT, 60.0, 80.0])}
    u1 = np.array([RATE, -RATE, 40.0, -250.0])
    u2 = 0.3 * np.sin(np.arange(plant.n) + 0.5)
    u2[j], u2[k] = 1.0, 2.0
    n = 60
    patterns = [[n], [1] * n, [7, 1, 2, n - 20, 10]]
    runs = [_run(plant, start, u1, u2, calls) for calls in patterns]
    assert np.frombuffer(runs[0]["thrust_clip_count"], dtype=int)[:2].all()  # the bounds were hit
    assert np.frombuffer(runs[0]["joint_clip_count"], dtype=int)[[j, k]].all()  # the limits were hit
    for calls, run in zip(patterns[1:], runs[1:]):
        diff = [key for key in run if run[key] != runs[0][key]]
        assert not diff, f"calls {calls}: {diff} differ from one call of {n}"
    forces, commands, external = runs[0]["dart_inputs"]
    assert not np.frombuffer(external).any() and not np.frombuffer(commands).any()  # cleared as by world.step()


def test_divergence_time_is_the_first_bad_step_and_counters_stop_before_it(urdf):
    """Falling at 9999.95 m/s with no thrust: |v_z| = 9999.95 + g k dt reaches 1e4 at step
    k = 6 (k > 0.05 / (g dt) = 5.1). PlantDiverged reports t = 6 dt whether the steps come in
    one call or one by one; ``steps`` counts the bad step, the thrust counters only the 5
    updates before it (jet 0 pushed below T_min = 0 by 0.1 N each), and DART's inputs are
    cleared as world.step() clears them."""
    dt = 1e-3
    v0 = DIVERGED_VELOCITY - 0.05
    k_bad = int(0.05 / (GRAVITY * dt)) + 1
    assert k_bad == 6
    u1 = np.array([-RATE, 0.0, 0.0, 0.0])
    for calls in ([10], [1] * 10, [4, 6]):
        plant = JetPlant(urdf)
        plant.reset(I_p_B=np.array([0.0, 0.0, 5.0]), I_v_B=np.array([0.0, 0.0, -v0]), T=np.zeros(plant.m))
        with pytest.raises(PlantDiverged) as exc:
            for n in calls:
                plant.advance(u1, np.zeros(plant.n), n)
        assert exc.value.t == k_bad * dt, calls
        assert plant.steps == k_bad
        np.testing.assert_array_equal(plant.thrust_clip_count, [k_bad - 1, 0, 0, 0])
        np.testing.assert_allclose(plant.thrust_clip_max, [RATE * dt, 0, 0, 0], rtol=1e-12)
        assert not plant.skel.getCommands().any() and not plant.skel.getExternalForces().any()


def test_thrust_plan_is_the_step_by_step_recursion_bit_for_bit(plant):
    """The per-call thrust plan against the literal per-step update T ← clip(T + rate dt,
    T_min, T_max) (step 4) on random rates and starts, at and beyond the bounds, signed zeros
    included: every T_k, the forces a_k T_k and the clip amounts have the same bits."""
    from plant.thrust import _clip

    rng = np.random.default_rng(11)
    T_min, T_max = bounds(plant)
    dt = plant.config.dt
    for case in range(300):
        n = int(rng.choice([1, 2, 5, 10, 37]))
        T0 = rng.uniform(T_min, T_max)
        pick = rng.random(plant.m)
        T0 = np.where(pick < 0.15, T_max, np.where(pick < 0.3, T_min, T0))
        if case % 7 == 0:
            T0[rng.integers(plant.m)] = -0.0
        rate = rng.choice([0.0, -0.0, 1e-300, 3.0, -40.0, 100.0, -100.0], size=plant.m) * rng.choice([1.0, 0.7])
        plant.T = T0.copy()
        block = plant._plan_thrusts(_clip(rate, -100.0, 100.0), n)
        T, Ts, clips = T0.copy(), [T0.copy()], []
        for _ in range(n):
            unclipped = T + _clip(rate, -100.0, 100.0) * dt
            T = np.clip(unclipped, T_min, T_max)
            Ts.append(T.copy())
            clips.append(T - unclipped)
        seq = np.broadcast_to(block.T0, (n + 1, plant.m)) if block.seq is None else block.seq
        assert np.array(Ts).tobytes() == np.ascontiguousarray(seq).tobytes(), case
        forces = np.array([np.asarray(F) for F in block.forces])
        assert forces.tobytes() == np.array([plant._axes * Tk[:, None] for Tk in Ts[:-1]]).tobytes(), case
        got = np.zeros((n, plant.m)) if block.clip is None else np.broadcast_to(block.clip, (n, plant.m))
        np.testing.assert_array_equal(got, np.array(clips), err_msg=str(case))
