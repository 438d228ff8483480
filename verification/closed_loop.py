"""The closed loop in one process: the DART plant at 1 kHz, a controller at 100 Hz, called directly.

Coupling (fixed-step, sample-and-hold): at t_k = k·period the controller reads the plant state
at t_k and the reference at t_k; its (u1, u2) are held over the next period/dt physics steps.
The control period must be an integer multiple of the physics step: checked once, loudly.

Returns a :class:`Trace`: time series (one row per control step) of states, references, inputs
and diagnostics — the one type that checks and reports consume.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controller.frames import rotation_error_angle
from controller.references import R_to_attitude
from controller.laws import FlightController, Measurement, RefPoint
from controller.model import RobotModel
from controller.params import ControllerParams
from plant.dart_plant import JetPlant, PlantConfig


@dataclass
class Trace:
    """Per control step k (rows): t [s]; I_p_B, I_p_G, I_p_G_ref [m]; I_R_B, I_R_d (k,3,3);
    rpy, rpy_ref [rad]; T [N]; u1 [N/s]; u2 [rad/s]; s [rad]; com_error [m]; rot_error [rad]
    (geodesic angle between I_R_B and I_R_d); qp_status; V, Vdot, Vdot_closed, V1, V2, V3;
    eq15_residual; residual; sv_A_B (k,6); sv_Jw (k,3); inertia_drift; Vm; bounds_active.
    meta: scenario configuration (controller kind, joint mode, duration, ...)."""

    meta: dict = field(default_factory=dict)
    rows: dict = field(default_factory=dict)

    def append(self, **values) -> None:
        for k, v in values.items():
            self.rows.setdefault(k, []).append(v)

    def finish(self) -> "Trace":
        self.rows = {k: np.asarray(v) for k, v in self.rows.items()}
        return self

    def __getitem__(self, key: str) -> np.ndarray:
        return self.rows[key]


def to_refpoint(sample) -> RefPoint:
    """A reference sample (controller.references.RefSample) as the control law reads it."""
    return RefPoint(sample.I_p_G, sample.I_v_G, sample.I_a_G, sample.I_j_G, sample.I_R_d,
                    sample.d_omega_d, sample.d_omega_d_dot, sample.d_omega_d_ddot)


def run_closed_loop(urdf, reference, params: ControllerParams, duration: float, plant_config: PlantConfig | None = None,
                    initial: dict | None = None) -> Trace:
    """Fly ``reference`` (object with ``sample(t)``) for ``duration`` seconds.

    ``initial`` overrides the plant's initial state (keys of JetPlant.reset); by default the
    plant starts at the home posture with trim thrusts, its CoM at the reference's CoM at t = 0.
    """
    plant_config = plant_config or PlantConfig()
    ratio = params.period / plant_config.dt
    n_sub = int(round(ratio))
    if n_sub < 1 or abs(ratio - n_sub) > 1e-9:
        raise ValueError(f"control period {params.period} s is not an integer multiple of the physics step "
                         f"{plant_config.dt} s")
    plant = JetPlant(urdf, plant_config)
    model = RobotModel(urdf)
    ctrl = FlightController(model, params)
    ref0 = reference.sample(0.0)
    init = dict(initial or {})
    I_R_B0 = init.get("I_R_B", ref0.I_R_d)
    # place the base so that the CoM starts on the reference
    plant.reset(I_R_B=I_R_B0, s=init.get("s"))
    offset = ref0.I_p_G - plant.com()
    trim = plant.trim(I_p_B=plant.state().I_p_B + offset, I_R_B=I_R_B0, s=init.get("s"),
                      I_v_B=init.get("I_v_B", ref0.I_v_G), I_omega_B=init.get("I_omega_B"))
    state = ctrl.initial_state()
    trace = Trace(meta=dict(controller=params.kind, joint_mode=plant_config.joint_mode, duration_s=duration,
                            period_s=params.period, dt_s=plant_config.dt, trim_T=trim.T.tolist(),
                            trim_residual=trim.residual))
    n_steps = int(round(duration / params.period))
    for k in range(n_steps + 1):
        t = k * params.period
        ps = plant.state()
        sample = reference.sample(min(t, reference.duration))
        ref = to_refpoint(sample)
        meas = Measurement(ps.I_p_B, ps.I_R_B, ps.I_v_B, ps.I_omega_B, ps.s, ps.ds, ps.T)
        u1, u2, state, d = ctrl.step(state, meas, ref)
        trace.append(
            t=t, I_p_B=ps.I_p_B, I_p_G=plant.com(), I_p_G_ref=sample.I_p_G, I_R_B=ps.I_R_B, I_R_d=sample.I_R_d,
            rpy=R_to_attitude(ps.I_R_B), rpy_ref=sample.rpy, T=ps.T, u1=u1, u2=u2, s=ps.s, com_error=d.com_error,
            rot_error=rotation_error_angle(ps.I_R_B, sample.I_R_d), qp_status=d.qp_status, V=d.V, Vdot=d.Vdot,
            Vdot_closed=d.Vdot_closed, V1=d.V1, V2=d.V2, V3=d.V3, eq15_residual=d.eq15_residual,
            residual=d.residual, sv_A_B=d.sv_A_B, sv_Jw=d.sv_Jw, inertia_drift=d.inertia_drift, Vm=d.Vm,
            bounds_active=d.u_bounds_active, qp_iterations=d.qp_iterations, qp_solve_time_s=d.qp_solve_time_s,
        )
        if k < n_steps:
            plant.advance(u1, u2, n_sub)
    return trace.finish()
