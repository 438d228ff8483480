"""Lemma 1 on its own: the reduced attitude loop (17)+(18), integrated accurately, and its checks.

The reduced system of Lemma 1 (paper Sec. III, eqs. 17–18; restated in EQUATIONS.md) has the
state (I_R_B, ^{G[B]}h_ω, ^{G[B]}ḣ_ω) and, with (15) holding, ^Bω_B = I_0⁻¹ ^{G[B]}h_ω:

    (17a) İ_R_B = I_R_B S(^Bω_B),   (17b) ^{G[B]}ḣ_ω = I_0 ^Bω̇_B,   (17c) ^{G[B]}ḧ_ω = ḧ*,

with ḧ* the law (18a). Everything Lemma 1 is about (h̃, h̃̇, skv, skv̇, ḧ*, V, V̇) is computed by the
SHIPPED pure functions of ``controller.laws`` (``attitude_error``, ``lemma1_law``, ``lyapunov``):
this module integrates them, it does not re-implement them.

Integration (scipy ``solve_ivp``, DOP853, rtol = atol = 1e-12 by default). The rotation is carried
as a unit quaternion q (x, y, z, w) with q̇ = ½ q ⊗ (^Bω_B, 0). For a pure-vector ω the product
q ⊗ (ω, 0) is orthogonal to q, so |q| is a first integral of the exact flow: the integrator only
drifts it by its local error (measured and reported: ``quat_norm_drift``). The RHS and every
output read I_R_B = R(q/|q|), which is a rotation matrix to rounding whatever |q| is — the loop
never leaves SO(3), and no re-orthonormalisation step (which would perturb the dense output) is
needed. Ṙ = R S(ω) for this q̇ is tested (tests/verification/test_reduced_loop.py).

The reference R_d(t) is either constant or Task 1's (``controller.references.make_reference
("task1", ...)``: ω_d, ω̇_d, ω̈_d analytic). Task 1 is C³ in time with a breakpoint at the end of
its start-up ramp; the ODE is integrated piecewise between breakpoints so that no step
straddles one.

Checks (``check_l1_reduced``, ``check_l1_local``, ``check_eq18a_inertia``) take an injected
``numpy.random.Generator`` (every random number comes from it, so a seed reproduces a run bit for
bit) and ``quick`` (few cases, short horizons). Each returns a :class:`CheckResult` =
(measured: JSON-able dict, violations: list of :class:`Violation` (time, value, bound, ...)).

Units: SI; ^{G[B]}h_ω [kg m²/s], ḣ [N m], ḧ [N m/s], ω [rad/s]; V as in ``controller.laws``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from controller.frames import R_to_quat_xyzw, quat_xyzw_to_R, rotation_error_angle, skew
from controller.laws import AttitudeError, Lyapunov, attitude_error, lemma1_law, lyapunov
from controller.references import make_reference

# ---------------------------------------------------------------------------------------------
# Thresholds of the requirements (issue 5); the checks compare against these, never looser.
# ---------------------------------------------------------------------------------------------

#: L1-REDUCED: V̇ ≤ VDOT_TOL · max(1, V) at every sample
VDOT_TOL = 1e-9
#: L1-REDUCED: |V̇(22) − V̇(23)| ≤ EQ22_23_RTOL · |V̇(23)| (see ``check_l1_reduced`` for the floor)
EQ22_23_RTOL = 1e-9
#: L1-REDUCED: |V̇(22) − dV/dt (numerical)| ≤ DVDT_RTOL · |V̇(22)|
DVDT_RTOL = 1e-3
#: L1-LOCAL: rotation error below this [rad] (within a time from the linear analysis, see
#: check_l1_local) ...
LOCAL_ANGLE_TOL = math.radians(1.0)
#: ... for initial errors up to this [rad]
LOCAL_MAX_INITIAL = math.radians(60.0)
#: L1-REDUCED: initial attitude errors up to this [rad]
REDUCED_MAX_INITIAL = math.radians(120.0)
#: gains c0, c1 of (18a) are drawn in this range (issue 5, paper Sec. IV B)
GAIN_RANGE = (30.0, 75.0)

#: default integration tolerances (DOP853). L1-REDUCED uses these: its dV/dt comparison is the
#: only part that depends on the integration accuracy (measured relative error ~1e-8 at 1e-10,
#: ~5e-10 at 1e-12, against a 1e-3 bound); L1-LOCAL and EQ18A use LOCAL_TOL (a 1° criterion:
#: the final angle changes by < 1e-10° between 1e-8 and 1e-9, tested).
RTOL, ATOL = 1e-10, 1e-10
LOCAL_TOL = 1e-8
#: step of the 5-point central difference of V(t) along the dense output [s]
FD_STEP = 2e-4

REFERENCES = ("task1", "constant")


# ---------------------------------------------------------------------------------------------
# Quaternion kinematics (x, y, z, w)
# ---------------------------------------------------------------------------------------------


def quat_rate(q: np.ndarray, B_omega: np.ndarray) -> np.ndarray:
    """q̇ = ½ q ⊗ (^Bω, 0) for q = (x, y, z, w): the body-frame kinematics Ṙ = R S(^Bω) (17a)."""
    x, y, z, w = q
    a, b, c = B_omega
    # ½ (w ω + v × ω, −v·ω), written out (np.cross costs more than the rest of the RHS)
    return 0.5 * np.array([w * a + y * c - z * b, w * b + z * a - x * c, w * c + x * b - y * a,
                           -(x * a + y * b + z * c)])


# ---------------------------------------------------------------------------------------------
# Desired attitudes
# ---------------------------------------------------------------------------------------------


class Desired(NamedTuple):
    """R_d and ω_d, ω̇_d, ω̈_d in the desired body frame (Ṙ_d = R_d S(ω_d)) [rad/s, rad/s², rad/s³]."""

    I_R_d: np.ndarray
    d_omega_d: np.ndarray
    d_omega_d_dot: np.ndarray
    d_omega_d_ddot: np.ndarray


class ConstantAttitude:
    """R_d(t) = I_R_d, ω_d = 0."""

    breakpoints: tuple[float, ...] = ()

    def __init__(self, I_R_d: np.ndarray):
        self.I_R_d = np.array(I_R_d, dtype=float)
        self._z = np.zeros(3)

    def __call__(self, t: float) -> Desired:
        return Desired(self.I_R_d, self._z, self._z, self._z)


class Task1Attitude:
    """R_d(t) of Task 1 (paper Sec. IV C: yaw spin 1 rad/s, roll and pitch 15° at 0.25 Hz), from
    ``controller.references`` (its ω_d, ω̇_d, ω̈_d are analytic). Breakpoints as the reference's."""

    def __init__(self, rpy0=(0.0, 0.0, 0.0)):
        self._ref = make_reference("task1", None, np.asarray(rpy0, dtype=float))
        self.breakpoints = tuple(self._ref.breakpoints)

    def __call__(self, t: float) -> Desired:
        s = self._ref.sample(t)
        return Desired(s.I_R_d, s.d_omega_d, s.d_omega_d_dot, s.d_omega_d_ddot)


# ---------------------------------------------------------------------------------------------
# ^{G[B]}I(t) for the paper's printed c1 term of (18a)
# ---------------------------------------------------------------------------------------------


