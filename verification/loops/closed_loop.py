"""The closed loop in one process: the DART plant at 1 kHz, a controller at 100 Hz, called directly.

Coupling (fixed-step, sample-and-hold): at t_k = k·period the controller reads the plant state
at t_k and the reference at t_k; its (u1, u2) are held over the next period/dt physics steps.
The control period must be an integer multiple of the physics step: checked once, loudly.

Returns a :class:`Trace`: time series (one row per control step) of states, references, inputs
and diagnostics — the one type that checks and reports consume.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from controller.frames import R_to_attitude, R_to_quat_xyzw, rotation_error_angle
from controller.laws import FlightController
from controller.model import RobotModel
from controller.params import ControllerParams
from controller.posture import PostureSchedule
from controller.signals import Measurement, RefPoint
from plant.dart_plant import JetPlant, PlantConfig, PlantDiverged
from plant.sensors import Interface, InterfaceConfig
from reports.atomic import atomic_write_text
from reports.trace import Trace
from verification.robot.trim import trim_posture

if TYPE_CHECKING:
    from controller.laws import Diagnostics
    from controller.references import Reference, RefSample
    from plant.dart_plant import PlantState
    from verification.loops.cosim import PlantFmu

#: a URDF file
UrdfPath = str | Path
#: what ``stop`` returns after every recorded row: a reason to end the run, or None
StopRule = Callable[[Trace], object]

#: thrust-only trim residual |A T − m g e3| [N, N m] above which the start posture is trimmed too
START_TRIM_TOL = 1e-3


def to_refpoint(sample: RefSample, s_r: np.ndarray | tuple[np.ndarray, ...] | None = None) -> RefPoint:
    """A reference sample (controller.references.RefSample) as the control law reads it; ``s_r``:
    None, a posture [rad], or the tuple (s_r, ds_r/dt, d²s_r/dt², d³s_r/dt³) of
    :meth:`controller.posture.PostureSchedule.jets`."""
    if s_r is None or np.ndim(s_r[0]) == 0:
        return RefPoint(sample.I_p_G, sample.I_v_G, sample.I_a_G, sample.I_j_G, sample.I_R_d,
                        sample.d_omega_d, sample.d_omega_d_dot, sample.d_omega_d_ddot, cast("np.ndarray | None", s_r))
    return RefPoint(sample.I_p_G, sample.I_v_G, sample.I_a_G, sample.I_j_G, sample.I_R_d,
                    sample.d_omega_d, sample.d_omega_d_dot, sample.d_omega_d_ddot, *s_r)


def scheduled_s_r(schedule: PostureSchedule | None, reference: Reference, t: float) -> tuple[np.ndarray, ...] | None:
    """The RefPoint s_r argument at scenario time t: None without a schedule, else the jets."""
    if schedule is None:
        return None
    return schedule.jets(reference.attitude_derivatives(min(t, reference.duration))[1])


def _start_trim(plant, model, ref0, init, I_R_B0, s0):
    """Place the base so the CoM starts on the reference, at rest relative to it; trim thrusts.
    Returns (trim, the JetPlant.reset keywords of the trimmed start state, T included)."""
    plant.reset(I_R_B=I_R_B0, s=s0)
    offset = ref0.I_p_G - plant.com()
    start = dict(I_p_B=plant.state().I_p_B + offset, I_R_B=I_R_B0, s=s0,
                 I_v_B=init.get("I_v_B", ref0.I_v_G), I_omega_B=init.get("I_omega_B"))
    trim = plant.trim(**start)
    # the thrusts: the trim, or the start's own (``initial["T"]``, e.g. engines at idle)
    T = trim.T.copy() if init.get("T") is None else np.asarray(init["T"], dtype=float)
    start.update(s=plant.state().s if s0 is None else s0, T=T)
    if init.get("T") is not None:
        plant.reset(**start)
    return trim, start


def start_posture(urdf: UrdfPath, model: RobotModel, I_R_B: np.ndarray) -> np.ndarray:
    """A posture that hovers at base attitude I_R_B (:func:`trim_posture`), cached on disk next to
    the URDF (the search takes seconds; the file name carries the URDF's content hash)."""
    key = hashlib.sha256(np.round(np.asarray(I_R_B, dtype=float), 12).tobytes()).hexdigest()[:16]
    cache = Path(urdf).with_name(f"{Path(urdf).stem}.posture-{key}.json")
    if cache.is_file():
        return np.array(json.loads(cache.read_text())["s"])
    s, _, _ = trim_posture(model, I_R_B)
    atomic_write_text(cache, json.dumps({"s": s.tolist()}))
    return s


@dataclass
class LoopSetup:
    """A closed loop ready for its first step (shared by :func:`run_closed_loop` and the FMI
    master verification.loops.cosim): the plant in its trimmed start state, the pinocchio model, the
    effective parameters (s_r filled in), the posture schedule (or None), the start state as
    JetPlant.reset keywords, the trim, the step counts and the Trace with its meta."""

    plant: JetPlant
    model: RobotModel
    params: ControllerParams
    schedule: PostureSchedule | None
    start: dict
    trim: object
    posture_trimmed: bool
    n_sub: int
    n_steps: int
    trace: Trace


def loop_setup(urdf: UrdfPath, reference: Reference, params: ControllerParams, duration: float,
               plant_config: PlantConfig | None = None, initial: dict[str, Any] | None = None,
               record_links: bool = True, posture_schedule: bool = True,
               controller_urdf: UrdfPath | None = None) -> LoopSetup:
    """The start of :func:`run_closed_loop` (same arguments): plant, start state, params, Trace meta.
    ``controller_urdf``: the robot the controller's model is built from (default ``urdf``, the
    plant's): a different one models a controller whose model is wrong."""
    plant_config = plant_config or PlantConfig()
    ratio = params.period / plant_config.dt
    n_sub = int(round(ratio))
    if n_sub < 1 or abs(ratio - n_sub) > 1e-9:
        raise ValueError(f"control period {params.period} s is not an integer multiple of the physics step "
                         f"{plant_config.dt} s")
    plant = JetPlant(urdf, plant_config)
    model = RobotModel(urdf if controller_urdf is None else controller_urdf)
    ref0 = reference.sample(0.0)
    init = dict(initial or {})
    I_R_B0 = init.get("I_R_B", ref0.I_R_d)
    s0 = init.get("s")
    trim, start = _start_trim(plant, model, ref0, init, I_R_B0, s0)
    posture_trimmed = False
    # model mismatch: the start posture is the one the CONTROLLER's robot needs (what the operator
    # knows, the matched run's own), decided and trimmed with its URDF; the plant's trim thrusts
    posture_urdf = urdf if controller_urdf is None or Path(controller_urdf) == Path(urdf) else controller_urdf
    if posture_urdf is not urdf and s0 is None:
        view = _start_trim(JetPlant(posture_urdf, PlantConfig(dt=plant_config.dt)), model, ref0, init, I_R_B0, s0)
        needs_posture = view[0].residual > START_TRIM_TOL
    else:
        needs_posture = trim.residual > START_TRIM_TOL and s0 is None
    if needs_posture:
        # the home posture cannot hover at this attitude (task2/3 at pitch −60°): trim the posture too
        s0 = start_posture(posture_urdf, model, I_R_B0)
        trim, start = _start_trim(plant, model, ref0, init, I_R_B0, s0)
        posture_trimmed = True
    schedule = None
    if params.s_r is None:
        # postural reference (6) = the start posture (home, or the trimmed posture of task2/3),
        # scheduled on the reference pitch when the start is not level
        params = replace(params, s_r=plant.state().s)
        if posture_trimmed and posture_schedule:
            schedule = PostureSchedule(plant.state().s, float(ref0.rpy[1]), model.home)
    trace = Trace(meta=dict(controller=params.kind, joint_mode=plant_config.joint_mode, duration_s=duration,
                            period_s=params.period, dt_s=plant_config.dt, trim_T=trim.T.tolist(),
                            trim_residual=trim.residual, posture_trimmed=posture_trimmed,
                            scenario=getattr(reference, "name", "?"), joint_names=list(model.joint_names),
                            jet_names=[j.name for j in model.jets],
                            T_max=[j.T_max for j in model.jets], T_min=[j.T_min for j in model.jets],
                            plant_T_max=[j.T_max for j in plant.jets], plant_T_min=[j.T_min for j in plant.jets],
                            s_lower=plant.s_lower.tolist(), s_upper=plant.s_upper.tolist(),
                            joint_limit_margin=params.joint_limit_margin,
                            u1_max=params.u1_max, u2_max=params.u2_max, c0=params.c0, c1=params.c1, c2=params.c2))
    if record_links:
        names, parents = plant.link_names()
        trace.meta.update(link_names=names, link_parents=parents)
    return LoopSetup(plant, model, params, schedule, start, trim, posture_trimmed, n_sub,
                     int(round(duration / params.period)), trace)


def record_row(trace: Trace, t: float, plant: JetPlant | PlantFmu, ps: PlantState, sample: RefSample | Any,
               u1: np.ndarray, u2: np.ndarray, d: Diagnostics | Any, record_links: bool) -> None:
    """Append control step k's row: plant state ``ps`` at t, the DART quantities of ``plant``
    (com, com_velocity; with ``record_links`` the 3D-view rows: jet frames and every link's pose; the
    jet frames also when the plant outputs them at no cost, ``plant.jet_frames_free``),
    reference ``sample``, inputs, diagnostics ``d``. The CoM error is the plant's (DART's CoM minus
    the reference), never the controller's own belief (row com_error_controller)."""
    if record_links:
        assert isinstance(plant, JetPlant), "link poses need the in-process plant"
        X = plant.link_transforms()
        trace.append(link_p=X[:, :3, 3], link_q=np.array([R_to_quat_xyzw(x[:3, :3]) for x in X]))
    if record_links or getattr(plant, "jet_frames_free", False):
        jet_p, jet_l = plant.jet_frames()
        trace.append(jet_p=jet_p, jet_l=jet_l)
    I_p_G = plant.com()
    trace.append(
        I_v_B=ps.I_v_B, I_omega_B=ps.I_omega_B, ds=ps.ds, I_v_G=plant.com_velocity(), I_v_G_ref=sample.I_v_G,
        omega_d=sample.d_omega_d, eq20_residual=d.residual, com_error_controller=d.com_error,
        h_tilde_w=d.h_tilde_w, h_tilde_w_dot=d.h_tilde_w_dot, skv=d.skv,
        t=t, I_p_B=ps.I_p_B, I_p_G=I_p_G, I_p_G_ref=sample.I_p_G, I_R_B=ps.I_R_B, I_R_d=sample.I_R_d,
        rpy=R_to_attitude(ps.I_R_B), rpy_ref=sample.rpy, T=ps.T, u1=u1, u2=u2, s=ps.s,
        com_error=I_p_G - np.asarray(sample.I_p_G),
        rot_error=rotation_error_angle(ps.I_R_B, sample.I_R_d), qp_status=d.qp_status, V=d.V, Vdot=d.Vdot,
        Vdot_closed=d.Vdot_closed, V1=d.V1, V2=d.V2, V3=d.V3, eq15_residual=d.eq15_residual,
        residual=d.residual, sv_A_B=d.sv_A_B, sv_Jw=d.sv_Jw, inertia_drift=d.inertia_drift, Vm=d.Vm,
        bounds_active=d.u_bounds_active, qp_iterations=d.qp_iterations, qp_solve_time_s=d.qp_solve_time_s,
        G_B_h_w=d.G_B_h_w, G_B_h_w_dot=d.G_B_h_w_dot, G_B_I0=d.G_B_I0, omega_d_dot=sample.d_omega_d_dot,
        u1_qp=d.u1_qp, u2_qp=d.u2_qp, u1_qp_tol=d.u1_qp_tol, u2_qp_tol=d.u2_qp_tol, eq20_residual_w=d.residual_w,
        hddot_star=d.hddot_star, V_plus=d.V_plus, V3_plus=d.V3_plus, Vdot_closed_plus=d.Vdot_closed_plus,
        eq15_residual_plus=d.eq15_residual_plus, eq20_residual_w_held=d.residual_w_held, G_B_I=d.G_B_I,
    )
    clips = getattr(plant, "thrust_clip_count", None)
    if clips is not None:  # the plant's own clip counters, cumulative since the start (JetPlant)
        trace.append(plant_thrust_clips=np.array(clips), plant_thrust_clip_max=np.array(plant.thrust_clip_max),
                     plant_joint_clips=np.array(plant.joint_clip_count),
                     plant_joint_clip_max=np.array(plant.joint_clip_max), plant_rate_saturations=plant.rate_saturations)


def finish_trace(trace: Trace) -> Trace:
    """Arrays and meta['G_B_I0'] (I_0 at the first step). The loops record; they judge nothing:
    Lemma 1's per-step premise flag (row assumptions_hold) is added where a run is summarised
    (verification.lemma1.sampled.annotate)."""
    trace.finish()
    if len(trace.rows.get("t", [])):
        trace.meta["G_B_I0"] = np.asarray(trace["G_B_I0"][0]).tolist()
    trace.meta.setdefault("diverged", None)
    return trace


#: PlantConfig fields that are settings of the perfect plant, not imperfections
_PLANT_SETTINGS = ("dt", "joint_mode", "K_P_s", "K_I_s")


def loop_imperfections(urdf: UrdfPath, plant_config: PlantConfig | None = None,
                       interface: InterfaceConfig | None = None,
                       controller_urdf: UrdfPath | None = None) -> dict[str, Any] | None:
    """What makes a loop imperfect, JSON-able (Trace meta['imperfections']), or None for the perfect
    loop: ``plant`` the PlantConfig fields that differ from their defaults (but dt, joint_mode and the
    eq. (9) gains), ``interface`` the InterfaceConfig fields that differ from theirs, ``plant_urdf`` /
    ``controller_urdf`` the file names when the controller's model is not the plant's robot."""
    out: dict[str, Any] = {}
    cfg = plant_config or PlantConfig()
    if cfg.jet_imperfect or cfg.fault_joint:
        default = PlantConfig()
        out["plant"] = {f: getattr(cfg, f) for f in cfg.__dataclass_fields__
                        if f not in _PLANT_SETTINGS and getattr(cfg, f) != getattr(default, f)}
    if interface is not None and not interface.perfect:
        default_interface = InterfaceConfig()
        out["interface"] = {f: getattr(interface, f) for f in interface.__dataclass_fields__
                            if getattr(interface, f) != getattr(default_interface, f)}
    if controller_urdf is not None and Path(controller_urdf) != Path(urdf):
        out.update(plant_urdf=Path(urdf).name, controller_urdf=Path(controller_urdf).name)
    return out or None


def record_imperfect_row(trace: Trace, plant: JetPlant | PlantFmu, seen: PlantState,
                         applied: tuple[np.ndarray, np.ndarray]) -> None:
    """The rows of an imperfect loop (:func:`loop_imperfections` not None), at control step k:
    T_cmd [N] the commanded thrusts (the plant's integral of u1; T is the actual thrust), T_lo, T_hi
    [N] the bounds of the actual thrust in force at t_k (``plant.thrust_bounds()``: reduced after a
    jet fault), plant_thrust_rate_limits, plant_thrust_bound_clips (the actual thrust's cumulative
    counters, JetPlant), u1_applied [N/s], u2_applied [rad/s] (what the plant gets over
    [t_k, t_k+1): the controller's u1, u2 after the interface's command delay), meas_t [s] (when the
    reading the controller used was taken), meas_I_p_B [m], meas_I_R_B (that reading's base pose)."""
    lo, hi = plant.thrust_bounds()
    trace.append(T_cmd=np.array(plant.T_cmd, dtype=float), T_lo=lo, T_hi=hi,
                 plant_thrust_rate_limits=np.array(plant.thrust_rate_limit_count),
                 plant_thrust_bound_clips=np.array(plant.thrust_bound_clip_count),
                 u1_applied=np.array(applied[0], dtype=float), u2_applied=np.array(applied[1], dtype=float),
                 meas_t=float(seen.t), meas_I_p_B=np.array(seen.I_p_B), meas_I_R_B=np.array(seen.I_R_B))


def run_closed_loop(urdf: UrdfPath, reference: Reference, params: ControllerParams, duration: float,
                    plant_config: PlantConfig | None = None, initial: dict[str, Any] | None = None,
                    record_links: bool = True, posture_schedule: bool = True, controller_urdf: UrdfPath | None = None,
                    interface: InterfaceConfig | None = None, stop: StopRule | None = None) -> Trace:
    """Fly ``reference`` (object with ``sample(t)``) for ``duration`` seconds.

    ``initial`` overrides the plant's initial state (keys of JetPlant.reset; ``T`` replaces the trim
    thrusts, e.g. engines at idle); by default the
    plant starts at the home posture with trim thrusts, its CoM at the reference's CoM at t = 0,
    moving with the reference's velocity. Where the home posture cannot hover at the reference's
    start attitude (trim residual > START_TRIM_TOL), the posture is trimmed too (``start_posture``).
    ``record_links`` adds every DART body's pose (rows link_p, link_q) for the 3D views.
    ``posture_schedule``: with a trimmed start posture, s_r follows :class:`PostureSchedule`.
    ``controller_urdf``: see :func:`loop_setup`.
    ``interface``: the imperfections between plant and controller (plant.sensors), per step
    measure -> controller -> actuate -> plant.advance; None or ``InterfaceConfig()``: none.
    With any imperfection (``plant_config``'s, the interface's, a controller_urdf that is not the
    plant's) meta['imperfections'] says which and the rows of :func:`record_imperfect_row` are
    recorded; without one the run is the perfect loop's, bit for bit (no extra meta, no extra rows).
    A run whose plant diverges stops there: meta['diverged'] = {t, reason} (else None) and the
    trace holds the steps up to it. ``stop``: None, or ``stop(trace) -> reason | None`` asked after
    every recorded row (rows still lists): a reason ends the run there, meta['stopped'] = {t, reason}
    (a search that needs only a verdict stops a run whose failure is already certain).
    """
    setup = loop_setup(urdf, reference, params, duration, plant_config, initial, record_links, posture_schedule,
                       controller_urdf)
    plant, trace, schedule = setup.plant, setup.trace, setup.schedule
    ctrl = FlightController(setup.model, setup.params)
    state = ctrl.initial_state()
    imperfect = loop_imperfections(urdf, setup.plant.config, interface, controller_urdf)
    iface = Interface(interface) if imperfect is not None and interface is not None else None
    if imperfect is not None:
        trace.meta["imperfections"] = imperfect
    for k in range(setup.n_steps + 1):
        t = k * setup.params.period
        ps = plant.state()
        sample = reference.sample(min(t, reference.duration))
        ref = to_refpoint(sample, scheduled_s_r(schedule, reference, t))
        seen = ps if iface is None else iface.measure(ps)  # what the controller sees at t_k
        meas = Measurement(seen.I_p_B, seen.I_R_B, seen.I_v_B, seen.I_omega_B, seen.s, seen.ds, seen.T)
        u1, u2, state, d = ctrl.step(state, meas, ref)
        applied = (u1, u2) if iface is None else iface.actuate(u1, u2)  # what the plant gets over the period
        record_row(trace, t, plant, ps, sample, u1, u2, d, record_links)
        if imperfect is not None:
            record_imperfect_row(trace, plant, seen, applied)
        why = None if stop is None else stop(trace)
        if why:
            trace.meta["stopped"] = {"t": t, "reason": str(why)}
            break
        if k < setup.n_steps:
            try:
                plant.advance(applied[0], applied[1], setup.n_sub)
            except PlantDiverged as exc:
                # the trace so far is the evidence: keep it, mark the run as diverged
                trace.meta["diverged"] = {"t": exc.t, "reason": str(exc)}
                break
    return finish_trace(trace)
