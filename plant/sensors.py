"""What lies between the plant and the controller: measurement delay and noise, command delay.

The loop calls, once per control step k (time t_k = k · period):

    meas = iface.measure(plant.state())     # what the controller sees at t_k
    u1, u2 = controller(meas, ...)
    u1, u2 = iface.actuate(u1, u2)          # what the plant applies over [t_k, t_k+1)
    plant.advance(u1, u2, n_sub)

Both take and give the plant's own types (:class:`plant.dart_plant.PlantState`, arrays), so the
controller side needs no change. Nothing here touches the plant or the controller: the
imperfections of the interface are never inside either.

Measurement, per call (order of the pipeline):

1. sensor freeze: from the first call with ``state.t >= freeze_t`` the sensor returns its last
   reading taken before (the very first reading if it froze at once) and draws no noise;
2. white noise, independent per call and component, with the stated standard deviations (each
   0 = none): the base attitude as a small random rotation in the BODY frame,
   I_R_B_meas = I_R_B exp([δ]×), δ ~ N(0, σ² I₃) [rad] (σ given in degrees); I_p_B [m],
   I_v_B [m/s] and I_omega_B [rad/s] in inertial axes; s [rad], ds [rad/s]; T [N] (absolute);
3. delay: the controller sees the reading of k = ``measurement_delay`` calls earlier (k control
   periods late); during the first k calls, the first reading. ``PlantState.t`` of a returned
   reading is the time it was taken (older than now when delayed or frozen).

Command: with ``command_delay = 1`` the command computed at t_k is applied over
[t_k+1, t_k+2); over the first period the plant gets ``initial_command`` (default zeros: thrust
rates 0, joints at rest).

Randomness: one ``numpy.random.Generator`` from ``seed`` (re-created by :meth:`Interface.reset`);
each noisy reading draws, in this order and only for the fields whose σ > 0, δ (3), I_p_B (3),
I_v_B (3), I_omega_B (3), s (n), ds (n), T (m). Same seed and the same calls: the same numbers.
With every imperfection at zero :meth:`Interface.measure` returns the plant's state object
itself and :meth:`Interface.actuate` its arguments (bit-identical, nothing copied). This module
imports numpy only.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the type only: this module needs numpy alone (no dartpy)
    from .dart_plant import PlantState

#: most control periods a measurement may be late
MAX_MEASUREMENT_DELAY = 3
#: most control periods a command may be late
MAX_COMMAND_DELAY = 1
#: a reading at t >= freeze_t − FREEZE_TOL [s] is frozen (t is a multiple of the physics step)
FREEZE_TOL = 1e-9


def _finite(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@dataclass(frozen=True)
class InterfaceConfig:
    """The imperfections between plant and controller (SI units except the attitude noise in
    degrees). Every default is "none": ``InterfaceConfig()`` passes everything through.

    measurement_delay: control periods k the controller's measurement is late, integer 0..3.
    command_delay:     control periods the command is applied late, integer 0..1.
    attitude_noise_deg: σ [deg] of each body-frame component of the small random rotation δ
                       applied to I_R_B (I_R_B exp([δ]×)), >= 0.
    position_noise:    σ [m] of each inertial component of I_p_B, >= 0.
    velocity_noise:    σ [m/s] of each inertial component of I_v_B, >= 0.
    omega_noise:       σ [rad/s] of each inertial component of I_omega_B, >= 0.
    joint_position_noise: σ [rad] of each joint position s_i, >= 0.
    joint_velocity_noise: σ [rad/s] of each joint velocity ds_i, >= 0.
    thrust_noise:      σ [N] of each measured thrust T_k (absolute), >= 0.
    freeze_t:          time [s] from which the sensor holds its last reading, >= 0, or None
                       (never).
    seed:              seed of the noise's numpy Generator, an integer >= 0.
    """

    measurement_delay: int = 0
    command_delay: int = 0
    attitude_noise_deg: float = 0.0
    position_noise: float = 0.0
    velocity_noise: float = 0.0
    omega_noise: float = 0.0
    joint_position_noise: float = 0.0
    joint_velocity_noise: float = 0.0
    thrust_noise: float = 0.0
    freeze_t: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        def bad(name: str, expected: str) -> ValueError:
            return ValueError(f"InterfaceConfig: field '{name}' = {getattr(self, name)!r}; expected {expected}")

        for name, hi in (("measurement_delay", MAX_MEASUREMENT_DELAY), ("command_delay", MAX_COMMAND_DELAY)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 0 <= v <= hi:
                raise bad(name, f"an integer number of control periods in 0..{hi}")
        for name, unit in (("attitude_noise_deg", "deg"), ("position_noise", "m"), ("velocity_noise", "m/s"),
                           ("omega_noise", "rad/s"), ("joint_position_noise", "rad"),
                           ("joint_velocity_noise", "rad/s"), ("thrust_noise", "N")):
            v = getattr(self, name)
            if not _finite(v) or v < 0:
                raise bad(name, f"a standard deviation: a finite number >= 0 [{unit}]")
        if self.freeze_t is not None and (not _finite(self.freeze_t) or self.freeze_t < 0):
            raise bad("freeze_t", "None (no freeze) or a finite time >= 0 [s]")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise bad("seed", "an integer >= 0")

    @property
    def noisy(self) -> bool:
        """Some measurement noise is on."""
        return any(getattr(self, name) > 0 for name in _NOISE_FIELDS)

    @property
    def perfect(self) -> bool:
        """No imperfection at all: the interface passes plant states and commands through."""
        return self.measurement_delay == 0 and self.command_delay == 0 and not self.noisy and self.freeze_t is None


#: the noise fields, in the order of the draws
_NOISE_FIELDS = ("attitude_noise_deg", "position_noise", "velocity_noise", "omega_noise",
                 "joint_position_noise", "joint_velocity_noise", "thrust_noise")


def small_rotation(delta: np.ndarray) -> np.ndarray:
    """exp([δ]×): rotation matrix of a rotation vector δ [rad] (Rodrigues)."""
    theta = math.sqrt(float(delta @ delta))
    K = np.array([[0.0, -delta[2], delta[1]], [delta[2], 0.0, -delta[0]], [-delta[1], delta[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (math.sin(theta) / theta) * K + ((1.0 - math.cos(theta)) / theta**2) * K @ K


class Interface:
    """The measurement and command path of one closed loop (see the module docstring).

    ``Interface(config)``; per control step ``measure(state) -> PlantState`` then
    ``actuate(u1, u2) -> (u1, u2)``; ``reset()`` returns to the start (empty delay lines, the
    generator re-seeded). ``initial_command``: (u1 [N/s], u2 [rad/s]) applied over the first
    period when ``command_delay = 1`` (default zeros of the first command's shapes).
    """

    def __init__(self, config: InterfaceConfig | None = None,
                 initial_command: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.config = config or InterfaceConfig()
        self._initial_command = initial_command
        self.reset()

    def reset(self) -> None:
        """Back to the start: no reading yet, no command held, generator re-seeded."""
        cfg = self.config
        self.rng = np.random.default_rng(cfg.seed)
        self._readings: deque[PlantState] = deque(maxlen=cfg.measurement_delay + 1)
        self._frozen: PlantState | None = None  # the reading held by a frozen sensor
        self._last: PlantState | None = None  # the latest reading taken before the freeze
        self._held: tuple[np.ndarray, np.ndarray] | None = None  # the command waiting for its period (delay 1)
        self.calls = 0
        self._sigma_att = math.radians(cfg.attitude_noise_deg)
        self._perfect, self._noisy = cfg.perfect, cfg.noisy

    # --- measurement ------------------------------------------------------------------------
    def measure(self, state: PlantState) -> PlantState:
        """The measurement the controller sees now, from the plant's true ``state`` now."""
        cfg = self.config
        self.calls += 1
        if self._perfect:
            return state
        if cfg.freeze_t is not None and state.t >= cfg.freeze_t - FREEZE_TOL:  # 1. frozen sensor
            if self._frozen is None:
                self._frozen = self._last if self._last is not None else self._sensed(state)
            reading = self._frozen
        else:
            reading = self._last = self._sensed(state)  # 2. noise
        if cfg.measurement_delay == 0:
            return reading
        self._readings.append(reading)  # 3. delay: the oldest of the last k + 1 readings
        return self._readings[0]

    def _sensed(self, state: PlantState) -> PlantState:
        """One noisy reading of ``state`` (the object itself without noise)."""
        cfg = self.config
        if not self._noisy:
            return state
        rng, changes = self.rng, {}
        if self._sigma_att > 0:
            changes["I_R_B"] = state.I_R_B @ small_rotation(self._sigma_att * rng.standard_normal(3))
        for name, field_name in (("position_noise", "I_p_B"), ("velocity_noise", "I_v_B"),
                                 ("omega_noise", "I_omega_B"), ("joint_position_noise", "s"),
                                 ("joint_velocity_noise", "ds"), ("thrust_noise", "T")):
            sigma = getattr(cfg, name)
            if sigma > 0:
                x = getattr(state, field_name)
                changes[field_name] = x + sigma * rng.standard_normal(x.shape)
        return replace(state, **changes)

    # --- command ----------------------------------------------------------------------------
    def actuate(self, u1: np.ndarray, u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The command (u1 [N/s], u2 [rad/s]) the plant applies over the coming period, given the
        controller's command (u1, u2) computed now."""
        if self.config.command_delay == 0:
            return u1, u2
        held = self._held
        if held is None:
            held = self._initial_command
            if held is None:
                held = (np.zeros(np.shape(u1)), np.zeros(np.shape(u2)))
        self._held = (np.array(u1, dtype=float), np.array(u2, dtype=float))
        return held
