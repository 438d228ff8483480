"""The flying robot in DART: floating base, four jets as external forces, 1 ms steps.

Inputs, held constant between control steps (paper, Assumption 1):
  u1 = dT/dt   thrust rates [N/s], one per jet (jet order of the URDF's <jetcub> extension);
  u2 = ds*/dt  desired joint velocities [rad/s], CONTROLLED order (the <jetcub> home order).

Per physics step k (dt = ``PlantConfig.dt``):
  1. each jet k pushes with F_k = l_k(q) T_k at its frame origin (applied in the jet body's own
     frame as a_k T_k, so l_k = I_R_k a_k exactly);
  2. joints follow u2: ``ideal`` mode with DART VELOCITY actuators, ``torque`` mode with the
     paper's eq. (9); in both modes a joint stops at its position limit: the command is
     clip(u2, min(0, (s_lower − s)/dt), max(0, (s_upper − s)/dt)) at the step's s;
  3. DART integrates one step (semi-implicit Euler); the state must stay finite with every
     |generalized velocity| < DIVERGED_VELOCITY, else :class:`PlantDiverged`;
  4. thrusts integrate T ← clip(T + clip(u1, ±rate_max) dt, T_min, T_max).

Imperfections (:class:`PlantConfig`, every one OFF by default; with all of them off ``advance``
runs exactly the code above, bit for bit). With any jet imperfection on, step 4's T is the
COMMANDED thrust T_cmd (the engine controller's set point, attribute ``T_cmd``), and the ACTUAL
thrust T (what pushes the robot, what :class:`PlantState` reports) follows it per jet:

  4a. engine response y [N]: y = T_cmd (no dynamics); first-order lag τ ẏ = T_cmd − y; or second
      order ÿ = ω_n² (T_cmd − y) − 2 ζ ω_n ẏ. Each step is the exact discretization for T_cmd
      held at its updated value over the step (zero-order hold);
  4b. actual-thrust rate limit R [N/s]: |y_{k+1} − y_k| <= R dt (second order: also |ẏ| <= R);
  4c. bounds: y clipped to [T_min, T_max] (second order: ẏ := 0 where clipped), after a jet fault
      to [min(T_min, f T_max), f T_max] (4c also holds the fault's bound at once, at the first
      state at t >= t_f: no spool-down);
  4d. noise: T = clip(y (1 + n), bounds of 4c), n a first-order low-pass-filtered white noise of
      stationary std σ and cutoff frequency f_c [Hz] (n_{k+1} = φ n_k + σ sqrt(1 − φ²) w_k,
      φ = exp(−2π f_c dt), w_k ~ N(0, 1) from ``numpy.random.default_rng(seed)``, one (m,) draw per
      step, re-seeded by :meth:`JetPlant.reset`); n = 0 at reset. Without noise T = y.

Faults act from the state at t_kf = k_f dt on, k_f = ceil(t_f / dt) (a t_f within 1e-9 dt of a
step time counts as that time), i.e. in every physics step that starts at t >= t_f:

- jet fault: every actual thrust of a state at t >= t_f is within the reduced bounds of 4c, so
  is the force of every physics step from t_kf on. The engine controller does not know of the
  fault: T_cmd keeps the URDF's bounds (and may wind up above the reduced T_max);
- joint fault: DART locks the joint (LOCKED actuator: velocity 0, position held exactly at its
  value at t_kf) and its u2 is ignored; in ``torque`` mode eq. (9) drives the other joints
  (the rows and columns of M, b, f without the locked joint). A reset (or a restored state)
  before t_kf unlocks it again.

Speed (``JetPlant.advance``, see benchmarks/bench_plant.py): u1 and u2 are constant over a call,
so steps 1, 2 and 4 are planned once per call (in :mod:`plant.thrust` and :mod:`plant.joints`),
giving the same numbers, bit for bit, as doing them step by step. JetPlant owns the skeleton's
external forces and commands: a force added to ``skel`` from outside before a call is dropped on a
jet body and acts for the whole call on any other (before this planning it acted for the call's
first step); nothing in jetcub does that.

State output (:class:`PlantState`) is in the paper's convention; DART's FreeJoint coordinates
(positions [rotation vector, I_p_B], velocities [I_omega_B, I_v_B], both in WORLD axes) are
converted by :meth:`JetPlant.reset` and :meth:`JetPlant.state` (with plant.skeleton), nowhere else.

JetPlant is made of parts, one module each: the jets, steps 1 and 4 (:mod:`plant.thrust`); the
joints and DART's step, 2 and 3 (:mod:`plant.joints`); the skeleton, its URDF extension and the
quantities read off it (:mod:`plant.skeleton`); the trim's least squares (:mod:`plant.trim`).
These modules import dartpy and numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import dartpy as dart
import numpy as np
from numpy.typing import ArrayLike

from .joints import DIVERGED_VELOCITY, _JointDrive
from .skeleton import _exp_so3, _load_skeleton, _read_extension, _set_free_state, _SkeletonQuantities
from .thrust import _clip, _Thrust
from .trim import Trim, bounded_least_squares

GRAVITY = 9.81  # [m/s²] along -I_z


class PlantDiverged(RuntimeError):
    """The simulated state became non-finite (or absurdly large): the run cannot continue.
    ``t`` is the simulation time [s] of the first bad physics step."""

    def __init__(self, t: float, what: str) -> None:
        super().__init__(f"plant diverged at t = {t:.3f} s: {what}")
        self.t = t


#: advance() plans at most this many physics steps at once (a longer call is split, with the same
#: numbers: grouping steps into calls changes nothing)
_BLOCK_STEPS = 1000
JOINT_MODES = ("ideal", "torque")


@dataclass(frozen=True)
class PlantConfig:
    """Plant parameters (SI units). Every imperfection is off at its default (0, or '' for a
    fault), so ``PlantConfig()`` is the paper's perfect plant; see the module docstring for the
    jet model (steps 4a-4d) and the faults.

    dt:         physics step [s], in (0, 0.01].
    joint_mode: ``ideal`` (VELOCITY actuators, paper's Assumption 1) or ``torque`` (eq. 9).
    K_P_s:      eq. (9) gain on the joint-velocity error [1/s], > 0 (default 2 sqrt(1000)).
    K_I_s:      eq. (9) gain on the integral of the joint-velocity error [1/s²], >= 0.

    Jet dynamics (the same for every jet), from the commanded thrust T_cmd to the actual thrust T:
    thrust_tau:             first-order lag time constant τ [s], >= 0 (0: no lag).
    thrust_omega_n:         second-order natural frequency ω_n [rad/s], >= 0 (0: no second-order
                            model); not together with thrust_tau > 0.
    thrust_zeta:            second-order damping ratio ζ [1], > 0 (used when thrust_omega_n > 0).
    thrust_rate_limit:      bound R on |dT/dt| of the actual thrust [N/s], >= 0 (0: no bound).
    thrust_noise_std:       relative thrust noise σ: stationary std of T/y − 1 [1, a fraction of
                            the thrust], in [0, 1) (0: no noise).
    thrust_noise_bandwidth: cutoff frequency f_c of the noise's first-order filter [Hz], in
                            (0, 1/(2 dt)] (used when thrust_noise_std > 0).
    seed:                   seed of the thrust noise's numpy Generator, an integer >= 0.

    Faults at a time (checked against the URDF's jets and joints by :class:`JetPlant`):
    fault_jet:                 name of the jet that weakens ('' : no jet fault).
    fault_jet_T_max_fraction:  its T_max after the fault, as a fraction f of the nominal [1], in
                               [0, 1] (0: flame-out; f T_max < T_min also lowers T_min to f T_max).
    fault_jet_t:               time t_f of the jet fault [s], >= 0.
    fault_joint:               name of the joint that freezes ('' : no joint fault).
    fault_joint_t:             time t_f of the joint fault [s], >= 0.
    """

    dt: float = 1e-3
    joint_mode: str = "ideal"
    K_P_s: float = 2.0 * math.sqrt(1000.0)
    K_I_s: float = 1000.0
    thrust_tau: float = 0.0
    thrust_omega_n: float = 0.0
    thrust_zeta: float = 1.0
    thrust_rate_limit: float = 0.0
    thrust_noise_std: float = 0.0
    thrust_noise_bandwidth: float = 10.0
    seed: int = 0
    fault_jet: str = ""
    fault_jet_T_max_fraction: float = 0.0
    fault_jet_t: float = 0.0
    fault_joint: str = ""
    fault_joint_t: float = 0.0

    def __post_init__(self) -> None:
        def bad(name: str, expected: str) -> ValueError:
            return ValueError(f"PlantConfig: field '{name}' = {getattr(self, name)!r}; expected {expected}")

        if not _finite(self.dt) or not 0 < self.dt <= 0.01:
            raise bad("dt", "a step in (0, 0.01] s")
        if self.joint_mode not in JOINT_MODES:
            raise bad("joint_mode", f"one of {JOINT_MODES}")
        if not _finite(self.K_P_s) or self.K_P_s <= 0:
            raise bad("K_P_s", "a finite number > 0 [1/s]")
        if not _finite(self.K_I_s) or self.K_I_s < 0:
            raise bad("K_I_s", "a finite number >= 0 [1/s²]")
        for name, unit in (("thrust_tau", "s"), ("thrust_omega_n", "rad/s"), ("thrust_rate_limit", "N/s"),
                           ("fault_jet_t", "s"), ("fault_joint_t", "s")):
            if not _finite(getattr(self, name)) or getattr(self, name) < 0:
                raise bad(name, f"a finite number >= 0 [{unit}]")
        if self.thrust_tau > 0 and self.thrust_omega_n > 0:
            raise bad("thrust_omega_n", f"0 while thrust_tau = {self.thrust_tau!r} s > 0 (one jet model: a "
                                        "first-order lag or a second-order response)")
        if not _finite(self.thrust_zeta) or self.thrust_zeta <= 0:
            raise bad("thrust_zeta", "a finite damping ratio > 0 [1]")
        if not _finite(self.thrust_noise_std) or not 0 <= self.thrust_noise_std < 1:
            raise bad("thrust_noise_std", "a relative std in [0, 1) [1]")
        nyquist = 0.5 / self.dt if _finite(self.dt) and self.dt > 0 else math.inf
        if not _finite(self.thrust_noise_bandwidth) or not 0 < self.thrust_noise_bandwidth <= nyquist:
            raise bad("thrust_noise_bandwidth", f"a cutoff frequency in (0, 1/(2 dt)] = (0, {nyquist!r}] Hz")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise bad("seed", "an integer >= 0")
        for name in ("fault_jet", "fault_joint"):
            if not isinstance(getattr(self, name), str):
                raise bad(name, "a jet/joint name, or '' for none")
        f = self.fault_jet_T_max_fraction
        if not _finite(f) or not 0 <= f <= 1:
            raise bad("fault_jet_T_max_fraction", "a fraction in [0, 1] of the jet's T_max [1]")

    @property
    def jet_imperfect(self) -> bool:
        """True when some jet imperfection is on (steps 4a-4d run, T_cmd and T differ)."""
        return (self.thrust_tau > 0 or self.thrust_omega_n > 0 or self.thrust_rate_limit > 0
                or self.thrust_noise_std > 0 or self.fault_jet != "")


def _finite(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class PlantState:
    """Snapshot of the plant, paper convention (see controller/frames.py for the glossary).

    t [s]; I_p_B [m]; I_R_B (3x3); I_v_B [m/s] and I_omega_B [rad/s] in inertial axes;
    s [rad], ds [rad/s] (CONTROLLED order); T [N] (jet order): the ACTUAL thrusts (with a jet
    imperfection they differ from the commanded ``JetPlant.T_cmd``).
    """

    t: float
    I_p_B: np.ndarray
    I_R_B: np.ndarray
    I_v_B: np.ndarray
    I_omega_B: np.ndarray
    s: np.ndarray
    ds: np.ndarray
    T: np.ndarray

    @property
    def nu(self) -> np.ndarray:
        """ν = (I_v_B, I_omega_B, ds) ∈ R^{6+n}."""
        return np.concatenate([self.I_v_B, self.I_omega_B, self.ds])


def _check_vector(name: str, v: ArrayLike, size: int) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"plant input '{name}': shape {arr.shape}; expected ({size},)")
    if not math.isfinite(arr.dot(arr)):  # a finite v·v means every element is finite
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"plant input '{name}': element {i} = {float(arr[i])!r}; expected finite numbers")
    return arr


class JetPlant(_Thrust, _JointDrive, _SkeletonQuantities):
    """DART simulation of the jet-powered iCub. One instance = one world with one robot.

    Attributes: ``joint_names`` (CONTROLLED order), ``jets``, ``n``, ``m``, ``mass`` [kg],
    ``home`` (s [rad]), ``s_lower``/``s_upper`` [rad], ``config``; ``T`` (m,) actual thrusts [N],
    ``T_cmd`` (m,) commanded thrusts [N] (``T`` itself without a jet imperfection), ``steps``
    (physics steps since the last reset); :meth:`thrust_bounds` gives the actual thrusts' bounds
    (reduced after a jet fault).

    Clip counters, physics steps since the last :meth:`reset` (``trim`` resets too); a step that
    raised :class:`PlantDiverged` counts its joint command but not its thrust update:

    ``rate_saturations`` int
        steps in which some |u1_k| exceeded the jet's rate_max (u1 clipped to ±rate_max).
    ``thrust_clip_count`` (m,) int, ``thrust_clip_max`` (m,) float [N]
        steps in which T_k ← clip(T_k + rate_k dt, T_min, T_max) changed jet k's thrust
        (clipped ≠ unclipped), and the largest |clipped − unclipped| of jet k.
    ``joint_clip_count`` (n,) int, ``joint_clip_max`` (n,) float [rad/s]
        steps in which the joint-limit clipping (step 2 of the module docstring) changed joint
        i's commanded velocity u2_i, and the largest |clipped − u2_i| (CONTROLLED order).

    With a jet imperfection (lag, rate limit, noise, fault; module docstring steps 4a-4d) the
    thrust counters above count the COMMAND: ``rate_saturations`` clips of u1 to ±rate_max,
    ``thrust_clip_*`` clips of the commanded thrust T_cmd to the URDF's [T_min, T_max] (a
    lagged jet's command may sit clipped at T_max while its actual thrust is still rising below
    it; after a jet fault, or at a second-order overshoot, the actual thrust is clipped while
    the command is not). ``joint_clip_*`` are unchanged (a frozen joint's ignored u2 is no
    clip). The ACTUAL thrust has its own counters (0 without a jet imperfection):

    ``thrust_rate_limit_count`` (m,) int
        steps in which the rate limit R (step 4b) changed jet k's actual thrust.
    ``thrust_bound_clip_count`` (m,) int
        steps in which step 4c or 4d clipped jet k's actual thrust to its bounds: the URDF's
        [T_min, T_max] (second-order overshoot, noise) or, after a jet fault, the reduced ones.
    """

    def __init__(self, urdf: str | Path, config: PlantConfig | None = None) -> None:
        urdf = Path(urdf)
        if not urdf.is_file():
            raise ValueError(f"JetPlant: urdf = '{urdf}' does not exist; expected a jetcub URDF file")
        self.config = config or PlantConfig()
        self.jets, self.joint_names, self.home = _read_extension(urdf)
        self.n, self.m = len(self.joint_names), len(self.jets)
        # dof: DART dof index of each controlled joint (CONTROLLED order); the jets' DART bodies
        skel, self.dof, self._jet_bodies = _load_skeleton(urdf, self.joint_names, self.jets)
        self.skel = skel
        self.world = dart.simulation.World()
        self.world.setGravity([0.0, 0.0, -GRAVITY])
        self.world.setTimeStep(self.config.dt)
        self.world.addSkeleton(skel)
        self.mass = float(skel.getMass())
        self.s_lower = np.array([skel.getDof(int(i)).getPositionLowerLimit() for i in self.dof])
        self.s_upper = np.array([skel.getDof(int(i)).getPositionUpperLimit() for i in self.dof])
        self._T_min = np.array([j.T_min for j in self.jets])
        self._T_max = np.array([j.T_max for j in self.jets])
        self._rate_max = np.array([j.rate_max for j in self.jets])
        self._axes = np.array([j.axis for j in self.jets])
        actuator = (dart.dynamics.ActuatorType.VELOCITY if self.config.joint_mode == "ideal"
                    else dart.dynamics.ActuatorType.FORCE)
        for i in self.dof:
            joint = skel.getJoint(self.joint_names[list(self.dof).index(i)])
            joint.setActuatorType(actuator)
            joint.setLimitEnforcement(True)
        self._rate_min = -self._rate_max
        self._axes_row = self._axes[None, :, :]  # (1, m, 3), broadcasts over steps
        self._s_mid = 0.5 * (self.s_lower + self.s_upper)  # [rad], for _may_reach_limit
        self._s_half = 0.5 * (self.s_upper - self.s_lower)
        self._jet_calls = [(body.clearExternalForces, body.addExtForce) for body in self._jet_bodies]
        self._zero3 = np.zeros(3)  # force offset in the jet frame [m]
        self._cmd = np.zeros(6 + self.n)  # DART commands: base 0, joints velocity [rad/s] or torque [N m]
        self.T = np.zeros(self.m)
        self.z_s = np.zeros(self.n)  # eq. (9) integral of (ds − ds*) [rad], torque mode
        self.steps = 0
        self._actuator = actuator
        self._setup_jet_model()  # a bad fault_jet is named before a bad fault_joint
        self._setup_joint_fault()
        self.reset()

    # --- state ---------------------------------------------------------------------------
    def reset(self, I_p_B: ArrayLike | None = None, I_R_B: ArrayLike | None = None, s: ArrayLike | None = None,
              I_v_B: ArrayLike | None = None, I_omega_B: ArrayLike | None = None, ds: ArrayLike | None = None,
              T: ArrayLike | None = None, T_cmd: ArrayLike | None = None) -> None:
        """Set the full state (defaults: origin, level, home posture, at rest, thrusts 0).

        ``T`` [N]: the actual thrusts, within the URDF's [T_min, T_max] (a jet fault active at
        t = 0 then clips them to its reduced bounds). ``T_cmd`` [N]: the commanded thrusts, within
        [T_min, T_max]; default T (each engine at rest at its command); different from T only with
        a jet imperfection. The jet model starts at rest (ẏ = 0, noise n = 0, the noise generator
        re-seeded with ``config.seed``); the time is 0 and every counter 0.
        """
        I_p_B = np.zeros(3) if I_p_B is None else _check_vector("I_p_B", I_p_B, 3)
        I_R_B = np.eye(3) if I_R_B is None else np.asarray(I_R_B, dtype=float)
        if I_R_B.shape != (3, 3) or not np.all(np.isfinite(I_R_B)) or np.abs(I_R_B.T @ I_R_B - np.eye(3)).max() > 1e-9 \
                or np.linalg.det(I_R_B) < 0:
            raise ValueError("plant input 'I_R_B': expected a 3x3 rotation matrix (orthonormal, det +1)")
        s = self.home.copy() if s is None else _check_vector("s", s, self.n)
        out = (s < self.s_lower - 1e-12) | (s > self.s_upper + 1e-12)
        if out.any():
            i = int(np.flatnonzero(out)[0])
            raise ValueError(f"plant input 's': joint '{self.joint_names[i]}' = {float(s[i])!r} rad; expected within "
                             f"[{float(self.s_lower[i])!r}, {float(self.s_upper[i])!r}]")
        I_v_B = np.zeros(3) if I_v_B is None else _check_vector("I_v_B", I_v_B, 3)
        I_omega_B = np.zeros(3) if I_omega_B is None else _check_vector("I_omega_B", I_omega_B, 3)
        ds = np.zeros(self.n) if ds is None else _check_vector("ds", ds, self.n)
        T = np.zeros(self.m) if T is None else _check_vector("T", T, self.m)
        bad = (T < self._T_min) | (T > self._T_max)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"plant input 'T': jet '{self.jets[i].name}' = {float(T[i])!r} N; expected within "
                             f"[{float(self._T_min[i])!r}, {float(self._T_max[i])!r}]")
        _set_free_state(self.skel, self.dof, I_p_B, I_R_B, s, I_v_B, I_omega_B, ds)
        self.skel.clearExternalForces()
        self.world.setTime(0.0)
        self.T = T.astype(float).copy()
        self.z_s = np.zeros(self.n)
        self.steps = 0
        self.rate_saturations = 0  # see the class docstring for the counters
        self.thrust_clip_count = np.zeros(self.m, dtype=int)
        self.thrust_clip_max = np.zeros(self.m)  # [N]
        self.joint_clip_count = np.zeros(self.n, dtype=int)
        self.joint_clip_max = np.zeros(self.n)  # [rad/s]
        self.thrust_rate_limit_count = np.zeros(self.m, dtype=int)
        self.thrust_bound_clip_count = np.zeros(self.m, dtype=int)
        if T_cmd is not None:
            T_cmd = _check_vector("T_cmd", T_cmd, self.m)
            bad = (T_cmd < self._T_min) | (T_cmd > self._T_max)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"plant input 'T_cmd': jet '{self.jets[i].name}' = {float(T_cmd[i])!r} N; expected "
                                 f"within [{float(self._T_min[i])!r}, {float(self._T_max[i])!r}]")
            if not self._engine and T_cmd.tobytes() != self.T.tobytes():
                raise ValueError("plant input 'T_cmd': differs from 'T'; expected T_cmd = T (or None) without a jet "
                                 "imperfection in PlantConfig (the commanded thrust is the actual thrust)")
        if self._engine:
            self._set_engine(self.T.copy() if T_cmd is None else T_cmd.astype(float).copy())
        if self._k_joint_fault is not None:
            self._sync_joint_fault()

    def imperfection_state(self) -> dict[str, Any]:
        """What the imperfections add to the state (JSON-able): the actual-thrust counters and,
        with a jet imperfection, T_cmd, y, ẏ, the noise n and the noise generator's state."""
        out: dict[str, Any] = {"thrust_rate_limit_count": self.thrust_rate_limit_count.tolist(),
                               "thrust_bound_clip_count": self.thrust_bound_clip_count.tolist()}
        if self._engine:
            out.update(T_cmd=self._T_cmd.tolist(), y=self._y.tolist(), yd=self._yd.tolist(),
                       noise=self._noise.tolist(), rng=self._rng.bit_generator.state)
        return out

    def set_imperfection_state(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`imperfection_state` (after ``steps`` is set: the joint fault follows it)."""
        self.thrust_rate_limit_count = np.array(state["thrust_rate_limit_count"], dtype=int)
        self.thrust_bound_clip_count = np.array(state["thrust_bound_clip_count"], dtype=int)
        if self._engine:
            self._T_cmd, self._y = np.array(state["T_cmd"], dtype=float), np.array(state["y"], dtype=float)
            self._yd, self._noise = np.array(state["yd"], dtype=float), np.array(state["noise"], dtype=float)
            self._rng = np.random.default_rng(self.config.seed)
            self._rng.bit_generator.state = state["rng"]
        if self._k_joint_fault is not None:
            self._sync_joint_fault()

    def state(self) -> PlantState:
        """The current state in the paper's convention."""
        pos = self.skel.getPositions()
        vel = self.skel.getVelocities()
        return PlantState(
            t=self.steps * self.config.dt, I_p_B=pos[3:6].copy(), I_R_B=_exp_so3(pos[:3]),
            I_v_B=vel[3:6].copy(), I_omega_B=vel[:3].copy(), s=pos[self.dof], ds=vel[self.dof], T=self.T.copy(),
        )

    # --- stepping ------------------------------------------------------------------------
    def advance(self, u1: ArrayLike, u2: ArrayLike, n_steps: int = 1) -> None:
        """Hold (u1 [N/s], u2 [rad/s]) for ``n_steps`` physics steps. Inputs are checked first.

        Raises :class:`PlantDiverged` at the first bad physics step; the plant is then left as
        that step made it (``steps`` counts it; ``T`` and the thrust counters hold the steps
        before it, whose thrust updates happened). A joint fault splits the call at its step k_f
        (the same numbers: grouping steps into calls changes nothing).
        """
        u1 = _check_vector("u1", u1, self.m)
        u2 = _check_vector("u2", u2, self.n)
        if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise ValueError(f"plant input 'n_steps' = {n_steps!r}; expected an integer >= 1")
        rate = _clip(u1, self._rate_min, self._rate_max)
        saturated = rate.tobytes() != u1.tobytes() and bool((rate != u1).any())  # same bits: same values
        run = self._run_torque if self.config.joint_mode == "torque" else self._run_ideal
        remaining, plan = int(n_steps), self._plan
        while remaining:  # blocks of at most _BLOCK_STEPS steps (bounded memory for the plans)
            n = min(remaining, _BLOCK_STEPS)
            u2_block = u2
            if self._k_joint_fault is not None:  # the frozen joint: locked from step k_f, u2 ignored
                self._sync_joint_fault()
                if self._locked:
                    u2_block = u2.copy()
                    u2_block[self._frozen] = 0.0
                else:
                    n = min(n, self._k_joint_fault - self.steps)
            thrust = plan(rate, n)
            done = run(thrust.forces, u2_block)  # physics steps that did not diverge
            thrust.commit(self, done)  # 4. their thrust updates
            self.rate_saturations += saturated * done
            if done < n:
                raise PlantDiverged(self.steps * self.config.dt, "non-finite or |velocity| >= "
                                    f"{DIVERGED_VELOCITY:g} in DART's generalized velocities")
            remaining -= n

    def trim(self, I_p_B: ArrayLike | None = None, I_R_B: ArrayLike | None = None, s: ArrayLike | None = None,
             I_v_B: ArrayLike | None = None, I_omega_B: ArrayLike | None = None, ds: ArrayLike | None = None) -> Trim:
        """Thrusts within [T_min, T_max] that best satisfy A(q) T = m g e3 at the given state.

        The state is set (thrusts, actual and commanded, become the trim; with a jet fault at
        t = 0 its reduced bounds count); the box-constrained least squares is solved
        exactly by enumerating the active sets (3^m candidates, m = 4 here).
        """
        self.reset(I_p_B, I_R_B, s, I_v_B, I_omega_B, ds, T=np.clip(np.zeros(self.m), self._T_min, self._T_max))
        A = self.thrust_matrix()
        w = np.array([0.0, 0.0, self.mass * GRAVITY, 0.0, 0.0, 0.0])
        lo, hi = self._bounds_at(0)  # a jet fault at t = 0: its reduced bounds
        T = bounded_least_squares(A, w, lo, hi)
        self.T = T.copy()
        if self._engine:  # the engines at rest at the trim
            self._set_engine(T.copy())
        err = A @ T - w
        return Trim(T=T, residual=float(np.linalg.norm(err)), wrench_error=err)
