"""The postural reference s_r(t) of eq. (6), scheduled on the reference pitch (our choice: the
paper's s_r is constant). Shared by the in-process loop (verification/) and the controller FMU.

For a scenario that starts away from level (task2 goes from pitch −60° to 0; task3 stays at
−60°), s_r blends the trimmed hover posture at the start pitch θ0 and the home posture at pitch
0, linearly in the reference pitch clipped to [min(θ0, 0), max(θ0, 0)]:

    w = clip(θ_ref / θ0, 0, 1),   s_r = w s_start + (1 − w) s_home                    [rad]

:meth:`PostureSchedule.jets` also gives ṡ_r, s̈_r, s⃛_r from the pitch's time derivatives
(exact: the blend is linear in θ_ref), which the task-based law's posture-momentum
feedforward (ControllerParams.posture_momentum_ff) needs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class PostureSchedule:
    """s_r(θ_ref): s_start [rad] at the start pitch θ0 [rad], s_home [rad] at pitch 0."""

    def __init__(self, s_start: np.ndarray, pitch_start: float, s_home: np.ndarray):
        self.s_start, self.pitch0, self.s_home = np.asarray(s_start), float(pitch_start), np.asarray(s_home)

    def __call__(self, pitch: float) -> np.ndarray:
        """s_r [rad] at the reference pitch [rad]."""
        if abs(self.pitch0) < 1e-9:
            return self.s_start
        w = min(max(float(pitch / self.pitch0), 0.0), 1.0)  # 1 at the start pitch, 0 at level (NaN stays NaN)
        return w * self.s_start + (1.0 - w) * self.s_home

    def jets(self, pitch_d: Sequence[float] | np.ndarray) -> tuple[np.ndarray, ...]:
        """(s_r, ds_r/dt, d²s_r/dt², d³s_r/dt³) [rad/s^k] from the reference pitch and its first
        three time derivatives ``pitch_d`` [rad/s^k] (rates zero where the blend weight is clipped)."""
        s_r = self(float(pitch_d[0]))
        w = float(pitch_d[0]) / self.pitch0 if abs(self.pitch0) >= 1e-9 else 1.0
        c = (lambda k: float(pitch_d[k]) / self.pitch0) if 0.0 < w < 1.0 else (lambda k: 0.0)
        ds = self.s_start - self.s_home
        return (s_r,) + tuple(c(k) * ds for k in (1, 2, 3))
