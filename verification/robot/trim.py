"""One-off search for the documented home posture (kept so the numbers can be re-derived).

``python -m verification.robot.trim`` prints a posture in which hover is feasible with
``root_link`` level (roll = pitch = 0): the trim residual |A(q) T − m g e3| vanishes, every
thrust axis points mostly upwards and the thrusts sit near chosen fractions of T_max.
The result is pasted into :data:`verification.robot.spec.HOME_POSTURE`.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from controller.model import RobotModel
from verification.robot.spec import CONTROLLED_JOINTS
from verification.robot.urdf import urdf_path

#: Joints the search may move, with the nominal value it is pulled towards [rad].
NOMINAL = {
    "torso_pitch": 0.0,
    "l_shoulder_pitch": -0.35, "r_shoulder_pitch": -0.35,
    "l_shoulder_roll": 0.35, "r_shoulder_roll": 0.35,
    "l_elbow": 0.6, "r_elbow": 0.6,
    "l_hip_pitch": 0.1, "r_hip_pitch": 0.1,
    "l_knee": -0.2, "r_knee": -0.2,
    "l_ankle_pitch": 0.0, "r_ankle_pitch": 0.0,
}
#: Target share of T_max per jet (soft): arms ~50 %, feet ~55 %.
TARGET_SHARE = np.array([0.5, 0.5, 0.55, 0.55])


def search_home(model: RobotModel) -> tuple[dict[str, float], np.ndarray, float]:
    free = list(NOMINAL)
    idx = [model.joint_names.index(n) for n in free]
    nominal = np.array([NOMINAL[n] for n in free])
    T_max = np.array([j.T_max for j in model.jets])
    w_grav = model.gravity_wrench()

    def unpack(x):
        s = np.zeros(model.n)
        s[idx] = x[: len(free)]
        return s, x[len(free):]

    def residual(x):
        s, T = unpack(x)
        k = model.evaluate(np.zeros(3), np.eye(3), s)
        trim = k.A @ T - w_grav
        return np.concatenate([1e3 * trim, 0.5 * (x[: len(free)] - nominal), 0.02 * (T - TARGET_SHARE * T_max)])

    x0 = np.concatenate([nominal, TARGET_SHARE * T_max])
    lo = np.concatenate([model.s_lower[idx] + 0.05, np.zeros(4)])
    hi = np.concatenate([model.s_upper[idx] - 0.05, T_max])
    sol = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    s, T = unpack(sol.x)
    k = model.evaluate(np.zeros(3), np.eye(3), s)
    return {n: float(s[i]) for i, n in enumerate(model.joint_names)}, T, float(np.linalg.norm(k.A @ T - w_grav))


def trim_posture(model: RobotModel, I_R_B: np.ndarray, s0: np.ndarray | None = None,
                 free: list[str] | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """A posture s [rad] and thrusts T [N] that hover at base attitude ``I_R_B``: A(q) T = m g e3.

    Start state of a scenario whose attitude is not the home one (task2/task3 fly at pitch
    −60°, where the home posture's jets cannot balance gravity). The joints in ``free``
    (default: those of :data:`NOMINAL`) move, pulled towards ``s0`` (default: home); the others
    stay at ``s0``. Returns (s, T, residual |A T − m g e3| [N, N m]).
    """
    s0 = model.home.copy() if s0 is None else np.asarray(s0, dtype=float)
    free = list(NOMINAL) if free is None else free
    idx = [model.joint_names.index(n) for n in free]
    T_max = np.array([j.T_max for j in model.jets])
    w_grav = model.gravity_wrench()
    nf = len(idx)

    def unpack(x):
        s = s0.copy()
        s[idx] = x[:nf]
        return s, x[nf:]

    def residual(x):
        s, T = unpack(x)
        k = model.evaluate(np.zeros(3), I_R_B, s)
        return np.concatenate([1e3 * (k.A @ T - w_grav), 0.5 * (x[:nf] - s0[idx]), 0.02 * (T - TARGET_SHARE * T_max)])

    x0 = np.concatenate([np.clip(s0[idx], model.s_lower[idx] + 0.05, model.s_upper[idx] - 0.05), TARGET_SHARE * T_max])
    lo = np.concatenate([model.s_lower[idx] + 0.05, np.zeros(len(T_max))])
    hi = np.concatenate([model.s_upper[idx] - 0.05, T_max])
    sol = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    s, T = unpack(sol.x)
    k = model.evaluate(np.zeros(3), I_R_B, s)
    return s, T, float(np.linalg.norm(k.A @ T - w_grav))


if __name__ == "__main__":
    model = RobotModel(urdf_path())
    home, T, res = search_home(model)
    k = model.evaluate(np.zeros(3), np.eye(3), np.array([home[n] for n in model.joint_names]))
    print("HOME_POSTURE = {")
    for n in CONTROLLED_JOINTS:
        print(f'    "{n}": {round(home[n], 4)!r},')
    print("}")
    print("T =", T, "residual", res, "axis z", k.I_l_jets[:, 2])