class InertiaDrift:
    """A smooth drift of ^{G[B]}I away from I_0 (the closed loop's posture changes move it):

        ^{G[B]}I(t) = L exp(ε(t) D̂) Lᵀ,  L Lᵀ = I_0,  ε(t) = ε_max (1 − cos(2π t / period)) / 2,

    D̂ symmetric with spectral norm 1 (a direction), ε_max ≥ 0 chosen (bisection) so that
    max_t |^{G[B]}I − I_0|_F / |I_0|_F = ``ratio``. SPD for every t and every ratio (a congruence
    of an SPD exponential)."""

    def __init__(self, G_B_I0: np.ndarray, D_hat: np.ndarray, ratio: float, period: float):
        self.G_B_I0 = np.array(G_B_I0, dtype=float)
        D = 0.5 * (np.asarray(D_hat, dtype=float) + np.asarray(D_hat, dtype=float).T)
        self.d, self.Q = np.linalg.eigh(D / np.linalg.norm(D, 2))
        self.L = np.linalg.cholesky(self.G_B_I0)
        self.ratio, self.period = float(ratio), float(period)
        if not (math.isfinite(self.ratio) and self.ratio >= 0 and self.period > 0):
            raise ValueError(f"InertiaDrift: ratio = {ratio!r}, period = {period!r}; expected ratio >= 0, period > 0")
        n0 = np.linalg.norm(self.G_B_I0)
        lo, hi = 0.0, 1.0
        while self._drift(hi) < self.ratio * n0:
            hi *= 2.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self._drift(mid) < self.ratio * n0 else (lo, mid)
        self.eps_max = 0.5 * (lo + hi)
        self.breakpoints: tuple[float, ...] = ()

    def at_eps(self, eps: float) -> np.ndarray:
        M = self.L @ (self.Q * np.exp(eps * self.d)) @ self.Q.T @ self.L.T
        return 0.5 * (M + M.T)

    def _drift(self, eps: float) -> float:
        return float(np.linalg.norm(self.at_eps(eps) - self.G_B_I0))

    def __call__(self, t: float) -> np.ndarray:
        return self.at_eps(self.eps_max * 0.5 * (1.0 - math.cos(2.0 * math.pi * t / self.period)))


class InertiaPath:
    """^{G[B]}I(t) interpolated (cubic spline per entry) through samples, e.g. the robot's locked
    inertia along a closed-loop run (:func:`inertia_path_from_trace`). Held constant past the end."""

    def __init__(self, t: np.ndarray, G_B_I: np.ndarray):
        self.t = np.asarray(t, dtype=float)
        self.G_B_I = np.asarray(G_B_I, dtype=float)
        self._spline = CubicSpline(self.t, self.G_B_I.reshape(len(self.t), 9), axis=0)
        self.breakpoints: tuple[float, ...] = ()

    def __call__(self, t: float) -> np.ndarray:
        t = min(max(t, self.t[0]), self.t[-1])
        M = self._spline(t).reshape(3, 3)
        return 0.5 * (M + M.T)


def inertia_path_from_trace(trace, model) -> InertiaPath:
    """^{G[B]}I(s(t)) along a closed-loop Trace (rows ``t``, ``s``): it depends on s only (eq. 14),
    so it is evaluated with I_R_B = 1 by the controller's RobotModel."""
    t = np.asarray(trace["t"], dtype=float)
    s = np.asarray(trace["s"], dtype=float)
    Is = np.array([model.evaluate(np.zeros(3), np.eye(3), sk).G_B_Ilock for sk in s])
    return InertiaPath(t, Is)


# ---------------------------------------------------------------------------------------------
# A case and its simulation
# ---------------------------------------------------------------------------------------------


def _arr(x, shape) -> np.ndarray:
    a = np.array(x, dtype=float)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"expected a finite array of shape {shape}, got {x!r}")
    return a


