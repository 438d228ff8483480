"""The reduced attitude loop (17)+(18) of Lemma 1, integrated accurately: the model.

The reduced system of Lemma 1 (paper Sec. III, eqs. 17–18; restated in EQUATIONS.md) has the
state (I_R_B, ^{G[B]}h_ω, ^{G[B]}ḣ_ω) and, with (15) holding, ^Bω_B = I_0⁻¹ ^{G[B]}h_ω:

    (17a) İ_R_B = I_R_B S(^Bω_B),   (17b) ^{G[B]}ḣ_ω = I_0 ^Bω̇_B,   (17c) ^{G[B]}ḧ_ω = ḧ*,

with ḧ* the law (18a). Everything Lemma 1 is about (h̃, h̃̇, skv, skv̇, ḧ*, V, V̇) is computed by the
SHIPPED pure functions of ``controller.algebra`` (``attitude_error``, ``lemma1_law``, ``lyapunov``):
this module integrates them, it does not re-implement them.

Integration (scipy ``solve_ivp``, DOP853, rtol = atol = 1e-10 by default). The rotation is carried
as a unit quaternion q (x, y, z, w) with q̇ = ½ q ⊗ (^Bω_B, 0) (``controller.frames.quat_rate``).
For a pure-vector ω the product q ⊗ (ω, 0) is orthogonal to q, so |q| is a first integral of the
exact flow: the integrator only drifts it by its local error (measured and reported:
``quat_norm_drift``). The RHS and every output read I_R_B = R(q/|q|), which is a rotation matrix to
rounding whatever |q| is — the loop never leaves SO(3), and no re-orthonormalisation step (which
would perturb the dense output) is needed. Ṙ = R S(ω) for this q̇ is tested
(tests/verification/test_reduced_loop.py).

The reference R_d(t) is either constant or Task 1's (``controller.references.make_reference
("task1", ...)``: ω_d, ω̇_d, ω̈_d analytic). Task 1 is C³ in time with a breakpoint at the end of
its start-up ramp; the ODE is integrated piecewise between breakpoints so that no step
straddles one.

Random cases are drawn in :mod:`verification.lemma1.cases`, the requirements that use this model
are in :mod:`verification.lemma1.checks` and :mod:`verification.lemma1.eq18a`.

Units: SI; ^{G[B]}h_ω [kg m²/s], ḣ [N m], ḧ [N m/s], ω [rad/s]; V as in ``controller.algebra``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from controller.algebra import AttitudeError, Lyapunov, attitude_error, lemma1_law, lyapunov
from controller.frames import R_to_quat_xyzw, quat_rate, quat_xyzw_to_R, rotation_error_angle
from controller.references import make_reference

if TYPE_CHECKING:
    from controller.model import RobotModel
    from reports.trace import Trace

#: default integration tolerances (DOP853). L1-REDUCED uses these: its dV/dt comparison is the
#: only part that depends on the integration accuracy (measured relative error ~1e-8 at 1e-10,
#: ~5e-10 at 1e-12, against a 1e-3 bound); L1-LOCAL and EQ18A use LOCAL_TOL (a 1° criterion:
#: the final angle changes by < 1e-10° between 1e-8 and 1e-9, tested).
RTOL, ATOL = 1e-10, 1e-10
LOCAL_TOL = 1e-8
#: step of the 5-point central difference of V(t) along the dense output [s]
FD_STEP = 2e-4
#: the desired attitudes of a case: Task 1's R_d(t) or a constant R_d
REFERENCES = ("task1", "constant")
#: ^{G[B]}I(t) for the c1 term of (18a): t [s] -> (3, 3) [kg m²] (an InertiaDrift, an InertiaPath)
Inertia = Callable[[float], np.ndarray]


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

    def __init__(self, rpy0: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)):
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


def inertia_path_from_trace(trace: Trace, model: RobotModel) -> InertiaPath:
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
    def from_dict(cls, d: dict) -> ReducedCase:
        kw: dict[str, Any] = {k: (np.array(v) if isinstance(v, list) else v) for k, v in d.items()}
        return cls(**kw)


@dataclass
class ReducedRun:
    """Samples of a simulated case (rows at times ``t``) and the dense solution.

    t [s]; rot_error [rad] (geodesic angle of R_dᵀR); V, V1, V2, V3, Vdot (22 along the flow),
    Vdot_closed (23) (``controller.algebra.lyapunov``); quat_norm_drift = max ||q| − 1|;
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
    loop: ReducedLoop | None = field(repr=False, default=None)  # set by simulate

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

    def __init__(self, case: ReducedCase, inertia: Inertia | None = None):
        """``inertia``: a callable t -> ^{G[B]}I(t) for the c1 term of (18a) (overrides the case's
        InertiaDrift), e.g. an :class:`InertiaPath`."""
        self.case = case
        self.I0 = case.G_B_I0
        self.I0_inv = np.linalg.inv(self.I0)
        self.desired: Task1Attitude | ConstantAttitude
        if case.reference == "task1":
            self.desired = Task1Attitude()
        else:
            self.desired = ConstantAttitude(case.R_d0)
        self.inertia: Inertia | None = (InertiaDrift(self.I0, case.drift_D, case.drift_ratio, case.drift_period)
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
        """Lemma 1's V, V̇ (22) along the flow, V̇ (23) (``controller.algebra.lyapunov``) at (t, y),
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
             atol: float = ATOL, inertia: Inertia | None = None) -> ReducedRun:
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
    loop = run.loop
    if loop is None:
        raise ValueError("numerical_dVdt: the run has no ReducedLoop; expected a run made by simulate")
    out = np.full(run.t.size, np.nan)
    ok = np.zeros(run.t.size, dtype=bool)
    for i, t in enumerate(run.t):
        t0, t1 = run.segment_of(float(t))
        if t - 2 * h < t0 or t + 2 * h > t1:
            continue
        Vs = [loop.V_at(t + k * h, run.state_at(t + k * h)) for k in (-2, -1, 1, 2)]
        out[i] = (Vs[0] - 8.0 * Vs[1] + 8.0 * Vs[2] - Vs[3]) / (12.0 * h)
        ok[i] = True
    return ok, out


def replace_case(case: ReducedCase, **kw: Any) -> ReducedCase:
    """A copy of ``case`` with some fields replaced."""
    d = {k: getattr(case, k) for k in case.to_dict()}
    d.update(kw)
    return ReducedCase(**d)
