"""PLANT-ORACLE as a verdict: DART (plant/) and pinocchio (controller/model.py) are independent
engines; at random states they must agree on CoM, CoM velocity, centroidal momentum, jet frames,
A(q) and the mass matrix (the same comparisons as tests/controller/test_model_oracle_dart.py) —
and on what the jets and gravity DO: the momentum rate of one DART physics step from rest, taken
through the plant's own stepping code (JetPlant.advance: jet forces where and along what it
applies them, its gravity, its time step), equals eq. (2) with the controller model's A(q) and
m g e3. From rest the step's error is O(dt²): measured ≤ 4.2e-9 N with a 1 µs step over 20 random
states (2e-4 N at 1 ms, 2e-8 N at 10 µs), so RATE_TOL = 1e-6 N leaves a 240x margin while a wrong
gravity (0.13 N for 9.80665 vs 9.81 m/s²), a thrust applied 5 cm off its frame (~6 N m) or a
mismatched time step (half of |ḣ|) exceed it by 1e5 or more."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from controller.model import RobotModel
from plant.dart_plant import JetPlant, PlantConfig
from verification.requirements.registry import ORACLE_RATE_TOL as RATE_TOL
from verification.requirements.registry import ORACLE_TOL as TOL

#: the physics step of the momentum-rate comparison [s] (its tolerance RATE_TOL: module docstring)
RATE_DT = 1e-6
RATE_NAME = "momentum rate of one DART step at rest vs A T − m g e3 [N, N m]"


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return pin.Quaternion(q[3], q[0], q[1], q[2]).toRotationMatrix()


def plant_oracle(urdf: str | Path, n_states: int, seed: int, model_urdf: str | Path | None = None) -> dict:
    """Max abs difference per quantity over ``n_states`` random states (seeded); ``model_urdf``:
    the robot pinocchio loads (default: the same ``urdf`` as DART)."""
    if n_states < 1:
        raise ValueError(f"plant_oracle: n_states = {n_states!r}; expected >= 1")
    rng = np.random.default_rng(seed)
    plant, model = JetPlant(urdf), RobotModel(urdf if model_urdf is None else model_urdf)
    fine = JetPlant(urdf, PlantConfig(dt=RATE_DT))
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
        # (2) through the plant's stepping: one step from rest with the jets at T and joints held
        fine.reset(I_p_B=st["I_p_B"], I_R_B=R, s=st["s"], T=T)
        h0 = fine.centroidal_momentum()
        fine.advance(np.zeros(model.m), np.zeros(model.n), 1)
        rate = (fine.centroidal_momentum() - h0) / RATE_DT
        k0 = model.evaluate(st["I_p_B"], R, st["s"], None, T)
        worst[RATE_NAME] = max(worst.get(RATE_NAME, 0.0),
                               float(np.max(np.abs(rate - (k0.A @ T - model.gravity_wrench())))))
    tolerances = {name: (RATE_TOL if name == RATE_NAME else TOL) for name in worst}
    return {"n_states": n_states, "seed": seed, "tolerance": TOL, "tolerances": tolerances, "max_abs_difference": worst,
            "worst": max(v for k, v in worst.items() if k != RATE_NAME), "worst_rate": worst[RATE_NAME],
            "passed": all(v <= tolerances[k] for k, v in worst.items())}