@dataclass(frozen=True, eq=False)
class ReducedCase:
    """One run of the reduced loop.

    G_B_I0:        ^{G[B]}I_0 (3, 3) SPD [kg m²].
    c0, c1:        gains of (18a) [1/s, ...], > 0.
    E0:            initial attitude error R_d(0)ᵀ I_R_B(0) (rotation matrix).
    omega_tilde0:  ^Bω_B(0) − ω_d(0) [rad/s]; h(0) = I_0 (ω_d(0) + omega_tilde0) (eq. 15).
    h_tilde_dot0:  h̃̇(0) [N m]; ḣ(0) = I_0 ω̇_d(0) + h_tilde_dot0.
    reference:     ``task1`` (Task 1's R_d(t)) or ``constant`` (R_d = R_d0).
    R_d0:          R_d for ``constant`` (default 1); ignored for ``task1``.
    drift_ratio, drift_D, drift_period: if drift_ratio > 0, the c1 term of (18a) uses
                   ^{G[B]}I(t)⁻¹ of an :class:`InertiaDrift` (the paper's print); 0: I_0⁻¹ (the proof).
    """

    G_B_I0: np.ndarray
    c0: float
    c1: float
    E0: np.ndarray = field(default_factory=lambda: np.eye(3))
    omega_tilde0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    h_tilde_dot0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    reference: str = "task1"
    R_d0: np.ndarray = field(default_factory=lambda: np.eye(3))
    drift_ratio: float = 0.0
    drift_D: np.ndarray = field(default_factory=lambda: np.eye(3))
    drift_period: float = 8.0

    def __post_init__(self):
        I0 = _arr(self.G_B_I0, (3, 3))
        if np.abs(I0 - I0.T).max() > 1e-12 * np.abs(I0).max() or np.linalg.eigvalsh(I0).min() <= 0:
            raise ValueError("ReducedCase: field 'G_B_I0' must be symmetric positive definite")
        object.__setattr__(self, "G_B_I0", 0.5 * (I0 + I0.T))
        for name in ("c0", "c1"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"ReducedCase: field '{name}' = {v!r}; expected a finite number > 0")
            object.__setattr__(self, name, float(v))
        for name in ("E0", "R_d0"):
            R = _arr(getattr(self, name), (3, 3))
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) <= 0:
                raise ValueError(f"ReducedCase: field '{name}' must be a rotation matrix")
            object.__setattr__(self, name, R)
        for name in ("omega_tilde0", "h_tilde_dot0"):
            object.__setattr__(self, name, _arr(getattr(self, name), (3,)))
        object.__setattr__(self, "drift_D", _arr(self.drift_D, (3, 3)))
        if self.reference not in REFERENCES:
            raise ValueError(f"ReducedCase: field 'reference' = {self.reference!r}; expected one of {REFERENCES}")
        if not (math.isfinite(self.drift_ratio) and self.drift_ratio >= 0):
            raise ValueError(f"ReducedCase: field 'drift_ratio' = {self.drift_ratio!r}; expected >= 0")

    @property
    def initial_error_angle(self) -> float:
        """Geodesic angle of E0 [rad]."""
        return rotation_error_angle(np.eye(3), self.E0)

    def to_dict(self) -> dict:
        """JSON-able; floats survive a JSON round trip exactly (repr), see :meth:`from_dict`."""
        d = {}
        for k in ("G_B_I0", "c0", "c1", "E0", "omega_tilde0", "h_tilde_dot0", "reference", "R_d0",
                  "drift_ratio", "drift_D", "drift_period"):
            v = getattr(self, k)
            d[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ReducedCase":
        return cls(**{k: (np.array(v) if isinstance(v, list) else v) for k, v in d.items()})


@dataclass
class ReducedRun:
    """Samples of a simulated case (rows at times ``t``) and the dense solution.

    t [s]; rot_error [rad] (geodesic angle of R_dᵀR); V, V1, V2, V3, Vdot (22 along the flow),
    Vdot_closed (23) (``controller.laws.lyapunov``); quat_norm_drift = max ||q| − 1|;
    nfev: RHS evaluations; status: solve_ivp status per segment (0 = success)."""

    case: ReducedCase
    t: np.ndarray
    rot_error: np.ndarray
    V: np.ndarray
    V1: np.ndarray
    V2: np.ndarray
    V3: np.ndarray
    Vdot: np.ndarray
    Vdot_closed: np.ndarray
    Vdot_terms: np.ndarray  # sum of |terms| of (22), the scale of its rounding error
    quat_norm_drift: float
    nfev: int
    segments: list = field(repr=False, default_factory=list)
    loop: "ReducedLoop" = field(repr=False, default=None)

    def state_at(self, t: float) -> np.ndarray:
        """Dense-output state y(t) of the segment containing t."""
        for t0, t1, sol in self.segments:
            if t0 <= t <= t1:
                return sol(t)
        raise ValueError(f"t = {t} outside the integrated interval")

    def segment_of(self, t: float) -> tuple[float, float]:
        for t0, t1, _ in self.segments:
            if t0 <= t <= t1:
                return t0, t1
        raise ValueError(f"t = {t} outside the integrated interval")


class ReducedLoop:
    """The closed reduced loop (17)+(18) of one case: y = (q (4), ^{G[B]}h_ω (3), ^{G[B]}ḣ_ω (3))."""

    def __init__(self, case: ReducedCase, inertia=None):
        """``inertia``: a callable t -> ^{G[B]}I(t) for the c1 term of (18a) (overrides the case's
        InertiaDrift), e.g. an :class:`InertiaPath`."""
        self.case = case
        self.I0 = case.G_B_I0
        self.I0_inv = np.linalg.inv(self.I0)
        if case.reference == "task1":
            self.desired = Task1Attitude()
        else:
            self.desired = ConstantAttitude(case.R_d0)
        self.inertia = (InertiaDrift(self.I0, case.drift_D, case.drift_ratio, case.drift_period)
                        if case.drift_ratio > 0 else None) if inertia is None else inertia

    def initial_state(self) -> np.ndarray:
        d = self.desired(0.0)
        c = self.case
        R0 = d.I_R_d @ c.E0
        h0 = self.I0 @ (d.d_omega_d + c.omega_tilde0)
        hd0 = self.I0 @ d.d_omega_d_dot + c.h_tilde_dot0
        return np.concatenate([R_to_quat_xyzw(R0), h0, hd0])

    def evaluate(self, t: float, y: np.ndarray) -> tuple[np.ndarray, AttitudeError, Desired, np.ndarray, np.ndarray]:
        """(ẏ, the laws' AttitudeError, Desired, ^Bω_B, ḧ*) at (t, y)."""
        q, h, hd = y[:4], y[4:7], y[7:10]
        R = quat_xyzw_to_R(q)  # normalises q: R ∈ SO(3) to rounding
        # (15) holds in the reduced system: ^Bω_B = I_0⁻¹ ^{G[B]}h_ω
        omega = self.I0_inv @ h
        d = self.desired(t)
        err = attitude_error(R, d.I_R_d, omega, d.d_omega_d, d.d_omega_d_dot, h, hd, self.I0)
        P1 = None if self.inertia is None else np.linalg.inv(self.inertia(t))
        # (18a), the shipped law
        hdd = lemma1_law(err, self.I0, self.case.c0, self.case.c1, d.d_omega_d_ddot, P1)
        # (17a) with the quaternion (|q| is a first integral), (17b) ḣ = state, (17c) ḧ = ḧ*
        ydot = np.empty(10)
        ydot[:4], ydot[4:7], ydot[7:] = quat_rate(q, omega), hd, hdd
        return ydot, err, d, omega, hdd

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        return self.evaluate(t, y)[0]

    def lyapunov_at(self, t: float, y: np.ndarray) -> tuple[Lyapunov, float, AttitudeError]:
        """Lemma 1's V, V̇ (22) along the flow, V̇ (23) (``controller.laws.lyapunov``) at (t, y),
        and the sum of the absolute values of the three terms of (22) (its rounding scale)."""
        _, err, d, omega, hdd = self.evaluate(t, y)
        omega_tilde = omega - d.d_omega_d
        h_tilde_ddot = hdd - self.I0 @ d.d_omega_d_ddot  # (17c): h̃̈ = ḧ* − I_0 ω̈_d
        ly = lyapunov(err, self.I0, self.case.c0, self.case.c1, omega_tilde, h_tilde_ddot)
        c01 = self.case.c0 + self.case.c1
        a_b = err.h_tilde_dot + err.skv + err.h_tilde
        scale = (abs(c01 * float(omega_tilde @ err.skv)) + abs(c01 * float(err.h_tilde @ self.I0_inv @ err.h_tilde_dot))
                 + abs(float(a_b @ (h_tilde_ddot + err.h_tilde_dot + err.skv_dot))))
        return ly, scale, err

    def V_at(self, t: float, y: np.ndarray) -> float:
        """V (21) only."""
        q, h, hd = y[:4], y[4:7], y[7:10]
        R = quat_xyzw_to_R(q)
        d = self.desired(t)
        omega = self.I0_inv @ h
        err = attitude_error(R, d.I_R_d, omega, d.d_omega_d, d.d_omega_d_dot, h, hd, self.I0)
        z = np.zeros(3)
        return lyapunov(err, self.I0, self.case.c0, self.case.c1, z, z).V


def simulate(case: ReducedCase, t_final: float, sample_dt: float = 0.01, rtol: float = RTOL,
             atol: float = ATOL, inertia=None) -> ReducedRun:
    """Integrate the reduced loop over [0, t_final] (DOP853, piecewise between the reference's
    breakpoints) and sample every ``sample_dt`` seconds (plus t_final). ``inertia``: see ReducedLoop."""
    if not (t_final > 0 and sample_dt > 0):
        raise ValueError(f"simulate: t_final = {t_final!r}, sample_dt = {sample_dt!r}; expected > 0")
    loop = ReducedLoop(case, inertia)
    cuts = [0.0] + [b for b in loop.desired.breakpoints if 0.0 < b < t_final] + [float(t_final)]
    y = loop.initial_state()
    segments, nfev, drift = [], 0, 0.0
    for t0, t1 in zip(cuts[:-1], cuts[1:]):
        sol = solve_ivp(loop.rhs, (t0, t1), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True)
        if sol.status != 0:
            raise RuntimeError(f"simulate: solve_ivp failed on [{t0}, {t1}]: {sol.message}")
        nfev += sol.nfev
        drift = max(drift, float(np.abs(np.linalg.norm(sol.y[:4], axis=0) - 1.0).max()))
        segments.append((t0, t1, sol.sol))
        y = sol.y[:, -1]
    n = int(math.floor(t_final / sample_dt + 1e-9))
    ts = np.unique(np.append(np.arange(n + 1) * sample_dt, float(t_final)))
    run = ReducedRun(case=case, t=ts, rot_error=np.empty(ts.size), V=np.empty(ts.size), V1=np.empty(ts.size),
                     V2=np.empty(ts.size), V3=np.empty(ts.size), Vdot=np.empty(ts.size),
                     Vdot_closed=np.empty(ts.size), Vdot_terms=np.empty(ts.size), quat_norm_drift=drift,
                     nfev=nfev, segments=segments, loop=loop)
    for i, t in enumerate(ts):
        yi = run.state_at(float(t))
        ly, scale, err = loop.lyapunov_at(float(t), yi)
        run.rot_error[i] = rotation_error_angle(np.eye(3), err.E)
        run.V[i], run.V1[i], run.V2[i], run.V3[i] = ly.V, ly.V1, ly.V2, ly.V3
        run.Vdot[i], run.Vdot_closed[i], run.Vdot_terms[i] = ly.Vdot, ly.Vdot_closed, scale
    return run


def numerical_dVdt(run: ReducedRun, h: float = FD_STEP) -> tuple[np.ndarray, np.ndarray]:
    """dV/dt at the sample times by the 5-point central difference of V along the dense output,
    (V(t−2h) − 8V(t−h) + 8V(t+h) − V(t+2h)) / 12h, all stencil points inside the segment of t
    (no step across a breakpoint). Returns (mask of samples where it was computed, dV/dt)."""
    out = np.full(run.t.size, np.nan)
    ok = np.zeros(run.t.size, dtype=bool)
    for i, t in enumerate(run.t):
        t0, t1 = run.segment_of(float(t))
        if t - 2 * h < t0 or t + 2 * h > t1:
            continue
        Vs = [run.loop.V_at(t + k * h, run.state_at(t + k * h)) for k in (-2, -1, 1, 2)]
        out[i] = (Vs[0] - 8.0 * Vs[1] + 8.0 * Vs[2] - Vs[3]) / (12.0 * h)
        ok[i] = True
    return ok, out


# ---------------------------------------------------------------------------------------------
# Random cases (numpy; verification/search/strategies.py draws the same parameters with hypothesis)
# ---------------------------------------------------------------------------------------------


def axis_angle_to_R(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: exp(angle S(axis/|axis|))."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = skew(a)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def unit_vector_from(u: float, v: float) -> np.ndarray:
    """Uniform point on S² from two numbers in [0, 1] (z = 2u − 1, azimuth 2πv)."""
    z = 2.0 * u - 1.0
    r = math.sqrt(max(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * v
    return np.array([r * math.cos(phi), r * math.sin(phi), z])


def uniform_rotation_from(u1: float, u2: float, u3: float) -> np.ndarray:
    """Haar-uniform rotation from three numbers in [0, 1] (Shoemake's quaternion method)."""
    a, b = math.sqrt(1.0 - u1), math.sqrt(u1)
    q = np.array([a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2),
                  b * math.sin(2 * math.pi * u3), b * math.cos(2 * math.pi * u3)])
    return quat_xyzw_to_R(q)


def inertia_near(G_B_I_ref: np.ndarray, scales: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """SPD inertia near a reference one: the reference's eigenvalues times ``scales`` (> 0), its
    principal axes turned by the rotation vector ``tilt`` [rad]: Q' diag(λ·scales) Q'ᵀ."""
    lam, Q = np.linalg.eigh(np.asarray(G_B_I_ref, dtype=float))
    tilt = np.asarray(tilt, dtype=float)
    ang = float(np.linalg.norm(tilt))
    Rt = np.eye(3) if ang == 0.0 else axis_angle_to_R(tilt, ang)
    Qn = Rt @ Q
    M = Qn @ np.diag(lam * np.asarray(scales, dtype=float)) @ Qn.T
    return 0.5 * (M + M.T)


#: "near the robot's": eigenvalues scaled within these factors, principal axes tilted up to 15°
INERTIA_SCALE_RANGE = (0.7, 1.4)
INERTIA_MAX_TILT = math.radians(15.0)


def random_rotation_within(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """Rotation with a uniform axis and an angle uniform in [0, max_angle] [rad]."""
    return axis_angle_to_R(unit_vector_from(rng.uniform(), rng.uniform()), rng.uniform(0.0, max_angle))


def random_inertia_near(rng: np.random.Generator, G_B_I_ref: np.ndarray) -> np.ndarray:
    scales = rng.uniform(*INERTIA_SCALE_RANGE, 3)
    tilt = unit_vector_from(rng.uniform(), rng.uniform()) * rng.uniform(0.0, INERTIA_MAX_TILT)
    return inertia_near(G_B_I_ref, scales, tilt)


def random_symmetric_unit(rng: np.random.Generator) -> np.ndarray:
    """A random symmetric 3x3 matrix with spectral norm 1 (direction of an inertia drift)."""
    A = rng.standard_normal((3, 3))
    S = 0.5 * (A + A.T)
    return S / np.linalg.norm(S, 2)


def random_case(rng: np.random.Generator, G_B_I_ref: np.ndarray, max_angle: float, reference: str,
                omega_max: float = 0.5, hdot_max: float = 1.0, angle: float | None = None) -> ReducedCase:
    """A case with I_0 near ``G_B_I_ref``, c0, c1 uniform in GAIN_RANGE, an initial attitude error
    with a uniform axis and an angle uniform in [0, max_angle] (or exactly ``angle``), |ω̃(0)| ≤
    omega_max [rad/s], |h̃̇(0)| ≤ hdot_max [N m] (uniform directions), R_d0 uniform (``constant``)."""
    I0 = random_inertia_near(rng, G_B_I_ref)
    c0, c1 = (float(x) for x in rng.uniform(*GAIN_RANGE, 2))
    ang = float(rng.uniform(0.0, max_angle)) if angle is None else float(angle)
    E0 = axis_angle_to_R(unit_vector_from(rng.uniform(), rng.uniform()), ang)
    w0 = unit_vector_from(rng.uniform(), rng.uniform()) * rng.uniform(0.0, omega_max)
    hd0 = unit_vector_from(rng.uniform(), rng.uniform()) * rng.uniform(0.0, hdot_max)
    R_d0 = uniform_rotation_from(*rng.uniform(size=3)) if reference == "constant" else np.eye(3)
    return ReducedCase(G_B_I0=I0, c0=c0, c1=c1, E0=E0, omega_tilde0=w0, h_tilde_dot0=hd0,
                       reference=reference, R_d0=R_d0)


def robot_inertia(urdf=None) -> np.ndarray:
    """^{G[B]}I of the robot at its home posture [kg m²] (``Kinematics.G_B_Ilock``, I_R_B = 1)."""
    from controller.model import RobotModel
    from verification.robot.description import urdf_path

    model = RobotModel(urdf_path() if urdf is None else urdf)
    return model.evaluate(np.zeros(3), np.eye(3), model.home).G_B_Ilock


# ---------------------------------------------------------------------------------------------
# Check results
# ---------------------------------------------------------------------------------------------


class Violation(NamedTuple):
    """One sample where a bound is broken: (time [s], value, bound, case index, quantity)."""

    time: float
    value: float
    bound: float
    case: int = -1
    quantity: str = ""

    def to_dict(self) -> dict:
        return dict(time=float(self.time), value=float(self.value), bound=float(self.bound), case=int(self.case),
                    quantity=self.quantity)


class CheckResult(NamedTuple):
    """(measured: JSON-able dict, violations: list of Violation); ``passed`` = no violation."""

    measured: dict
    violations: list

    @property
    def passed(self) -> bool:
        return not self.violations

    def to_dict(self, max_violations: int = 50) -> dict:
        return dict(measured=self.measured, n_violations=len(self.violations),
                    violations=[v.to_dict() for v in self.violations[:max_violations]])


def _json_float(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


# ---------------------------------------------------------------------------------------------
# Per-run measures (shared by the checks, the property tests and the explorer)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class L1Margins:
    """Lemma 1 measures of one run (all maxima over the samples).

    vdot_ratio: max V̇/max(1, V) (must be ≤ VDOT_TOL); eq22_23: max r2, dvdt: max r3 (see
    :func:`l1_margins`) over the samples where the stencil fits; n_dvdt: how many samples that is;
    n_floor_eq22_23, n_floor_dvdt: samples where the rounding floor, not the relative term, sets the
    bound (the quantities are at rounding level there, e.g. a zero initial error)."""

    vdot_ratio: float
    vdot_ratio_t: float
    eq22_23: float
    eq22_23_t: float
    dvdt: float
    dvdt_t: float
    n_dvdt: int
    n_floor_eq22_23: int = 0
    n_floor_dvdt: int = 0


EPS = float(np.finfo(float).eps)


def rounding_floors(run: ReducedRun, h: float = FD_STEP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rounding resolution of the compared quantities at each sample (not tuning knobs):

    δV  = 16 ε (3 (c0 + c1) + V): V (21) evaluated in floating point (tr(1 − R_dᵀR) of entries of
          size 1 scaled by (c0 + c1)/2, plus terms of size V); seen: V = ±1e-14 along an exact
          zero-error trajectory with c0 = c1 = 30;
    δV̇  = δV (1 + (c0 + c1) |I_0⁻¹|₂): the same resolution times the fastest rate of the loop;
    e_FD = 1.5 δV / h: the rounding error of the 5-point difference (Σ|weights| = 18/12h) of V.

    Returns (δV, δV̇, e_FD) per sample."""
    c = run.case
    dV = 16.0 * EPS * (3.0 * (c.c0 + c.c1) + np.abs(run.V))
    dVdot = dV * (1.0 + (c.c0 + c.c1) * np.linalg.norm(np.linalg.inv(c.G_B_I0), 2))
    return dV, dVdot, 1.5 * dV / h


def l1_margins(run: ReducedRun, with_dvdt: bool = True) -> tuple[L1Margins, dict]:
    """Margins of one run and the per-sample arrays (for the violations):

    r1 = V̇/max(1, V); r2 = |V̇22 − V̇23| / max(|V̇23|, S, δV̇); r3 = |V̇22 − dV/dt| / (|V̇22| + e_FD/1e-3)
    — i.e. r3 ≤ 1e-3 ⟺ |V̇22 − dV/dt| ≤ 1e-3 |V̇22| + e_FD (see :func:`rounding_floors`)."""
    scale1 = np.maximum(1.0, run.V)
    r1 = run.Vdot / scale1
    _, dVdot, e_fd = rounding_floors(run)
    den2 = np.maximum(np.maximum(np.abs(run.Vdot_closed), run.Vdot_terms), dVdot)
    r2 = np.abs(run.Vdot - run.Vdot_closed) / den2
    if with_dvdt:
        ok, num = numerical_dVdt(run)
        den3 = np.abs(run.Vdot) + e_fd / DVDT_RTOL
        r3 = np.where(ok, np.abs(run.Vdot - np.where(ok, num, 0.0)) / den3, 0.0)
    else:
        ok, num, r3 = np.zeros(run.t.size, dtype=bool), np.full(run.t.size, np.nan), np.zeros(run.t.size)
    i1, i2, i3 = int(np.argmax(r1)), int(np.argmax(r2)), int(np.argmax(r3))
    m = L1Margins(float(r1[i1]), float(run.t[i1]), float(r2[i2]), float(run.t[i2]),
                  float(r3[i3]) if ok.any() else float("nan"), float(run.t[i3]), int(ok.sum()),
                  int((dVdot > np.maximum(np.abs(run.Vdot_closed), run.Vdot_terms)).sum()),
                  int((ok & (e_fd > DVDT_RTOL * np.abs(run.Vdot))).sum()))
    return m, dict(r1=r1, r2=r2, r3=r3, ok=ok, dVdt=num)


def l1_violations(run: ReducedRun, arrays: dict, case_index: int) -> list[Violation]:
    out = []
    for i in np.flatnonzero(run.Vdot > VDOT_TOL * np.maximum(1.0, run.V)):
        out.append(Violation(float(run.t[i]), float(run.Vdot[i]), float(VDOT_TOL * max(1.0, run.V[i])), case_index,
                             "Vdot(22) <= 1e-9 max(1, V)"))
    for i in np.flatnonzero(arrays["r2"] > EQ22_23_RTOL):
        out.append(Violation(float(run.t[i]), float(arrays["r2"][i]), EQ22_23_RTOL, case_index,
                             "(22) vs (23): relative difference"))
    for i in np.flatnonzero(arrays["ok"] & (arrays["r3"] > DVDT_RTOL)):
        out.append(Violation(float(run.t[i]), float(arrays["r3"][i]), DVDT_RTOL, case_index,
                             "(22) vs numerical dV/dt: relative difference"))
    return out


# ---------------------------------------------------------------------------------------------
# Jobs (module-level, picklable: a requirement registry may pass a process pool's ``map``)
# ---------------------------------------------------------------------------------------------


def _case_summary(i: int, case: ReducedCase) -> dict:
    return dict(case=i, reference=case.reference, c0=case.c0, c1=case.c1,
                initial_error_deg=math.degrees(case.initial_error_angle),
                I0_eigenvalues=np.linalg.eigvalsh(case.G_B_I0).tolist())


def l1_reduced_job(job: tuple) -> tuple[dict, list]:
    """(index, case, t_final, sample_dt) -> (per-case measures, violations) for L1-REDUCED."""
    i, case, t_final, dt = job
    run = simulate(case, t_final, dt)
    m, arrays = l1_margins(run)
    row = _case_summary(i, case)
    row.update(max_vdot_ratio=m.vdot_ratio, max_vdot_ratio_t=m.vdot_ratio_t, max_eq22_23_rel=m.eq22_23,
               max_dvdt_rel=_json_float(m.dvdt), max_dvdt_rel_t=m.dvdt_t, n_dvdt_samples=m.n_dvdt,
               n_floor_eq22_23=m.n_floor_eq22_23, n_floor_dvdt=m.n_floor_dvdt,
               V0=float(run.V[0]), V_end=float(run.V[-1]), final_error_deg=math.degrees(run.rot_error[-1]),
               quat_norm_drift=run.quat_norm_drift, nfev=run.nfev)
    return row, l1_violations(run, arrays, i)


def local_job(job: tuple) -> dict:
    """(index, case, group, nominal initial error [deg], horizon [s], predicted time [s] or None) ->
    convergence measures for L1-LOCAL."""
    i, case, group, angle_deg, horizon, t_pred = job
    run = simulate(case, horizon, 0.05, rtol=LOCAL_TOL, atol=LOCAL_TOL)
    tc = convergence_time(run)
    row = _case_summary(i, case)
    bound = None if t_pred is None else LOCAL_RATE_MARGIN * t_pred
    row.update(initial_error_deg=angle_deg, group=group, convergence_time_s=_json_float(tc),
               predicted_time_s=t_pred, bound_s=bound,
               converged=bool(tc <= horizon), within_bound=bool(bound is not None and tc <= bound),
               final_error_deg=math.degrees(run.rot_error[-1]), horizon_s=horizon)
    return row


def _rate_job(job: tuple) -> float:
    I0, reference, c0, c1 = job
    return linear_decay_rate(I0, c0, c1, reference)


def linear_decay_rate(G_B_I0: np.ndarray, c0: float, c1: float, reference: str) -> float:
    """The slowest decay rate [1/s] of the loop linearised about R = R_d (verification.lemma1.linear):
    −max Re(eig A) for a constant R_d, −max Floquet exponent along Task 1's periodic R_d(t)."""
    from verification.lemma1.linear import floquet_task1, linear_A

    if reference == "task1":
        return floquet_task1(G_B_I0, c0, c1)["slowest_rate"]
    return float(-np.linalg.eigvals(linear_A(G_B_I0, c0, c1)).real.max())


def linear_time_to_1deg(rate: float, initial_error_rad: float) -> float:
    """The time [s] a mode decaying at ``rate`` [1/s] takes to bring an error of
    ``initial_error_rad`` to 1°: ln(θ0 / 1°) / rate (inf if not decaying)."""
    if rate <= 0:
        return math.inf
    return max(0.0, math.log(initial_error_rad / LOCAL_ANGLE_TOL)) / rate


def eq18a_job(job: tuple) -> tuple[dict, list]:
    """(index, case, label, t_final, inertia or None) -> (measures, violations) for EQ18A-INERTIA."""
    i, case, label, t_final, inertia = job
    run = simulate(case, t_final, 0.02, rtol=LOCAL_TOL, atol=LOCAL_TOL, inertia=inertia)
    r = run.Vdot / np.maximum(1.0, run.V)
    k = int(np.argmax(r))
    viol = [Violation(float(run.t[j]), float(run.Vdot[j]), float(VDOT_TOL * max(1.0, run.V[j])), i,
                      f"Vdot(22) with the paper's c1 term ({label})") for j in np.flatnonzero(r > VDOT_TOL)]
    inertia_t = run.loop.inertia
    form = min(eq18a_form_min_eig(case.G_B_I0, inertia_t(float(t)), case.c0, case.c1) for t in run.t)
    row = _case_summary(i, case)
    row.update(variant=label, drift_ratio=case.drift_ratio, form_min_eig_ratio=form, max_vdot=float(run.Vdot.max()),
               max_vdot_ratio=float(r[k]), at_t=float(run.t[k]), n_positive=int((r > VDOT_TOL).sum()),
               n_samples=int(r.size), max_gap_to_eq23=float(np.abs(run.Vdot - run.Vdot_closed).max()),
               final_error_deg=math.degrees(run.rot_error[-1]))
    return row, viol


# ---------------------------------------------------------------------------------------------
# L1-REDUCED
# ---------------------------------------------------------------------------------------------


def l1_reduced_cases(rng: np.random.Generator, n: int, G_B_I_ref: np.ndarray) -> list[ReducedCase]:
    """n cases, alternately tracked (Task 1's R_d(t)) and constant R_d; the first two start at the
    largest initial error (120°), the others uniform in [0, 120°] (see :func:`random_case`)."""
    return [random_case(rng, G_B_I_ref, REDUCED_MAX_INITIAL, REFERENCES[i % 2],
                        angle=REDUCED_MAX_INITIAL if i < 2 else None) for i in range(n)]


def check_l1_reduced(rng: np.random.Generator, quick: bool = False, G_B_I_ref: np.ndarray | None = None,
                     n_cases: int | None = None, t_final: float | None = None, map_fn=map,
                     law: dict | None = None) -> CheckResult:
    """L1-REDUCED (Lemma 1, eqs. 17–18, 21–23) over random cases (:func:`l1_reduced_cases`: I_0
    near the robot's, c0, c1 in [30, 75], initial errors up to 120°, |ω̃(0)| ≤ 0.5 rad/s):

    1. V̇ (22) along the flow ≤ 1e-9·max(1, V) at every sample;
    2. |V̇(22) − V̇(23)| ≤ 1e-9·max(|V̇(23)|, S, δV̇), S = Σ|terms of (22)|: relative to the closed
       form, and to the size of the terms summed in (22) where they cancel (a floating-point sum
       is accurate relative to Σ|terms|, not to the sum), δV̇ the rounding resolution;
    3. |V̇(22) − dV/dt| ≤ 1e-3·|V̇(22)| + e_FD, dV/dt by a 5-point central difference of V along the
       dense output (step FD_STEP), e_FD that difference's own rounding error.
    δV̇ and e_FD (:func:`rounding_floors`) only matter where V is at rounding level (e.g. a case
    with zero initial error: V = ±1e-14); the samples where they set the bound are counted.

    Defaults: 16 cases of 6 s (quick: 4 of 2 s), samples every 0.01 s (quick: 0.02 s).
    ``map_fn``: e.g. a process pool's ``map`` (the cases are drawn here, so results do not depend
    on it). ``law``: ReducedCase fields overriding every case's, e.g. {"drift_ratio": 0.3} (the
    printed c1 term of (18a) with a drifting inertia, for which (22) and (23) differ)."""
    G_B_I_ref = robot_inertia() if G_B_I_ref is None else np.asarray(G_B_I_ref, dtype=float)
    t_final = (2.0 if quick else 6.0) if t_final is None else float(t_final)
    n = (4 if quick else 16) if n_cases is None else int(n_cases)
    dt = 0.02 if quick else 0.01
    cases = l1_reduced_cases(rng, n, G_B_I_ref)
    if law:
        cases = [replace_case(c, **law) for c in cases]
    rows, violations = [], []
    for row, viol in map_fn(l1_reduced_job, [(i, c, t_final, dt) for i, c in enumerate(cases)]):
        rows.append(row)
        violations += viol
    dv = [c["max_dvdt_rel"] for c in rows if c["max_dvdt_rel"] is not None]
    measured = dict(
        n_cases=n, horizon_s=t_final, sample_dt_s=dt, rtol=RTOL, atol=ATOL, fd_step_s=FD_STEP,
        worst_vdot_ratio=max(c["max_vdot_ratio"] for c in rows),
        worst_eq22_23_rel=max(c["max_eq22_23_rel"] for c in rows),
        worst_dvdt_rel=max(dv) if dv else None,
        max_quat_norm_drift=max(c["quat_norm_drift"] for c in rows),
        n_samples_floor_eq22_23=sum(c["n_floor_eq22_23"] for c in rows),
        n_samples_floor_dvdt=sum(c["n_floor_dvdt"] for c in rows),
        n_samples=sum(c["n_dvdt_samples"] for c in rows),
        thresholds=dict(vdot=VDOT_TOL, eq22_23=EQ22_23_RTOL, dvdt=DVDT_RTOL),
        cases=rows,
    )
    return CheckResult(measured, violations)


# ---------------------------------------------------------------------------------------------
# L1-LOCAL
# ---------------------------------------------------------------------------------------------


def convergence_time(run: ReducedRun, tol: float = LOCAL_ANGLE_TOL) -> float:
    """First sample time from which the rotation error stays below ``tol`` up to the end of the
    run [s]; inf if it is not below at the end."""
    above = np.flatnonzero(run.rot_error >= tol)
    if above.size == 0:
        return float(run.t[0])
    if above[-1] == run.t.size - 1:
        return math.inf
    return float(run.t[above[-1] + 1])


#: gains of L1-LOCAL: the corners of the paper's range and its centre
LOCAL_GAINS = ((30.0, 30.0), (30.0, 75.0), (75.0, 30.0), (75.0, 75.0), (52.5, 52.5))
#: initial errors [deg] of L1-LOCAL's requirement (the largest matters most: the time to reach 1°
#: grows with the initial error) and of the scan beyond it (informational)
LOCAL_REQUIRED_DEG = (30.0, 60.0)
LOCAL_SCAN_DEG = (90.0, 120.0, 150.0, 170.0, 178.0)
#: ours: L1-LOCAL allows the nonlinear loop this factor over the linear prediction (the linear
#: rate is the asymptotic one; from tens of degrees the loop starts nonlinear)
LOCAL_RATE_MARGIN = 1.5
#: the runs go this long past their bound, to see the error stay below 1° [s]
LOCAL_EXTRA = 5.0


def check_l1_local(rng: np.random.Generator, quick: bool = False, G_B_I_ref: np.ndarray | None = None,
                   required_deg=None, scan_deg=None, gains=None, references=None, scan_references=("constant",),
                   map_fn=map, law=None) -> CheckResult:
    """L1-LOCAL (ours): from rest relative to R_d (ω̃ = 0, h̃̇ = 0) and an initial attitude error θ0
    (random axis) up to 60°, the rotation error falls below 1° — and stays below — no later than
    LOCAL_RATE_MARGIN × the time the slowest mode of the loop linearised about R = R_d predicts for
    that gain and inertia, ln(θ0/1°)/λ_slow (:func:`linear_decay_rate`: the eigenvalues for a
    constant R_d; the Floquet exponents along Task 1's periodic R_d(t), whose rotation slows the
    loop: 0.13 1/s for c0 = c1 against 0.5 1/s at rest). Lemma 1 claims local asymptotic stability
    and no rate; the linearisation gives the rate the loop must reach near the equilibrium, the
    margin covers the nonlinear start from tens of degrees. I_0 is the robot's (home posture); gains:
    the corners and the centre of [30, 75]²;
    both references (constant R_d and Task 1's R_d(t)). Initial errors beyond 60° (LOCAL_SCAN_DEG,
    centre gains, ``scan_references``) are informational: whether it converges within twice the
    bound. Quick: 60° only, gains (30, 75) and the centre with constant R_d, the centre with Task
    1, and a 120° scan (constant R_d). ``law``: ReducedCase fields overriding every case's, e.g.
    {"drift_ratio": 0.4} (the printed c1 term with a drifting inertia)."""
    I0 = robot_inertia() if G_B_I_ref is None else np.asarray(G_B_I_ref, dtype=float)
    specs, k = [], 0

    def add(group, ang, c0c1, ref):
        nonlocal k
        axis = unit_vector_from(rng.uniform(), rng.uniform())
        case = ReducedCase(G_B_I0=I0, c0=c0c1[0], c1=c0c1[1], E0=axis_angle_to_R(axis, math.radians(ang)),
                           reference=ref, R_d0=uniform_rotation_from(*rng.uniform(size=3)) if ref == "constant" else np.eye(3))
        if law:
            case = replace_case(case, **law)
        specs.append((k, case, group, float(ang)))
        k += 1

    if quick and required_deg is None and scan_deg is None and gains is None and references is None:
        for c in ((30.0, 75.0), (52.5, 52.5)):
            add("required", 60.0, c, "constant")
        add("required", 60.0, (52.5, 52.5), "task1")
        add("scan", 120.0, (52.5, 52.5), "constant")
    else:
        refs = REFERENCES if references is None else tuple(references)
        for ref in refs:
            for ang in (LOCAL_REQUIRED_DEG if required_deg is None else required_deg):
                for c in (LOCAL_GAINS if gains is None else gains):
                    add("required", float(ang), c, ref)
            if ref in scan_references:
                for ang in (LOCAL_SCAN_DEG if scan_deg is None else scan_deg):
                    add("scan", float(ang), (52.5, 52.5), ref)
    # the linear rate of every (reference, gains), computed once (the Floquet analysis takes ~1 s)
    keys = sorted({(c.reference, c.c0, c.c1) for _, c, _, _ in specs})
    rates = dict(zip(keys, map_fn(_rate_job, [(I0, *key) for key in keys])))
    jobs = []
    for i, case, group, ang in specs:
        t_pred = linear_time_to_1deg(rates[(case.reference, case.c0, case.c1)], math.radians(ang))
        factor = LOCAL_RATE_MARGIN if group == "required" else 2 * LOCAL_RATE_MARGIN
        jobs.append((i, case, group, ang, factor * t_pred + LOCAL_EXTRA, t_pred))
    rows = list(map_fn(local_job, jobs))
    for r in rows:
        r["linear_rate"] = rates[(r["reference"], r["c0"], r["c1"])]
    violations = [Violation(r["bound_s"], r["convergence_time_s"] if r["convergence_time_s"] is not None else math.inf,
                            r["bound_s"], r["case"],
                            f"time to 1° [s] from {r['initial_error_deg']:g} deg ({r['reference']}, c0={r['c0']:g}, "
                            f"c1={r['c1']:g}; linear prediction {r['predicted_time_s']:.3g} s)")
                  for r in rows if r["group"] == "required" and not r["within_bound"]]

    def largest(ref=None):
        a = [r["initial_error_deg"] for r in rows if r["converged"] and (ref is None or r["reference"] == ref)]
        return max(a) if a else None

    req = [r for r in rows if r["group"] == "required"]
    ratios = [(r["convergence_time_s"] if r["convergence_time_s"] is not None else math.inf) / r["predicted_time_s"]
              for r in req if r["predicted_time_s"]]
    measured = dict(
        largest_converged_initial_error_deg=largest(),
        largest_converged_by_reference={ref: largest(ref) for ref in sorted({r["reference"] for r in rows})},
        n_required=len(req), n_required_failed=len(violations),
        worst_time_over_prediction=_json_float(max(ratios)) if ratios else None,
        margin=LOCAL_RATE_MARGIN, tolerance_deg=math.degrees(LOCAL_ANGLE_TOL), runs=rows,
        linear_rates={f"{ref} c0={c0:g} c1={c1:g}": rate for (ref, c0, c1), rate in rates.items()},
    )
    return CheckResult(measured, violations)


# ---------------------------------------------------------------------------------------------
# EQ18A-INERTIA (informational)
# ---------------------------------------------------------------------------------------------

#: drift ratios max_t |^{G[B]}I − I_0|_F / |I_0|_F scanned (the robot's along Task 1: ~0.1, measured
#: by :func:`robot_inertia_path`)
DRIFT_RATIOS = (0.02, 0.05, 0.1, 0.2, 0.4)


def eq18a_form_min_eig(G_B_I0: np.ndarray, G_B_I: np.ndarray, c0: float, c1: float) -> float:
    """With ^{G[B]}I⁻¹ =: P1 in the c1 term, V̇ (22) along (17)+(18a) is the quadratic form

        V̇ = −c0 aᵀPa − c1 bᵀP1 b + c1 bᵀ(P − P1) a = −zᵀ Q z,  z = (a, b), a = h̃̇ + skv, b = h̃,
        Q = [[c0 P, −c1 (P − P1)/2], [−c1 (P − P1)/2, c1 P1]],  P = I_0⁻¹

    (a and b are free coordinates of the state). Returns λ_min(Q)/λ_max(Q): < 0 iff some state
    has V̇ > 0, i.e. Lemma 1's proof fails for that ^{G[B]}I; = the proof's margin for P1 = P."""
    P = np.linalg.inv(np.asarray(G_B_I0, dtype=float))
    P1 = np.linalg.inv(np.asarray(G_B_I, dtype=float))
    X = -0.5 * c1 * (P - P1)
    Q = np.block([[c0 * P, X], [X.T, c1 * P1]])
    lam = np.linalg.eigvalsh(0.5 * (Q + Q.T))
    return float(lam[0] / lam[-1])


def robot_inertia_path(duration: float = 10.0, urdf=None) -> InertiaPath:
    """The robot's ^{G[B]}I(s(t)) along a closed-loop Task 1 run (task-based controller, default
    parameters, ``verification.loops.closed_loop.run_closed_loop``) of ``duration`` seconds."""
    from controller.model import RobotModel
    from controller.params import ControllerParams
    from verification.loops.closed_loop import run_closed_loop
    from verification.robot.description import urdf_path

    urdf = urdf_path() if urdf is None else urdf
    trace = run_closed_loop(urdf, make_reference("task1"), ControllerParams(), duration,
                            record_links=False)
    return inertia_path_from_trace(trace, RobotModel(urdf))


def check_eq18a_inertia(rng: np.random.Generator, quick: bool = False, G_B_I_ref: np.ndarray | None = None,
                        inertia_path: InertiaPath | None = None, ratios=None, n_per: int | None = None,
                        t_final: float | None = None, map_fn=map) -> CheckResult:
    """EQ18A-INERTIA (informational): (18a) as printed, ^{G[B]}I(t)⁻¹ in the c1 term, in the reduced
    loop (17) (which keeps I_0: (15) is enforced by (16)). ^{G[B]}I(t) is an :class:`InertiaDrift`
    of relative size ``ratios`` (default DRIFT_RATIOS; quick: 0.1), random direction, period 8 s,
    and — if given — the robot's own ^{G[B]}I(s(t)) along a closed-loop run (``inertia_path``,
    e.g. :func:`robot_inertia_path`; then I_0 = inertia_path(0)). Cases: random (initial errors up
    to 60°, gains in [30, 75], both references). Reports the worst V̇ (22, along the flow) and
    V̇/max(1, V); a violation is a sample where V̇ > 1e-9·max(1, V) (Lemma 1's conclusion fails)."""
    G_B_I_ref = robot_inertia() if G_B_I_ref is None else np.asarray(G_B_I_ref, dtype=float)
    ratios = ((0.1,) if quick else DRIFT_RATIOS) if ratios is None else tuple(ratios)
    n_per = (2 if quick else 4) if n_per is None else int(n_per)
    t_final = (4.0 if quick else 10.0) if t_final is None else float(t_final)
    jobs = []
    for ratio in ratios:
        for j in range(n_per):
            base = random_case(rng, G_B_I_ref, math.radians(60.0), REFERENCES[j % 2])
            case = replace_case(base, drift_ratio=float(ratio), drift_D=random_symmetric_unit(rng))
            jobs.append((len(jobs), case, f"drift {ratio:g}", t_final, None))
    if inertia_path is not None:
        I0 = inertia_path(0.0)
        for j in range(n_per):
            base = random_case(rng, I0, math.radians(60.0), REFERENCES[j % 2])
            jobs.append((len(jobs), replace_case(base, G_B_I0=I0), "robot inertia path", t_final, inertia_path))
    rows, violations = [], []
    for row, viol in map_fn(eq18a_job, jobs):
        rows.append(row)
        violations += viol
    by_variant: dict = {}
    for r in rows:
        v = by_variant.setdefault(r["variant"], dict(worst_vdot=-math.inf, worst_vdot_ratio=-math.inf, n_positive=0,
                                                     min_form_eig_ratio=math.inf))
        v["worst_vdot"] = max(v["worst_vdot"], r["max_vdot"])
        v["worst_vdot_ratio"] = max(v["worst_vdot_ratio"], r["max_vdot_ratio"])
        v["n_positive"] += r["n_positive"]
        v["min_form_eig_ratio"] = min(v["min_form_eig_ratio"], r["form_min_eig_ratio"])
    # worst case over states (not only the visited ones): the robot's path at the gain corners
    path_form = None
    if inertia_path is not None:
        I0 = inertia_path.G_B_I[0]
        path_form = {f"c0={c0:g},c1={c1:g}": min(eq18a_form_min_eig(I0, M, c0, c1) for M in inertia_path.G_B_I)
                     for c0, c1 in LOCAL_GAINS}
    positive = [r["drift_ratio"] for r in rows if r["variant"].startswith("drift") and r["n_positive"]]
    measured = dict(
        worst_vdot=max(r["max_vdot"] for r in rows), worst_vdot_ratio=max(r["max_vdot_ratio"] for r in rows),
        smallest_drift_ratio_with_positive_vdot=min(positive) if positive else None,
        robot_path_max_drift_ratio=(None if inertia_path is None else float(max(
            np.linalg.norm(M - inertia_path.G_B_I[0]) for M in inertia_path.G_B_I) / np.linalg.norm(inertia_path.G_B_I[0]))),
        robot_path_form_min_eig_ratio=path_form,
        horizon_s=t_final, by_variant=by_variant, runs=rows,
    )
    return CheckResult(measured, violations)


def replace_case(case: ReducedCase, **kw) -> ReducedCase:
    """A copy of ``case`` with some fields replaced."""
    d = {k: getattr(case, k) for k in case.to_dict()}
    d.update(kw)
    return ReducedCase(**d)
