"""The jets' thrust in :class:`plant.dart_plant.JetPlant`: steps 1 and 4 of that module's model (the jet
forces, the commanded thrust T_cmd) and, with a jet imperfection, 4a-4d (engine response, rate
limit, bounds and jet fault, noise) from T_cmd to the actual thrust T.

u1 is constant over an ``advance`` call, so the thrusts of the whole call are planned at once
(:meth:`_Thrust._plan_thrusts`: a running sum checked against the recursion, bit for bit;
:meth:`_Thrust._plan_engine`: the recursion step by step). A plan is a block (:class:`_ThrustBlock`,
:class:`_EngineBlock`) that the plant commits once DART has run the call's steps, up to the first
diverged one. numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .dart_plant import JetPlant, PlantConfig
    from .skeleton import PlantJet

try:  # the ufunc that np.clip calls (np.clip adds ~1.5 µs of Python per call); same numbers
    _clip = np._core.umath.clip  # type: ignore[attr-defined]
except AttributeError:  # pragma: no cover - other numpy layouts
    _clip = np.clip


class _Thrust:
    """The thrust half of :class:`plant.dart_plant.JetPlant` (a mixin; the plant's attributes it uses are
    declared below, set by ``JetPlant.__init__`` and ``reset``)."""

    config: PlantConfig
    jets: list[PlantJet]
    m: int
    steps: int
    T: np.ndarray  # (m,) actual thrusts [N]
    _T_min: np.ndarray  # (m,) the URDF's bounds [N]
    _T_max: np.ndarray
    _axes: np.ndarray  # (m, 3) unit thrust directions a_k in the jet frames
    _axes_row: np.ndarray  # (1, m, 3)
    # the jet model's constants (_setup_jet_model) and state (_set_engine, the blocks' commit)
    _engine: bool
    _plan: Callable[[np.ndarray, int], _ThrustBlock | _EngineBlock]
    _lag_a: float | None
    _second: tuple[float, ...] | None
    _rate_dt: float
    _noise_phi: float
    _noise_gain: float
    _k_jet_fault: int | None
    _T_lo_fault: np.ndarray
    _T_hi_fault: np.ndarray
    _T_cmd: np.ndarray
    _y: np.ndarray
    _yd: np.ndarray
    _noise: np.ndarray
    _rng: np.random.Generator

    def _setup_jet_model(self) -> None:
        """Constants of the jet model and the jet fault of ``config`` (plant.dart_plant's model, 4a-4d)."""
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

    def __init__(self, forces: np.ndarray, cmd: np.ndarray, y: np.ndarray, yd: np.ndarray, noise: np.ndarray,
                 T: np.ndarray, clip: np.ndarray, rate_hit: np.ndarray, bound_hit: np.ndarray,
                 rng_state: Mapping[str, Any] | None):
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

