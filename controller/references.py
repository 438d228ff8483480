"""Analytic, smooth references (CoM trajectory and base attitude) for the flight controller.

The scenarios are those of the paper, Sec. IV: ``hover``, ``chirp`` (Sec. IV B), ``task1``
(Sec. IV C, orientation tracking), ``task2`` and ``task3`` (Sec. IV D, aggressive manoeuvres).
Each one returns, at any time t, the desired CoM position I_p_G and its first three derivatives,
the desired base rotation R_d and the desired angular velocity with its first two derivatives;
the task-based law (paper eqs. 18-20) needs CoM jerk and d²ω_d/dt².

Usage::

    ref = make_reference("task2", I_p_G0=np.array([0.0, 0.0, 5.0]))
    s = ref.sample(3.2)              # RefSample: s.I_p_G, s.I_v_G, ..., s.I_R_d, s.d_omega_d, ...

Attitude convention (one place for all of jetcub's scenarios)
---------------------------------------------------------------
B is the iCub ``root_link``: x_B points BACKWARD, y_B to the robot's right, z_B up (towards the
head). The scenario attitude ``rpy = (roll, pitch, yaw)`` gives the ZYX angles of B measured from
a "flight frame" F, where F is I turned by ATTITUDE_YAW_OFFSET = π about z_I:

    I_R_B = I_R_F · Rz(yaw) Ry(pitch) Rx(roll) = rpy_to_R(roll, pitch, yaw + ATTITUDE_YAW_OFFSET),
    I_R_F = Rz(π)                                       (``controller.frames.attitude_to_R``, ``R_to_attitude``)

i.e. the iCub's own root_link ZYX angles with yaw shifted by 180°. So

  (a) rpy = (0, 0, 0): upright robot facing +x of I (its forward axis -x_B maps to +x_I);
  (b) pitch = -60°: leaning head first towards +x_I (I_R_B z_B has x-component +sin 60°),
      which is the sign of the paper ("pitch of -60 deg" while flying forward);
  (c) yaw = +90°: robot faces +y_I; yaw turns the robot positively about z_I.
  Roll is about the (backward) x_B axis: positive roll raises the robot's right side.
  (A RIGHT factor, rpy_to_R(rpy) Rz(π), also gives (a) and (c) but makes pitch -60° lean the
  head backwards, towards -x_I; hence the left factor.)

The offset is a constant LEFT factor, so it does not change the body angular velocity: with
R_d = I_R_F R(rpy), R_dᵀ Ṙ_d = R(rpy)ᵀ Ṙ(rpy) and the root_link body-frame rate of R_d is the
ordinary ZYX body rate of the angles,

    ω = [ r' - y' sin p,   p' cos r + y' cos p sin r,   -p' sin r + y' cos p cos r ].

A (non-rotating) scenario at pitch -60° therefore flies along +x_I head first, as the paper's.

Time derivatives are analytic: every angle and position is built as a truncated Taylor "jet"
(value and derivatives up to order 3) with exact jet arithmetic (Leibniz rule for products,
Faà di Bruno for sin/cos; controller.jets), and ω is evaluated in jet arithmetic from the angle
jets, which gives ω, ω̇, ω̈ exactly (to rounding). No finite differences anywhere.

Smoothness: all transitions and start-up ramps use the 7th-order smoothstep
s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ (s', s'', s''' vanish at τ = 0 and τ = 1), so positions and
angles are C³ in time: CoM jerk and ω̈_d are continuous (the 4th derivatives are not).

Times: t < 0, NaN or ±inf raise ValueError. For t > duration the formulas simply CONTINUE
smoothly (no clamping, which would create jumps in the derivatives): hover and task2 keep
hovering, task3 keeps flying along +y, task1 keeps spinning and oscillating, chirp keeps sweeping.

``rpy`` in RefSample is the continuous (unwrapped) scenario attitude; task1's yaw grows without
bound. Use ``controller.frames.R_to_attitude`` to read angles (wrapped to (-π, π]) back from a rotation.

Start-up (not specified by the paper, our choice): task1 and chirp ramp in with s(t/2) over the
first 2 s, so at t = 0 the reference is at rest (ω = ω̇ = ω̈ = 0) and a trimmed robot at rest is
consistent with it; task2 and task3 start in steady flight (constant velocity, zero acceleration,
constant attitude) as the paper's description implies.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .frames import attitude_to_R
from .jets import (
    Jet,
    body_rate_jets,
    jcos,
    jsin,
    smoothstep_integral_jet,
    smoothstep_jet,
    smoothstep_values,
)
from .paper import (
    CHIRP_AMPLITUDE,
    CHIRP_F0,
    CHIRP_K,
    FLIGHT_PITCH,
    FLIGHT_SPEED,
    HOVER_HEIGHT,
    MANOEUVRE_DURATION,
    TASK1_AMPLITUDE,
    TASK1_FREQUENCY,
    TASK1_YAW_RATE,
    TASK2_YAW_CHANGE,
    TASK2_YAW_DELAY,
    TASK3_TURN,
)

# ---------------------------------------------------------------------------------------------
# Samples and references
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RefSample:
    """The desired state at time t (arrays are read-only). Frames: I inertial, B = root_link,
    d = desired root_link frame (orientation R_d)."""

    t: float  # [s]
    I_p_G: np.ndarray  # desired CoM position (3,) [m], in I
    I_v_G: np.ndarray  # its velocity (3,) [m/s]
    I_a_G: np.ndarray  # acceleration (3,) [m/s²]
    I_j_G: np.ndarray  # jerk (3,) [m/s³]
    rpy: np.ndarray  # desired scenario attitude (roll, pitch, yaw) (3,) [rad], unwrapped
    I_R_d: np.ndarray  # desired root_link rotation (3, 3) = attitude_to_R(rpy)
    d_omega_d: np.ndarray  # desired angular velocity in the desired body frame, R_dᵀṘ_d = S(ω_d) [rad/s]
    d_omega_d_dot: np.ndarray  # its time derivative [rad/s²]
    d_omega_d_ddot: np.ndarray  # its second time derivative [rad/s³]


def _sample_from_jets(t: float, p: list[Jet], a: list[Jet]) -> RefSample:
    w = body_rate_jets(*a)
    # one read-only block, rows: I_p_G, I_v_G, I_a_G, I_j_G, rpy, ω_d, ω̇_d, ω̈_d
    rows: list[tuple[float, ...]] = list(zip(*[j.d for j in p]))
    rows.append(tuple(j.d[0] for j in a))
    rows += zip(*[j.d for j in w])
    R_d = attitude_to_R(rows[4])
    R_d.flags.writeable = False
    block = np.array(rows)
    block.flags.writeable = False
    return RefSample(
        t=t, I_p_G=block[0], I_v_G=block[1], I_a_G=block[2], I_j_G=block[3], rpy=block[4],
        I_R_d=R_d, d_omega_d=block[5], d_omega_d_dot=block[6], d_omega_d_ddot=block[7],
    )


def _vec3(x, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be a finite 3-vector, got {x!r}")
    return a.copy()


class Reference(ABC):
    """A scenario: ``name``, ``duration`` [s], ``sample(t)``. ``breakpoints`` [s] are the times
    where a transition starts or ends (the reference is C³ there, not C⁴)."""

    name: str = ""
    duration: float = 0.0  # [s]
    breakpoints: tuple[float, ...] = ()  # [s]

    def __init__(self, I_p_G0: ArrayLike, rpy0: ArrayLike):
        self.I_p_G0 = _vec3(I_p_G0, "I_p_G0")  # CoM position at t = 0 [m], in I
        self.rpy0 = _vec3(rpy0, "rpy0")  # scenario attitude at t = 0 [rad]
        self.I_p_G0.flags.writeable = False
        self.rpy0.flags.writeable = False
        # the same values as Python floats, for the jet arithmetic (a numpy scalar meeting a Jet
        # takes numpy's slow deferral path before Jet's reflected operator)
        self._p0, self._rpy0 = tuple(self.I_p_G0.tolist()), tuple(self.rpy0.tolist())

    def __repr__(self) -> str:
        return f"{type(self).__name__}(I_p_G0={self.I_p_G0.tolist()}, rpy0={self.rpy0.tolist()})"

    def sample(self, t: float) -> RefSample:
        """Desired state at time t [s] >= 0 (continues smoothly beyond ``duration``). The sample is
        immutable (read-only arrays) and kept for the last CACHE_SIZE instants: sampling the same t
        again returns the same object."""
        try:
            t = float(t)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name}: time t must be a real number, got {t!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"{self.name}: time t must be finite, got {t!r}")
        if t < 0.0:
            raise ValueError(f"{self.name}: time t must be >= 0 s, got {t!r} s")
        entry = self._cached(t)
        if entry[1] is None:
            entry[1] = _sample_from_jets(t, *entry[0])
        return entry[1]

    def attitude_derivatives(self, t: float) -> np.ndarray:
        """(3, 4): the scenario angles (roll, pitch, yaw) [rad] at time t [s] >= 0 (rows) and their
        first three time derivatives (columns) [rad/s^k], exact (jet arithmetic)."""
        t = float(t)
        if not math.isfinite(t) or t < 0.0:
            raise ValueError(f"{self.name}: time t must be finite and >= 0 s, got {t!r}")
        return np.array([j.d for j in self._cached(t)[0][1]])

    #: how many instants a reference remembers (a pure function of t: a loop samples the same t
    #: several times per control step — sample, attitude_derivatives, a master's own copy)
    CACHE_SIZE = 4

    def _cached(self, t: float) -> list:
        """[the jets of t, the RefSample of t or None], computed once per t (last CACHE_SIZE kept)."""
        cache = self.__dict__.get("_cache")
        if cache is None:
            cache = self.__dict__["_cache"] = {}
        if t == 0.0 and math.copysign(1.0, t) < 0.0:
            return [self._jets(t), None]  # -0.0 would hit 0.0's entry
        entry = cache.get(t)
        if entry is None:
            if len(cache) >= self.CACHE_SIZE:
                del cache[next(iter(cache))]
            entry = cache[t] = [self._jets(t), None]
        return entry

    @abstractmethod
    def _jets(self, t: float) -> tuple[list[Jet], list[Jet]]:
        """Jets (order 3) of the 3 CoM coordinates and of the 3 scenario angles at time t."""

    def _const_p(self) -> list[Jet]:
        return [Jet.const(c) for c in self._p0]


# --- hover -----------------------------------------------------------------------------------


class HoverReference(Reference):
    """Constant CoM I_p_G0 and constant attitude rpy0; 10 s."""

    name, duration = "hover", 10.0

    def _jets(self, t):
        return self._const_p(), [Jet.const(c) for c in self._rpy0]


# --- task 1 (Sec. IV C) ----------------------------------------------------------------------

TASK1_PITCH_PHASE = 0.0  # [rad] our choice: pitch in phase with roll (paper does not say)
RAMP_DURATION = 2.0  # [s] smoothstep start-up ramp of task1 and chirp (our choice)


class Task1Reference(Reference):
    """Sec. IV C: hover at I_p_G0 (5 m in the paper) while yaw spins at 1 rad/s and roll, pitch
    follow 15°, 0.25 Hz sinusoids; 20 s. Start-up ramp (ours), σ(t) = s(t/2):

        yaw   = yaw0   + 1 rad/s · ∫_0^t σ,
        roll  = roll0  + 15° σ(t) sin(2π f t),
        pitch = pitch0 + 15° σ(t) sin(2π f t + TASK1_PITCH_PHASE).
    """

    name, duration, breakpoints = "task1", 20.0, (RAMP_DURATION,)

    def _jets(self, t):
        sig = smoothstep_jet(t, 0.0, RAMP_DURATION)
        ph = 2.0 * math.pi * TASK1_FREQUENCY * Jet.time(t)
        amp = TASK1_AMPLITUDE * sig
        r0, p0, y0 = self._rpy0
        roll = r0 + amp * jsin(ph)
        pitch = p0 + amp * jsin(ph + TASK1_PITCH_PHASE)
        yaw = y0 + TASK1_YAW_RATE * smoothstep_integral_jet(t, 0.0, RAMP_DURATION)
        return self._const_p(), [roll, pitch, yaw]


# --- tasks 2-3 (Sec. IV D) -------------------------------------------------------------------

MANOEUVRE_START = 2.0  # [s] start of the stop (task2) / the turn (task3)


class Task2Reference(Reference):
    """Sec. IV D: fly at 30 km/h along the heading yaw0 (+x_I by default) at pitch -60° (rpy0
    default (0, -60°, 0)); stop over [2, 7] s, v = V (1 − s((t−2)/5)), position the exact
    integral, while pitch blends pitch0 → 0; yaw blends yaw0 → yaw0 + 90° over [9, 14] s; 18 s."""

    name, duration = "task2", 18.0
    breakpoints = (MANOEUVRE_START, MANOEUVRE_START + MANOEUVRE_DURATION,
                   MANOEUVRE_START + MANOEUVRE_DURATION + TASK2_YAW_DELAY,
                   MANOEUVRE_START + 2 * MANOEUVRE_DURATION + TASK2_YAW_DELAY)

    def _jets(self, t):
        t0, T = MANOEUVRE_START, MANOEUVRE_DURATION
        dist = FLIGHT_SPEED * (Jet.time(t) - smoothstep_integral_jet(t, t0, T))  # along-track [m]
        r0, p0, y0 = self._rpy0
        u = (math.cos(y0), math.sin(y0), 0.0)
        p = [c + ui * dist for c, ui in zip(self._p0, u)]
        pitch = p0 - p0 * smoothstep_jet(t, t0, T)
        yaw = y0 + TASK2_YAW_CHANGE * smoothstep_jet(t, t0 + T + TASK2_YAW_DELAY, T)
        return p, [Jet.const(r0), pitch, yaw]


_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)


class Task3Reference(Reference):
    """Sec. IV D: fly at 30 km/h along psi0 = yaw0 (+x_I by default) at pitch -60°; turn over
    [2, 7] s to fly along psi0 + 90° (+y_I) at constant speed: ψ = psi0 + 90° s((t−2)/5),
    v = V [cos ψ, sin ψ, 0], yaw = ψ (head parallel to the flight direction), pitch constant; 12 s.

    Position = exact integral of v: closed form outside the turn; during the turn a 48-point
    Gauss-Legendre quadrature of the entire integrand (error ~ rounding). Its derivatives
    (v, a, j) are analytic jets.
    """

    name, duration = "task3", 12.0
    breakpoints = (MANOEUVRE_START, MANOEUVRE_START + MANOEUVRE_DURATION)

    def _turn_distance(self, t: float) -> np.ndarray:
        """∫_{t0}^{t} [cos ψ, sin ψ] du [s] for t in [t0, t0 + T] (Gauss-Legendre)."""
        t0, T = MANOEUVRE_START, MANOEUVRE_DURATION
        h = 0.5 * (t - t0)
        tau = h * (_GL_X + 1.0) / T  # nodes t0 + h (x + 1) mapped to τ
        psi = self.rpy0[2] + TASK3_TURN * smoothstep_values(tau)
        return h * np.array([_GL_W @ np.cos(psi), _GL_W @ np.sin(psi)])

    def _jets(self, t):
        t0, T = MANOEUVRE_START, MANOEUVRE_DURATION
        r0, p0, y0 = self._rpy0
        psi = y0 + TASK3_TURN * smoothstep_jet(t, t0, T)
        vx, vy = FLIGHT_SPEED * jcos(psi), FLIGHT_SPEED * jsin(psi)
        x0, y0_, z0 = self._p0
        before = FLIGHT_SPEED * min(t, t0) * np.array([math.cos(y0), math.sin(y0)])
        if t <= t0:
            xy = before
        elif t <= t0 + T:
            xy = before + FLIGHT_SPEED * self._turn_distance(t)
        else:
            y1 = y0 + TASK3_TURN
            xy = before + FLIGHT_SPEED * self._turn_distance(t0 + T) \
                + FLIGHT_SPEED * (t - t0 - T) * np.array([math.cos(y1), math.sin(y1)])
        p = [Jet.integral(x0 + xy[0], vx), Jet.integral(y0_ + xy[1], vy), Jet.const(z0)]
        return p, [Jet.const(r0), Jet.const(p0), psi]


# --- chirp (Sec. IV B) -----------------------------------------------------------------------



def chirp_frequency(t: float | np.ndarray) -> float | np.ndarray:
    """Instantaneous chirp frequency f0 + k t [Hz] at time t [s] (works on arrays)."""
    if np.ndim(t):
        return CHIRP_F0 + CHIRP_K * np.asarray(t, dtype=float)
    return CHIRP_F0 + CHIRP_K * float(t)


class ChirpReference(Reference):
    """Sec. IV B: roll, pitch and yaw all follow α = α0 + A_m σ(t) sin(2π(f0 t + k t²/2)),
    A_m = 7.5°, f0 = 0.2 Hz, k = 0.0175 1/s², α0 = rpy0; σ(t) = s(t/2) is our start-up ramp;
    CoM constant; 40 s (0.2 → 0.9 Hz)."""

    name, duration, breakpoints = "chirp", 40.0, (RAMP_DURATION,)

    def _jets(self, t):
        tt = Jet.time(t)
        ph = 2.0 * math.pi * (CHIRP_F0 * tt + 0.5 * CHIRP_K * tt * tt)
        sig = CHIRP_AMPLITUDE * smoothstep_jet(t, 0.0, RAMP_DURATION) * jsin(ph)
        return self._const_p(), [a0 + sig for a0 in self._rpy0]


# ---------------------------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------------------------

REFERENCES: dict[str, type[Reference]] = {
    c.name: c for c in (HoverReference, Task1Reference, Task2Reference, Task3Reference, ChirpReference)
}
DEFAULT_RPY0: dict[str, tuple[float, float, float]] = {
    "hover": (0.0, 0.0, 0.0), "task1": (0.0, 0.0, 0.0), "chirp": (0.0, 0.0, 0.0),
    "task2": (0.0, FLIGHT_PITCH, 0.0), "task3": (0.0, FLIGHT_PITCH, 0.0),
}


#: the CoM start point of every scenario [m], inertial frame: hovering at the paper's height
#: (Sec. IV C: "hovering at 5 m from the ground") above the origin
START_POINT = (0.0, 0.0, HOVER_HEIGHT)


def make_reference(name: str, I_p_G0: ArrayLike | None = None, rpy0: ArrayLike | None = None) -> Reference:
    """The reference ``name`` (one of REFERENCES) starting with the CoM at I_p_G0 [m] (default
    START_POINT) and the scenario attitude rpy0 [rad] (default DEFAULT_RPY0[name]: zeros,
    (0, -60°, 0) for task2/3)."""
    if name not in REFERENCES:
        raise ValueError(f"unknown reference {name!r}; valid names: {', '.join(sorted(REFERENCES))}")
    I_p_G0 = np.array(START_POINT) if I_p_G0 is None else I_p_G0
    return REFERENCES[name](I_p_G0, DEFAULT_RPY0[name] if rpy0 is None else rpy0)
