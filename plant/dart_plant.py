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
so steps 1, 2 and 4 are planned once per call, giving the same numbers, bit for bit, as doing
them step by step: the thrust sequence is a running sum checked against the recursion; a joint
that cannot reach a limit during the call keeps u2 exactly (only joints that may reach one are
clipped step by step); in ``ideal`` mode DART keeps the jet forces and joint commands from step
to step (``world.step(False)``), so they are only set when they change, and the call's last step
clears them as ``world.step()`` does. The divergence test is one dot product per step. JetPlant
owns the skeleton's external forces and commands: a force added to ``skel`` from outside before
a call is dropped on a jet body and acts for the whole call on any other (before this planning it
acted for the call's first step); nothing in jetcub does that.

State output (:class:`PlantState`) is in the paper's convention; DART's FreeJoint coordinates
(positions [rotation vector, I_p_B], velocities [I_omega_B, I_v_B], both in WORLD axes) are
converted here and nowhere else. This module imports dartpy and numpy only.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path

import dartpy as dart
import numpy as np

GRAVITY = 9.81  # [m/s²] along -I_z


class PlantDiverged(RuntimeError):
    """The simulated state became non-finite (or absurdly large): the run cannot continue.
    ``t`` is the simulation time [s] of the first bad physics step."""

    def __init__(self, t: float, what: str):
        super().__init__(f"plant diverged at t = {t:.3f} s: {what}")
        self.t = t


#: |generalized velocity| above which the state counts as diverged [rad/s, m/s]
DIVERGED_VELOCITY = 1e4
#: A joint is clipped step by step in an ``ideal``-mode call when its predicted travel toward a
#: limit, n dt |u2| (1 + _TRAVEL_REL) + _TRAVEL_ABS + n _TRAVEL_ABS_PER_STEP [rad], reaches the
#: limit. DART's VELOCITY actuator sets ṡ = ṡ + ((u2 − ṡ)/dt) dt (a few ulp from u2) and
#: semi-implicit Euler adds dt ṡ per step (a few ulp of s per step): the margins exceed that
#: round-off by > 1e5, so every other joint's command is u2 itself at every step of the call.
_TRAVEL_REL = 1e-9
_TRAVEL_ABS = 1e-9  # [rad]
_TRAVEL_ABS_PER_STEP = 1e-14  # [rad per step]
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
class PlantJet:
    """A jet as read from the URDF's <jetcub> extension (SI units)."""

    name: str
    link: str
    axis: np.ndarray  # unit thrust direction in the jet frame (force on the robot)
    T_min: float
    T_max: float
    rate_max: float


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


@dataclass(frozen=True)
class Trim:
    """Thrusts that best balance gravity at a state: argmin |A T − m g e3| s.t. T_min <= T <= T_max.

    T [N]; residual = |A T − m g e3| [N, N m mixed 2-norm]; wrench_error (6,) = A T − m g e3.
    """

    T: np.ndarray
    residual: float
    wrench_error: np.ndarray = field(repr=False)


def _read_extension(urdf: Path) -> tuple[list[PlantJet], list[str], np.ndarray]:
    root = ET.parse(str(urdf)).getroot()
    ext = root.find("jetcub")
    if ext is None:
        raise ValueError(f"{urdf}: no <jetcub> element; expected a URDF generated by jetcub")
    jets = [
        PlantJet(e.get("name"), e.get("link"), np.array([float(x) for x in e.get("axis").split()]),
                 float(e.get("T_min")), float(e.get("T_max")), float(e.get("rate_max")))
        for e in ext.findall("jet")
    ]
    homes = ext.findall("home")
    return jets, [e.get("joint") for e in homes], np.array([float(e.get("position")) for e in homes])


def _exp_so3(r: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    theta = math.sqrt(r @ r)
    K = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (math.sin(theta) / theta) * K + ((1 - math.cos(theta)) / theta**2) * K @ K


def _log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (inverse of :func:`_exp_so3`)."""
    c = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    theta = math.acos(c)
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return w * (1.0 + theta**2 / 6.0)
    if math.pi - theta < 1e-4:  # near π: axis from the symmetric part (1 − c) a aᵀ
        S = 0.5 * (R + R.T) - c * np.eye(3)
        i = int(np.argmax(np.diag(S)))
        a = S[:, i] / math.sqrt(S[i, i] * (1.0 - c))
        return theta * (a if a @ w >= 0 else -a)
    return (theta / math.sin(theta)) * w


def _check_vector(name: str, v, size: int) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"plant input '{name}': shape {arr.shape}; expected ({size},)")
    if not math.isfinite(arr.dot(arr)):  # a finite v·v means every element is finite
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"plant input '{name}': element {i} = {float(arr[i])!r}; expected finite numbers")
    return arr


try:  # the ufunc that np.clip calls (np.clip adds ~1.5 µs of Python per call); same numbers
    _clip = np._core.umath.clip
except AttributeError:  # pragma: no cover - other numpy layouts
    _clip = np.clip


class JetPlant:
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

    def __init__(self, urdf: str | Path, config: PlantConfig | None = None):
        urdf = Path(urdf)
        if not urdf.is_file():
            raise ValueError(f"JetPlant: urdf = '{urdf}' does not exist; expected a jetcub URDF file")
        self.config = config or PlantConfig()
        self.jets, self.joint_names, self.home = _read_extension(urdf)
        self.n, self.m = len(self.joint_names), len(self.jets)
        loader = dart.utils.DartLoader()
        opts = dart.utils.DartLoaderOptions()
        opts.mDefaultRootJointType = dart.utils.DartLoaderRootJointType.FLOATING
        loader.setOptions(opts)
        skel = loader.parseSkeleton(str(urdf))
        if skel is None:
            raise ValueError(f"JetPlant: DART could not parse '{urdf}'")
        self.skel = skel
        self.world = dart.simulation.World()
        self.world.setGravity([0.0, 0.0, -GRAVITY])
        self.world.setTimeStep(self.config.dt)
        self.world.addSkeleton(skel)
        self.mass = float(skel.getMass())
        dof_names = [skel.getDof(i).getName() for i in range(skel.getNumDofs())]
        missing = [n for n in self.joint_names if n not in dof_names]
        if missing:
            raise ValueError(f"{urdf}: joints {missing} of <jetcub> are not DART dofs")
        #: DART dof index of each controlled joint (CONTROLLED order)
        self.dof = np.array([dof_names.index(n) for n in self.joint_names])
        if sorted(self.dof.tolist()) != list(range(6, 6 + self.n)):
            raise ValueError(f"{urdf}: DART has dofs {dof_names[6:]} beyond the controlled joints")
        self.s_lower = np.array([skel.getDof(int(i)).getPositionLowerLimit() for i in self.dof])
        self.s_upper = np.array([skel.getDof(int(i)).getPositionUpperLimit() for i in self.dof])
        self._jet_bodies = []
        for jet in self.jets:
            body = skel.getBodyNode(jet.link)
            if body is None:
                raise ValueError(f"{urdf}: jet '{jet.name}' link '{jet.link}' is not a DART body")
            self._jet_bodies.append(body)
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
        self._setup_imperfections()
        self.reset()

    def _setup_imperfections(self) -> None:
        """Constants of the jet model and the faults of ``config`` (module docstring, 4a-4d)."""
        cfg, dt = self.config, self.config.dt
        self._engine = cfg.jet_imperfect  # False: advance runs the perfect plant's code only
        self._plan = self._plan_engine if self._engine else self._plan_thrusts
        self._lag_a = math.exp(-dt / cfg.thrust_tau) if cfg.thrust_tau > 0 else None  # 4a, first order
        self._second = None
        if cfg.thrust_omega_n > 0:  # 4a, second order: x = (y, ẏ), x_{k+1} = Φ x_k + Γ T_cmd
            w, z = cfg.thrust_omega_n, cfg.thrust_zeta
            E = _expm(np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * z * w, w * w], [0.0, 0.0, 0.0]]) * dt)
            self._second = tuple(float(v) for v in (E[0, 0], E[0, 1], E[1, 0], E[1, 1], E[0, 2], E[1, 2]))
        self._rate_dt = cfg.thrust_rate_limit * dt  # 4b [N per step], 0: none
        phi = math.exp(-2.0 * math.pi * cfg.thrust_noise_bandwidth * dt)  # 4d
        self._noise_phi, self._noise_gain = phi, cfg.thrust_noise_std * math.sqrt(1.0 - phi * phi)
        jet_names = [j.name for j in self.jets]
        self._k_jet_fault = None
        if cfg.fault_jet:
            if cfg.fault_jet not in jet_names:
                raise ValueError(f"PlantConfig: field 'fault_jet' = {cfg.fault_jet!r}; expected '' or one of "
                                 f"{jet_names} (the URDF's jets)")
            i = jet_names.index(cfg.fault_jet)
            hi = self._T_max.copy()
            hi[i] = cfg.fault_jet_T_max_fraction * self._T_max[i]
            self._T_lo_fault, self._T_hi_fault = np.minimum(self._T_min, hi), hi
            self._k_jet_fault = _fault_step(cfg.fault_jet_t, dt)
        self._k_joint_fault, self._frozen, self._locked = None, None, False
        if cfg.fault_joint:
            if cfg.fault_joint not in self.joint_names:
                raise ValueError(f"PlantConfig: field 'fault_joint' = {cfg.fault_joint!r}; expected '' or one of "
                                 f"the {self.n} controlled joints {self.joint_names}")
            self._frozen = self.joint_names.index(cfg.fault_joint)
            self._active = np.delete(np.arange(self.n), self._frozen)  # joints eq. (9) drives once frozen
            self._k_joint_fault = _fault_step(cfg.fault_joint_t, dt)

    # --- state ---------------------------------------------------------------------------
    def reset(self, I_p_B=None, I_R_B=None, s=None, I_v_B=None, I_omega_B=None, ds=None, T=None,
              T_cmd=None) -> None:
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
        pos = np.empty(6 + self.n)
        pos[:3] = _log_so3(I_R_B)
        pos[3:6] = I_p_B
        pos[self.dof] = s
        vel = np.empty(6 + self.n)
        vel[:3] = I_omega_B
        vel[3:6] = I_v_B
        vel[self.dof] = ds
        self.skel.setPositions(pos)
        self.skel.setVelocities(vel)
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

    def _set_engine(self, T_cmd: np.ndarray) -> None:
        """Jet model at rest: command T_cmd [N], response y = T clipped to the bounds of t = 0."""
        self._T_cmd = T_cmd
        lo, hi = self._bounds_at(0)
        self.T = _clip(self.T, lo, hi)
        self._y, self._yd, self._noise = self.T.copy(), np.zeros(self.m), np.zeros(self.m)
        self._rng = np.random.default_rng(self.config.seed)

    @property
    def T_cmd(self) -> np.ndarray:
        """Commanded thrusts (m,) [N]: step 4's integral of u1; the actual ``T`` without a jet imperfection."""
        return self._T_cmd if self._engine else self.T

    def _bounds_at(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (T_lo, T_hi) (m,) [N] of the actual thrust in the state after k physics steps."""
        if self._k_jet_fault is not None and k >= self._k_jet_fault:
            return self._T_lo_fault, self._T_hi_fault
        return self._T_min, self._T_max

    def thrust_bounds(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (T_lo, T_hi) (m,) [N] of the actual thrust at time t [s] (default: now): the URDF's
        [T_min, T_max], after a jet fault the reduced ones (copies)."""
        k = self.steps if t is None else _fault_step(t, self.config.dt)
        lo, hi = self._bounds_at(k)
        return lo.copy(), hi.copy()

    def _sync_joint_fault(self) -> None:
        """Lock the faulty joint in DART from step k_f on (and unlock it before: reset, FMU restore)."""
        locked = self.steps >= self._k_joint_fault
        if locked != self._locked:
            joint = self.skel.getJoint(self.joint_names[self._frozen])
            joint.setActuatorType(dart.dynamics.ActuatorType.LOCKED if locked else self._actuator)
            self._locked = locked

    def imperfection_state(self) -> dict:
        """What the imperfections add to the state (JSON-able): the actual-thrust counters and,
        with a jet imperfection, T_cmd, y, ẏ, the noise n and the noise generator's state."""
        out = {"thrust_rate_limit_count": self.thrust_rate_limit_count.tolist(),
               "thrust_bound_clip_count": self.thrust_bound_clip_count.tolist()}
        if self._engine:
            out.update(T_cmd=self._T_cmd.tolist(), y=self._y.tolist(), yd=self._yd.tolist(),
                       noise=self._noise.tolist(), rng=self._rng.bit_generator.state)
        return out

    def set_imperfection_state(self, state: dict) -> None:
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
    def advance(self, u1, u2, n_steps: int = 1) -> None:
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

    def _plan_thrusts(self, rate: np.ndarray, n: int) -> _ThrustBlock:
        """Steps 1 and 4 for a whole call: T_k (k = 0..n) of T_{k+1} = clip(T_k + rate dt, T_min, T_max)
        [N], bit for bit as step by step, the jet forces a_k T_k [N] of each step (jet frame) and
        the clip events.

        If one update leaves T unchanged (rate 0, or every moving jet held at its bound), T is a
        fixed point for the whole call. Else a running sum (np.add.accumulate adds in sequence,
        as the recursion does) then a clip gives a candidate sequence, accepted only if one
        recursion step from each T_k gives T_{k+1} with the same bits (so it is the recursion's
        own result); otherwise the recursion runs step by step.
        """
        dT = rate * self.config.dt  # [N] per step
        lo, hi = self._T_min, self._T_max
        T0 = self.T.copy()
        unclipped = T0 + dT
        T1 = _clip(unclipped, lo, hi)
        if T1.tobytes() == T0.tobytes():
            F = self._axes * T0[:, None]  # a_k T_k, the product the per-step code computed
            clip = None if T1.tobytes() == unclipped.tobytes() else T1 - unclipped  # the same every step
            return _ThrustBlock(T0, None, [F] * n, clip)
        seq = np.empty((n + 1, self.m))
        seq[0] = T0
        seq[1:] = dT
        np.add.accumulate(seq, axis=0, out=seq)
        after = seq[1:]  # T_1 .. T_n
        _clip(after, lo, hi, out=after)
        unclipped = seq[:-1] + dT
        clipped = _clip(unclipped, lo, hi)
        if clipped.tobytes() != after.tobytes():  # not the recursion's numbers: step by step
            for k in range(n):
                seq[k + 1] = _clip(seq[k] + dT, lo, hi)
            unclipped, clipped = seq[:-1] + dT, after
        clip = None if clipped.tobytes() == unclipped.tobytes() else clipped - unclipped
        F = self._axes_row * seq[:-1, :, None]  # (n, m, 3): a_k T_k of every step, elementwise
        return _ThrustBlock(T0, seq, F, clip)

    def _plan_engine(self, rate: np.ndarray, n: int) -> _EngineBlock:
        """Steps 1 and 4 with a jet imperfection, step by step: the command recursion of step 4
        (the same update as :meth:`_plan_thrusts`), then 4a-4d per jet; the forces use the actual
        thrusts. The noise draws of the block are made at once (the same numbers as one draw per
        step: numpy's Generator fills arrays in sequence)."""
        m, lo_c, hi_c = self.m, self._T_min, self._T_max
        dT = rate * self.config.dt
        cmd, y, yd, nz, T = (np.empty((n + 1, m)) for _ in range(5))
        cmd[0], y[0], yd[0], nz[0], T[0] = self._T_cmd, self._y, self._yd, self._noise, self.T
        clip = np.empty((n, m))
        rate_hit = np.zeros((n, m), dtype=bool)
        bound_hit = np.zeros((n, m), dtype=bool)
        noisy = self.config.thrust_noise_std > 0
        rng_state = None
        if noisy:
            rng_state = self._rng.bit_generator.state
            w = self._rng.standard_normal((n, m)) * self._noise_gain
        a, second, R = self._lag_a, self._second, self._rate_dt
        R_rate = self.config.thrust_rate_limit
        k0 = self.steps
        for k in range(n):
            unclipped = cmd[k] + dT  # 4. the command, as without imperfections
            c = _clip(unclipped, lo_c, hi_c)
            cmd[k + 1] = c
            clip[k] = c - unclipped
            yk = y[k]
            yd1 = yd[k]
            if a is not None:  # 4a. first-order lag, exact for c held over the step
                y1 = c + a * (yk - c)
            elif second is not None:  # 4a. second order, exact for c held over the step
                p00, p01, p10, p11, g0, g1 = second
                y1 = p00 * yk + p01 * yd1 + g0 * c
                yd1 = p10 * yk + p11 * yd1 + g1 * c
            else:
                y1 = c
            if R > 0:  # 4b. rate limit of the actual thrust
                d = y1 - yk
                hit = np.abs(d) > R
                if hit.any():
                    y1 = np.where(hit, yk + np.copysign(R, d), y1)
                    rate_hit[k] = hit
                if second is not None:
                    yd1 = _clip(yd1, -R_rate, R_rate)
            lo, hi = self._bounds_at(k0 + k + 1)  # 4c. bounds (reduced after a jet fault)
            yc = _clip(y1, lo, hi)
            hit = yc != y1
            if second is not None:
                yd1 = np.where(hit, 0.0, yd1)
            y[k + 1], yd[k + 1] = yc, yd1
            if noisy:  # 4d. relative band-limited noise
                nz[k + 1] = self._noise_phi * nz[k] + w[k]
                Tn = yc * (1.0 + nz[k + 1])
                T[k + 1] = _clip(Tn, lo, hi)
                hit = hit | (T[k + 1] != Tn)
            else:
                nz[k + 1] = nz[k]
                T[k + 1] = yc
            bound_hit[k] = hit
        F = self._axes_row * T[:-1, :, None]  # (n, m, 3): a_k T_k, actual thrusts
        return _EngineBlock(F, cmd, y, yd, nz, T, clip, rate_hit, bound_hit, rng_state)

    def _may_reach_limit(self, u2: np.ndarray, n: int) -> np.ndarray:
        """Joints (bool, CONTROLLED order) that might come within one step of u2 of a position
        limit during n steps from the current s [rad]: distance to the nearer limit,
        (s_upper − s_lower)/2 − |s − (s_lower + s_upper)/2|, <= the travel n dt |u2| [rad] with
        the _TRAVEL_* margins (which also cover the rounding of this test, ~1e-16 rad)."""
        s = self.skel.getPositions()[self.dof]
        travel = (n * self.config.dt * (1.0 + _TRAVEL_REL)) * np.abs(u2) + (_TRAVEL_ABS + n * _TRAVEL_ABS_PER_STEP)
        return np.abs(s - self._s_mid) + travel >= self._s_half

    def _run_ideal(self, forces: list | np.ndarray, u2: np.ndarray) -> int:
        """Steps 1-3 with VELOCITY actuators, one step per entry of ``forces`` (the (m, 3) jet
        forces of the step). Returns the number of steps that did not diverge.

        ``world.step(False)`` keeps the jet forces and joint commands for the next step, so
        they are only set when they change: the jet wrench, given with the force and the offset
        in the body frame, is stored as is (it does not depend on the pose), and a body cleared
        then added to holds the same bits as after world.step()'s clear. The call's last step
        (or a diverged one) clears forces and commands as ``world.step()`` does. The joint forces
        that ``world.step()`` also clears are not inputs here: DART overwrites them with its
        inverse dynamics for VELOCITY joints, and sets the base FreeJoint's (FORCE actuator)
        from its command, which is 0.
        """
        n, dt, skel, cmd, dof = len(forces), self.config.dt, self.skel, self._cmd, self.dof
        # 2. a joint that cannot reach a limit keeps u2_i: (s_lower − s)/dt < u2_i < (s_upper − s)/dt
        #    holds at every step, where clip(u2_i, ...) returns u2_i itself
        cmd[dof] = u2
        limited = None
        near = self._may_reach_limit(u2, n)
        if near.any():
            r = np.flatnonzero(near)
            limited = (dof[r], u2[r], self.s_lower[r], self.s_upper[r], r)
        set_commands, step, get_positions = skel.setCommands, self.world.step, skel.getPositions
        get_velocities, jets, z = skel.getVelocities, self._jet_calls, self._zero3
        lim2 = DIVERGED_VELOCITY * DIVERGED_VELOCITY
        set_commands(cmd)
        last, F_prev = n - 1, None
        for k, F in enumerate(forces):
            if F is not F_prev:  # 1. jets, in the jet frame
                for (clear, add), F_j in zip(jets, F):
                    clear()
                    add(F_j, z, True, True)
                F_prev = F
            if limited is not None:  # 2. joints near a limit, clipped at this step's s
                d_r, u_r, lo_r, hi_r, r = limited
                c = _limit_velocity(u_r, get_positions()[d_r], lo_r, hi_r, dt)
                cmd[d_r] = c
                set_commands(cmd)
                self._count_joint_clips(c - u_r, r)
            step(k == last)  # 3.
            v = get_velocities()
            # v·v < D² implies every |v_i| < D and finite (squares are >= 0, rounding is
            # monotone); only otherwise the exact test
            if not (v.dot(v) < lim2) and _diverged(v):
                if k != last:  # what world.step() would have cleared
                    skel.clearInternalForces()
                    skel.clearExternalForces()
                    skel.resetCommands()
                self.steps += k + 1
                return k
        self.steps += n
        return n

    def _run_torque(self, forces: list | np.ndarray, u2: np.ndarray) -> int:
        """Steps 1-3 with eq. (9) torques (see :meth:`_run_ideal`); ``world.step()`` every step."""
        step, get_velocities, jets, z = self.world.step, self.skel.getVelocities, self._jet_calls, self._zero3
        lim2 = DIVERGED_VELOCITY * DIVERGED_VELOCITY
        for k, F in enumerate(forces):
            for (_, add), F_j in zip(jets, F):
                add(F_j, z, True, True)
            self._apply_torques(u2)
            step()
            v = get_velocities()
            if not (v.dot(v) < lim2) and _diverged(v):
                self.steps += k + 1
                return k
        self.steps += len(forces)
        return len(forces)

    def _count_joint_clips(self, d: np.ndarray, idx=slice(None)) -> None:
        """Joint clip counters for one step: d = clipped − u2 [rad/s] of the joints ``idx``."""
        if d.any():
            self.joint_clip_count[idx] += d != 0
            self.joint_clip_max[idx] = np.maximum(self.joint_clip_max[idx], np.abs(d))

    def _joint_limited(self, u2: np.ndarray) -> np.ndarray:
        """u2 reduced so that one step of it keeps every joint within its limits (counted)."""
        ds_star = _limit_velocity(u2, self.skel.getPositions()[self.dof], self.s_lower, self.s_upper, self.config.dt)
        self._count_joint_clips(ds_star - u2)
        return ds_star

    def _apply_torques(self, u2: np.ndarray) -> None:
        """Eq. (9) with DART's own M, b = C ν + G and jet generalized forces f (DART coordinates;
        the joint block of the Schur complement does not depend on the base coordinates)."""
        skel, dof, cfg = self.skel, self.dof, self.config
        ds_star = self._joint_limited(u2)
        if self._locked:
            return self._apply_torques_frozen(ds_star)
        M = skel.getMassMatrix()
        b = skel.getCoriolisAndGravityForces()
        f = skel.getExternalForces()
        M_B, M_Bs = M[:6, :6], M[:6][:, dof]
        M_s = M[np.ix_(dof, dof)]
        X = np.linalg.solve(M_B, np.column_stack([M_Bs, f[:6] - b[:6]]))
        # (8) M̄_s = M_s − M_Bsᵀ M_B⁻¹ M_Bs,  b̄ = b_s − f_s + M_Bsᵀ M_B⁻¹ (f_B − b_B)
        M_bar = M_s - M_Bs.T @ X[:, :-1]
        b_bar = b[dof] - f[dof] + M_Bs.T @ X[:, -1]
        e = skel.getVelocities()[dof] - ds_star
        # (9) τ = b̄ − M̄_s (K_P^s (ṡ − ṡ*) + K_I^s ∫(ṡ − ṡ*))
        tau = b_bar - M_bar @ (cfg.K_P_s * e + cfg.K_I_s * self.z_s)
        self.z_s += e * cfg.dt
        self._cmd[dof] = tau
        skel.setForces(self._cmd)

    def _apply_torques_frozen(self, ds_star: np.ndarray) -> None:
        """Eq. (9) on the joints that are not frozen: DART holds the locked joint (q̈ = 0 there), so
        the base and the other joints obey the rows and columns of M, b, f without it; the frozen
        joint gets no torque and its eq. (9) integral stops."""
        skel, cfg, act = self.skel, self.config, self._active
        d = self.dof[act]
        M = skel.getMassMatrix()
        b = skel.getCoriolisAndGravityForces()
        f = skel.getExternalForces()
        M_B, M_Bs = M[:6, :6], M[:6][:, d]
        X = np.linalg.solve(M_B, np.column_stack([M_Bs, f[:6] - b[:6]]))
        M_bar = M[np.ix_(d, d)] - M_Bs.T @ X[:, :-1]  # (8) without the frozen joint
        b_bar = b[d] - f[d] + M_Bs.T @ X[:, -1]
        e = skel.getVelocities()[d] - ds_star[act]
        tau = b_bar - M_bar @ (cfg.K_P_s * e + cfg.K_I_s * self.z_s[act])  # (9)
        self.z_s[act] += e * cfg.dt
        self._cmd[d] = tau
        self._cmd[self.dof[self._frozen]] = 0.0
        skel.setForces(self._cmd)

    # --- quantities computed by DART (used as oracle and by the trim) ----------------------
    def com(self) -> np.ndarray:
        """I_p_G [m]."""
        return np.asarray(self.skel.getCOM())

    def com_velocity(self) -> np.ndarray:
        """I_v_G [m/s]."""
        return np.asarray(self.skel.getCOMLinearVelocity())

    def centroidal_momentum(self) -> np.ndarray:
        """^{G[I]}h (6,) [kg m/s; kg m²/s] summed over DART's bodies, about the CoM, inertial axes."""
        p_G = self.com()
        h = np.zeros(6)
        for i in range(self.skel.getNumBodyNodes()):
            body = self.skel.getBodyNode(i)
            mass = body.getMass()
            X = body.getWorldTransform().matrix()
            R = X[:3, :3]
            c = X[:3, :3] @ body.getLocalCOM() + X[:3, 3]
            v_c = np.asarray(body.getCOMLinearVelocity())
            omega = np.asarray(body.getAngularVelocity())
            I_c = R @ body.getInertia().getMoment() @ R.T
            h[:3] += mass * v_c
            h[3:] += np.cross(c - p_G, mass * v_c) + I_c @ omega
        return h

    def jet_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Jet application points I_p_k (m, 3) [m] and unit thrust directions l_k (m, 3), from DART."""
        p = np.empty((self.m, 3))
        l = np.empty((self.m, 3))
        for k, (body, axis) in enumerate(zip(self._jet_bodies, self._axes)):
            X = body.getWorldTransform().matrix()
            p[k] = X[:3, 3]
            l[k] = X[:3, :3] @ axis
        return p, l

    def link_names(self) -> tuple[list[str], list[str | None]]:
        """DART body names and each body's parent body name (None for the root)."""
        names, parents = [], []
        for i in range(self.skel.getNumBodyNodes()):
            body = self.skel.getBodyNode(i)
            parent = body.getParentBodyNode()
            names.append(body.getName())
            parents.append(None if parent is None else parent.getName())
        return names, parents

    def link_transforms(self) -> np.ndarray:
        """^I X_L (n_bodies, 4, 4): world pose of every DART body frame (order of ``link_names``)."""
        return np.array([self.skel.getBodyNode(i).getWorldTransform().matrix()
                         for i in range(self.skel.getNumBodyNodes())])

    def thrust_matrix(self) -> np.ndarray:
        """A(q) (6, m) of eq. (2) from DART's kinematics: columns [l_k; (I_p_k − I_p_G) × l_k]."""
        p, l = self.jet_frames()
        return np.vstack([l.T, np.cross(p - self.com(), l).T])

    def trim(self, I_p_B=None, I_R_B=None, s=None, I_v_B=None, I_omega_B=None, ds=None) -> Trim:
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


class _ThrustBlock:
    """The thrusts of one ``advance`` call of n steps (see JetPlant._plan_thrusts).

    T0 (m,) [N] at the start; seq (n+1, m) [N]: T_k before step k+1, or None when T stays T0;
    forces: per step the (m, 3) jet forces [N] in the jet frames (a list of one shared array when
    T stays T0, else an (n, m, 3) array); clip [N]: clipped − unclipped of each step's update,
    (n, m), or (m,) when the same at every step, or None when no update changed a thrust.
    """

    __slots__ = ("T0", "seq", "forces", "clip")

    def __init__(self, T0: np.ndarray, seq: np.ndarray | None, forces: list | np.ndarray, clip: np.ndarray | None):
        self.T0, self.seq, self.forces, self.clip = T0, seq, forces, clip

    def commit(self, plant: JetPlant, k: int) -> None:
        """Set the plant's T and thrust clip counters to those after the first k updates."""
        plant.T[:] = self.T0 if self.seq is None else self.seq[k]
        if self.clip is None or k == 0:
            return
        if self.seq is None:
            plant.thrust_clip_count += k * (self.clip != 0)
            plant.thrust_clip_max = np.maximum(plant.thrust_clip_max, np.abs(self.clip))
        else:
            d = self.clip[:k]
            plant.thrust_clip_count += np.count_nonzero(d, axis=0)
            plant.thrust_clip_max = np.maximum(plant.thrust_clip_max, np.abs(d).max(axis=0))


class _EngineBlock:
    """The thrusts of one ``advance`` call of n steps with a jet imperfection (JetPlant._plan_engine).

    forces (n, m, 3) [N] in the jet frames; per state k = 0..n, (n+1, m): cmd = T_cmd [N], y [N],
    yd = ẏ [N/s], noise n [1], T [N]; per update, (n, m): clip = clipped − unclipped command [N],
    rate_hit / bound_hit (bool) for the actual-thrust counters; rng_state: the noise generator's
    state before the block's draws (None without noise).
    """

    __slots__ = ("T", "bound_hit", "clip", "cmd", "forces", "noise", "rate_hit", "rng_state", "y", "yd")

    def __init__(self, forces, cmd, y, yd, noise, T, clip, rate_hit, bound_hit, rng_state):
        self.forces, self.cmd, self.y, self.yd, self.noise, self.T = forces, cmd, y, yd, noise, T
        self.clip, self.rate_hit, self.bound_hit, self.rng_state = clip, rate_hit, bound_hit, rng_state

    def commit(self, plant: JetPlant, k: int) -> None:
        """Set the plant's jet state and counters to those after the first k updates (the noise
        generator then stands after the first k draws)."""
        plant._T_cmd, plant._y, plant._yd = self.cmd[k].copy(), self.y[k].copy(), self.yd[k].copy()
        plant._noise = self.noise[k].copy()
        plant.T[:] = self.T[k]
        if self.rng_state is not None and k < len(self.clip):
            plant._rng.bit_generator.state = self.rng_state
            plant._rng.standard_normal((k, plant.m))
        if k == 0:
            return
        d = self.clip[:k]
        if d.any():
            plant.thrust_clip_count += np.count_nonzero(d, axis=0)
            plant.thrust_clip_max = np.maximum(plant.thrust_clip_max, np.abs(d).max(axis=0))
        plant.thrust_rate_limit_count += self.rate_hit[:k].sum(axis=0)
        plant.thrust_bound_clip_count += self.bound_hit[:k].sum(axis=0)


def _fault_step(t: float, dt: float) -> int:
    """First physics step k (0-based) whose start time k dt is >= t [s] (within 1e-9 dt)."""
    return max(0, math.ceil(t / dt - 1e-9))


def _expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring with an 18-term Taylor series
    (relative error ~1e-16 after scaling |M| below 1/2)."""
    norm = float(np.abs(M).sum(axis=1).max())
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    A = M / (2.0 ** s)
    E, term = np.eye(len(M)), np.eye(len(M))
    for i in range(1, 19):
        term = term @ A / i
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def _limit_velocity(u: np.ndarray, s: np.ndarray, lo: np.ndarray, hi: np.ndarray, dt: float) -> np.ndarray:
    """Joint velocities u [rad/s] clipped so that one step of dt [s] from s [rad] stays within
    [lo, hi]; a joint already beyond a limit may only move back."""
    return _clip(u, np.minimum(0.0, (lo - s) / dt), np.maximum(0.0, (hi - s) / dt))


def _diverged(v: np.ndarray) -> bool:
    """DART's generalized velocities v are non-finite or some |v_i| >= DIVERGED_VELOCITY."""
    return not (np.all(np.isfinite(v)) and np.abs(v).max() < DIVERGED_VELOCITY)


def bounded_least_squares(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin |A x − b| s.t. lo <= x <= hi, exactly, by enumerating active sets (small x only).

    For each assignment of every variable to {free, at lo, at hi}, the free ones solve the
    reduced unconstrained problem; the best feasible candidate is the optimum (the problem is
    convex and its minimiser is one of the candidates).
    """
    m = A.shape[1]
    best, best_cost = None, math.inf
    for assign in product((0, 1, 2), repeat=m):
        x = np.where(np.array(assign) == 1, lo, hi).astype(float)
        free = np.array([a == 0 for a in assign])
        if free.any():
            rhs = b - A[:, ~free] @ x[~free]
            x[free] = np.linalg.lstsq(A[:, free], rhs, rcond=None)[0]
            if np.any(x < lo - 1e-12) or np.any(x > hi + 1e-12):
                continue
        cost = float(np.sum((A @ x - b) ** 2))
        if cost < best_cost - 1e-15:
            best, best_cost = np.clip(x, lo, hi), cost
    return best
