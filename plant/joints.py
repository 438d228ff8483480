"""The joints of :class:`plant.dart_plant.JetPlant` and DART's step: steps 2 and 3 of that module's
model (joint commands in ``ideal`` or ``torque`` mode, clipped at the position limits; the joint
fault; one DART step and the divergence test), run over the planned jet forces of a call.

In ``ideal`` mode a joint that cannot reach a limit during the call keeps u2 exactly (only joints
that may reach one are clipped step by step), and DART keeps the jet forces and joint commands
from step to step (``world.step(False)``), so they are only set when they change; the call's last
step clears them as ``world.step()`` does. The divergence test is one dot product per step.
dartpy and numpy only.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import dartpy as dart
import numpy as np

from .thrust import _clip, _fault_step

if TYPE_CHECKING:
    from .dart_plant import PlantConfig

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


class _JointDrive:
    """The joint half of :class:`plant.dart_plant.JetPlant` and its DART step (a mixin; the plant's
    attributes it uses are declared below, set by ``JetPlant.__init__`` and ``reset``)."""

    config: PlantConfig
    n: int
    joint_names: list[str]
    skel: Any  # dartpy Skeleton
    world: Any  # dartpy World
    dof: np.ndarray  # DART dof index of each controlled joint (CONTROLLED order)
    s_lower: np.ndarray
    s_upper: np.ndarray
    steps: int
    z_s: np.ndarray
    joint_clip_count: np.ndarray
    joint_clip_max: np.ndarray
    _s_mid: np.ndarray
    _s_half: np.ndarray
    _cmd: np.ndarray
    _jet_calls: list[tuple[Callable[[], None], Callable[..., None]]]
    _zero3: np.ndarray
    _actuator: Any  # dartpy ActuatorType of the controlled joints
    # the joint fault (_setup_joint_fault)
    _k_joint_fault: int | None
    _frozen: int | None
    _locked: bool
    _active: np.ndarray

    def _setup_joint_fault(self) -> None:
        """The joint fault of ``config``: the frozen joint, the joints eq. (9) drives once it is frozen."""
        cfg, dt = self.config, self.config.dt
        self._k_joint_fault, self._frozen, self._locked = None, None, False
        if cfg.fault_joint:
            if cfg.fault_joint not in self.joint_names:
                raise ValueError(f"PlantConfig: field 'fault_joint' = {cfg.fault_joint!r}; expected '' or one of "
                                 f"the {self.n} controlled joints {self.joint_names}")
            self._frozen = self.joint_names.index(cfg.fault_joint)
            self._active = np.delete(np.arange(self.n), self._frozen)  # joints eq. (9) drives once frozen
            self._k_joint_fault = _fault_step(cfg.fault_joint_t, dt)

    def _sync_joint_fault(self) -> None:
        """Lock the faulty joint in DART from step k_f on (and unlock it before: reset, FMU restore)."""
        assert self._k_joint_fault is not None and self._frozen is not None  # called with a joint fault only
        locked = self.steps >= self._k_joint_fault
        if locked != self._locked:
            joint = self.skel.getJoint(self.joint_names[self._frozen])
            joint.setActuatorType(dart.dynamics.ActuatorType.LOCKED if locked else self._actuator)
            self._locked = locked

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


def _limit_velocity(u: np.ndarray, s: np.ndarray, lo: np.ndarray, hi: np.ndarray, dt: float) -> np.ndarray:
    """Joint velocities u [rad/s] clipped so that one step of dt [s] from s [rad] stays within
    [lo, hi]; a joint already beyond a limit may only move back."""
    return _clip(u, np.minimum(0.0, (lo - s) / dt), np.maximum(0.0, (hi - s) / dt))


def _diverged(v: np.ndarray) -> bool:
    """DART's generalized velocities v are non-finite or some |v_i| >= DIVERGED_VELOCITY."""
    return not (np.all(np.isfinite(v)) and np.abs(v).max() < DIVERGED_VELOCITY)
