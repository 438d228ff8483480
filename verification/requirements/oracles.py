"""PLANT-ORACLE as a verdict: DART (plant/) and pinocchio (controller/model.py) are independent
engines; at random states they must agree on CoM, CoM velocity, centroidal momentum, jet frames,
A(q) and the mass matrix (the same comparisons as tests/controller/test_model_oracle_dart.py)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from controller.model import RobotModel
from plant.dart_plant import JetPlant

from verification.requirements.registry import ORACLE_TOL as TOL


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix()


def plant_oracle(urdf, n_states: int, seed: int, model_urdf=None) -> dict:
    """Max abs difference per quantity over ``n_states`` random states (seeded); ``model_urdf``:
    the robot pinocchio loads (default: the same ``urdf`` as DART)."""
    if n_states < 1:
        raise ValueError(f"plant_oracle: n_states = {n_states!r}; expected >= 1")
    rng = np.random.default_rng(seed)
    plant, model = JetPlant(urdf), RobotModel(urdf if model_urdf is None else model_urdf)
    T = np.array([60.0, 75.0, 120.0, 130.0])
    pdata = model.model.createData()
    worst: dict[str, float] = {}
    for _ in range(n_states):
        st = dict(I_p_B=rng.uniform(-2, 2, 3), I_R_B=_random_rotation(rng),
                  s=rng.uniform(model.s_lower + 0.02, model.s_upper - 0.02),
                  I_v_B=rng.standard_normal(3), I_omega_B=rng.standard_normal(3), ds=rng.standard_normal(model.n))
        plant.reset(**st)
        nu = np.concatenate([st["I_v_B"], st["I_omega_B"], st["ds"]])
        k = model.evaluate(st["I_p_B"], st["I_R_B"], st["s"], nu, T)
        p_dart, l_dart = plant.jet_frames()
        h_dart = plant.centroidal_momentum()
        R = st["I_R_B"]
        # DART mass matrix from pinocchio's: M_dart = Tᵀ M_pin T, v_pin = T v_dart (NOTES: the mapping;
        # joints mapped by name)
        P = np.zeros((6 + model.n, 6 + model.n))
        P[:6, :6] = np.eye(6)
        P[6 + model._pin_idx, plant.dof] = 1.0
        Tv = np.zeros((6 + model.n, 6 + model.n))
        Tv[:3, 3:6] = R.T
        Tv[3:6, :3] = R.T
        Tv[6:, 6:] = np.eye(model.n)
        Tm = P @ Tv
        q = model.q_pin(st["I_p_B"], R, st["s"])
        M_pin = pin.crba(model.model, pdata, q).copy()
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        M_dart = plant.skel.getMassMatrix()
        for name, a, b in [
            ("CoM [m]", k.I_p_G, plant.com()),
            ("CoM velocity [m/s]", k.I_v_G, plant.com_velocity()),
            ("linear momentum [kg m/s]", k.G_I_h[:3], h_dart[:3]),
            ("angular momentum [kg m²/s]", k.G_I_h[3:], h_dart[3:]),
            ("jet positions [m]", k.I_p_jets, p_dart),
            ("jet directions", k.I_l_jets, l_dart),
            ("A(q)", k.A, plant.thrust_matrix()),
            ("mass matrix", Tm.T @ M_pin @ Tm, M_dart),
        ]:
            worst[name] = max(worst.get(name, 0.0), float(np.max(np.abs(np.asarray(a) - np.asarray(b)))))
    return {"n_states": n_states, "seed": seed, "tolerance": TOL, "max_abs_difference": worst,
            "worst": max(worst.values()), "passed": max(worst.values()) <= TOL}
