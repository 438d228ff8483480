"""Hypothesis strategies for the verification properties.

- :func:`uniform_rotations`: Haar-uniform on SO(3) (Shoemake's method from three uniforms);
- :func:`rotations_within`: uniform axis, angle in [0, max_angle] (shrinks towards the identity);
- :func:`spd_inertias`: symmetric positive definite 3x3 inertias [kg m²], generic or near a
  given one (its eigenvalues scaled, its principal axes tilted);
- :func:`gains`: (c0, c1) of (18a) within a range (default the paper's [30, 75]);
- :func:`postures_near_home`: joint positions s [rad] near the model's home posture, strictly
  inside the joint limits;
- :func:`reduced_cases`: a :class:`verification.lemma1.model.ReducedCase` (the L1-REDUCED
  property's input);
- :func:`flight_states`: a robot state near home (posture, attitude, velocities, thrusts) as the
  controller's ``Measurement`` fields, for the rank properties.

The numeric maps from drawn numbers to objects are the ones the seeded numpy checks use
(``verification.lemma1.cases``: ``uniform_rotation_from``, ``unit_vector_from``,
``inertia_near``; ``controller.frames.axis_angle_to_R``), so both explore the same sets.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np
from hypothesis import strategies as st

from controller.frames import axis_angle_to_R
from verification.lemma1.cases import (
    GAIN_RANGE,
    INERTIA_MAX_TILT,
    INERTIA_SCALE_RANGE,
    inertia_near,
    uniform_rotation_from,
    unit_vector_from,
)
from verification.lemma1.checks import REDUCED_MAX_INITIAL
from verification.lemma1.model import REFERENCES, ReducedCase

if TYPE_CHECKING:
    from controller.model import RobotModel


@contextlib.contextmanager
def process_independent_draws() -> Iterator[None]:
    """Make a seeded Hypothesis search draw the same cases in every process.

    Recent Hypothesis releases mix the literal constants of the "local" modules loaded in the process
    (every module outside site-packages and the standard library) into its draws. Which modules are
    loaded depends on what the process ran before (a worker that ran another campaign first) and on
    how jetcub is installed (editable or not), so one seed would give different cases on different
    executors. Inside this context the local pool is empty: the draws depend on the seed and on
    Hypothesis's own constants only. (Hypothesis offers no setting for this; the private hook is
    checked for and left alone when a future release removes it.)"""
    try:
        from hypothesis.internal.conjecture import providers
    except ImportError:  # pragma: no cover - another Hypothesis layout
        yield
        return
    original = getattr(providers, "_get_local_constants", None)
    cache = getattr(getattr(providers, "CONSTANTS_CACHE", None), "cache", None)
    if original is None or cache is None or not hasattr(providers, "Constants"):
        yield
        return
    empty = providers.Constants()
    cache.clear()  # the cache holds the allowed local constants per choice type
    providers._get_local_constants = lambda: empty
    try:
        yield
    finally:
        providers._get_local_constants = original
        cache.clear()


_unit = st.floats(0.0, 1.0, allow_nan=False)


def unit_vectors() -> st.SearchStrategy[np.ndarray]:
    """Uniform on S² (z uniform in [−1, 1], azimuth uniform)."""
    return st.builds(unit_vector_from, _unit, _unit)


def uniform_rotations() -> st.SearchStrategy[np.ndarray]:
    """Rotation matrices, Haar-uniform on SO(3)."""
    return st.builds(uniform_rotation_from, _unit, _unit, _unit)


def rotations_within(max_angle: float) -> st.SearchStrategy[np.ndarray]:
    """Rotations exp(θ S(a)) with a uniform axis a and θ in [0, max_angle] [rad] (max_angle ≤ π)."""
    if not 0.0 <= max_angle <= math.pi:
        raise ValueError(f"rotations_within: max_angle = {max_angle!r}; expected a value in [0, pi] rad")
    return st.builds(axis_angle_to_R, unit_vectors(), st.floats(0.0, max_angle, allow_nan=False))


def spd_inertias(near: np.ndarray | None = None, scale_range: tuple[float, float] = INERTIA_SCALE_RANGE,
                 max_tilt: float = INERTIA_MAX_TILT,
                 eig_range: tuple[float, float] = (0.1, 10.0)) -> st.SearchStrategy[np.ndarray]:
    """SPD 3x3 matrices [kg m²]. ``near`` given: its eigenvalues times factors in ``scale_range``,
    its principal axes turned by up to ``max_tilt`` [rad] (the numpy checks' "near the robot's").
    Otherwise: eigenvalues in ``eig_range`` in a Haar-uniform basis."""
    if near is not None:
        ref = np.asarray(near, dtype=float)
        scales = st.tuples(*[st.floats(*scale_range, allow_nan=False)] * 3).map(np.array)
        tilts = st.builds(lambda a, t: a * t, unit_vectors(), st.floats(0.0, max_tilt, allow_nan=False))
        return st.builds(lambda s, t: inertia_near(ref, s, t), scales, tilts)

    def build(lams: np.ndarray, R: np.ndarray) -> np.ndarray:
        M = R @ np.diag(lams) @ R.T
        return 0.5 * (M + M.T)

    lams = st.tuples(*[st.floats(*eig_range, allow_nan=False)] * 3).map(np.array)
    return st.builds(build, lams, uniform_rotations())


def gains(low: float = GAIN_RANGE[0], high: float = GAIN_RANGE[1]) -> st.SearchStrategy[tuple[float, float]]:
    """(c0, c1) with both in [low, high]."""
    g = st.floats(low, high, allow_nan=False)
    return st.tuples(g, g)


def postures_near_home(model: RobotModel, max_offset: float = 0.3,
                       margin: float = 0.02) -> st.SearchStrategy[np.ndarray]:
    """s = home + δ, |δ_i| ≤ max_offset [rad], clipped into [s_lower + margin, s_upper − margin]."""
    lo, hi, home = model.s_lower + margin, model.s_upper - margin, model.home
    if np.any(home < lo) or np.any(home > hi):
        raise ValueError("postures_near_home: the home posture is not inside the joint limits minus the margin")
    offs = st.lists(st.floats(-max_offset, max_offset, allow_nan=False), min_size=model.n, max_size=model.n)
    return offs.map(lambda d: np.clip(home + np.array(d), lo, hi))


def reduced_cases(G_B_I_ref: np.ndarray, max_angle: float = REDUCED_MAX_INITIAL, references: Sequence[str] = REFERENCES,
                  omega_max: float = 0.5, hdot_max: float = 1.0) -> st.SearchStrategy[ReducedCase]:
    """ReducedCase: I_0 near ``G_B_I_ref``, gains in [30, 75], initial error up to ``max_angle``,
    |ω̃(0)| ≤ omega_max [rad/s], |h̃̇(0)| ≤ hdot_max [N m], a reference among ``references`` (R_d0
    Haar-uniform for ``constant``)."""

    @st.composite
    def build(draw: st.DrawFn) -> ReducedCase:
        ref = draw(st.sampled_from(tuple(references)))
        c0, c1 = draw(gains())
        return ReducedCase(
            G_B_I0=draw(spd_inertias(near=G_B_I_ref)), c0=c0, c1=c1, E0=draw(rotations_within(max_angle)),
            omega_tilde0=draw(unit_vectors()) * draw(st.floats(0.0, omega_max)),
            h_tilde_dot0=draw(unit_vectors()) * draw(st.floats(0.0, hdot_max)),
            reference=ref, R_d0=draw(uniform_rotations()) if ref == "constant" else np.eye(3))

    return build()


def flight_states(model: RobotModel, max_tilt: float = math.radians(30.0), max_offset: float = 0.3,
                  omega_max: float = 1.0, ds_max: float = 0.5,
                  thrust_range: tuple[float, float] = (0.3, 0.9)) -> st.SearchStrategy[dict[str, np.ndarray]]:
    """A dict of ``controller.signals.Measurement`` fields near home: posture (postures_near_home),
    base attitude within ``max_tilt`` of level (random yaw included), I_omega_B up to omega_max
    [rad/s], ds up to ds_max [rad/s], I_v_B up to 2 m/s, thrusts T_k in thrust_range·T_max [N]."""
    T_max = np.array([j.T_max for j in model.jets])

    @st.composite
    def build(draw: st.DrawFn) -> dict[str, np.ndarray]:
        yaw = draw(st.floats(-math.pi, math.pi))
        R = axis_angle_to_R(np.array([0.0, 0.0, 1.0]), yaw) @ draw(rotations_within(max_tilt))
        ds = np.array(draw(st.lists(st.floats(-ds_max, ds_max), min_size=model.n, max_size=model.n)))
        frac = np.array(draw(st.lists(st.floats(*thrust_range), min_size=model.m, max_size=model.m)))
        return dict(I_p_B=np.array([0.0, 0.0, 5.0]), I_R_B=R,
                    I_v_B=draw(unit_vectors()) * draw(st.floats(0.0, 2.0)),
                    I_omega_B=draw(unit_vectors()) * draw(st.floats(0.0, omega_max)),
                    s=draw(postures_near_home(model, max_offset)), ds=ds, T=frac * T_max)

    return build()
