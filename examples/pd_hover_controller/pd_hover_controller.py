"""PdHoverController: a deliberately simple flight controller for the jet-powered iCub, as an
FMI 2.0 co-simulation FMU (pythonfmu slave) that honours jetcub's controller-FMU contract
(docs/fmu-interface.md) without any of jetcub's code: numpy, pinocchio and the URDF bundled in
the FMU's resources are all it uses.

The law, once per control period h (parameter ``period`` = DefaultExperiment stepSize = 0.01 s):

1. Model: pinocchio (free-flyer) on the bundled URDF gives the CoM p_G and its velocity v_G, the
   locked inertia I_w about the CoM (inertial axes) and the jets' points p_k and thrust
   directions l_k (the URDF's ``<jetcub>`` extension names the jets, their links, axes and
   limits, and the home posture).
2. CoM PD with the reference's acceleration fed forward: a = a_d + K_P (p_d - p_G) + K_D (v_d - v_G)
   with K_P = diag(K_P_xy, K_P_xy, K_P_lin), K_D = diag(K_D_xy, K_D_xy, K_D_lin); f_d = m (g e3 + a) [N].
3. Attitude PD: the desired attitude R_d (the reference's) is tilted by the rotation taking e3
   to f_d / |f_d| (at most tilt_max), so that the horizontal part of f_d is obtained by tilting
   the robot (at the home posture the jets are nearly parallel: 4 thrusts control the vertical
   force and the three torques, not the horizontal force); with e_R = vee(R_t^T R - R^T R_t)/2
   the torque is tau_d = I_w (alpha_d - K_P_att R e_R - K_D_att (omega - omega_d)) [N m] about the
   CoM, with omega_d = R_d ^d omega_d and alpha_d = R_d ^d omega_d_dot (inertial axes).
   The horizontal loop (through the tilt) is kept slower than the attitude loop, which the
   thrust-rate bound (100 N/s) keeps slow: with the defaults it recovers from 10 degrees of roll.
4. Least-squares thrust allocation (no QP): T_alloc = argmin |W (A T - [f_d; tau_d])|, A (6 x m)
   with columns [l_k; (p_k - p_G) x l_k], W = diag(W_force_xy, W_force_xy, 1, W_torque x 3),
   clipped to [T_min, T_max] of each jet.
5. Commands: u1 = clip((T_alloc - T) / period, +-u1_max) [N/s] (the thrust reaches T_alloc at
   the end of the period unless clipped); u2 = clip(K_P_joint (s_r - s) - K_D_joint ds, +-u2_max)
   [rad/s], a joint PD towards the postural reference s_r (default: the URDF's home posture).

Reference: the reference inputs of jetcub's contract, set by the master before every step (the
scenario reference at t_k): I_p_G_d, I_v_G_d, I_a_G_d, I_j_G_d (CoM position [m], velocity [m/s],
acceleration [m/s2], jerk [m/s3], inertial frame I), I_q_d (desired base orientation I_R_d as a
quaternion x, y, z, w, normalised here), d_omega_d, d_omega_d_dot, d_omega_d_ddot (desired angular
velocity [rad/s] and its derivatives, desired body frame d). The jerk and d_omega_d_ddot are read
and not used. Their start values are a hover at (0, 0, 5) m, level (jetcub's scenario attitude
0: I_R_d = Rz(pi)), so the FMU hovers without a master that sets them. Having the reference as
inputs, it flies any scenario the master gives it; it has no built-in reference and no parameter
``reference``.

Timing: fmi2DoStep(t_k, h) requires h = period and t_k = start time + k period (1e-9 s); it
reads the inputs set before the call (the plant at t_k) and sets the outputs to the command for
[t_k, t_k + h). A rejected call or parameter is logged with status fmi2Error; the call returns
fmi2Discard (pythonfmu's status for a failed step) and so does every later fmi2DoStep.

Outputs besides u1, u2: the CoM error I_p_G_error_* of its own model, and its own diagnostics
T_alloc_<jet> and alloc_residual. No QP, no Lemma 1 quantities.
"""

from __future__ import annotations

import json
import math
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement

import numpy as np
import pinocchio as pin
from pythonfmu import (
    DefaultExperiment,
    Fmi2Causality,
    Fmi2Slave,
    Fmi2Variability,
    Real,
)
from pythonfmu.enums import Fmi2Initial, Fmi2Status

GRAVITY = 9.81  # [m/s2]
URDF_NAME = "robot.urdf"
CONFIG_NAME = "pd_hover_config.json"
#: time tolerance on communication points and step sizes [s]
TIME_TOL = 1e-9
XYZ, QUAT = ("x", "y", "z"), ("x", "y", "z", "w")
#: SI base-unit exponents of every unit used (FMI 2.0 UnitDefinitions)
UNITS = {"m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1},
         "N": {"kg": 1, "m": 1, "s": -2}, "N/s": {"kg": 1, "m": 1, "s": -3}, "s": {"s": 1}, "1/s": {"s": -1},
         "1/s2": {"s": -2}, "1/m": {"m": -1}, "1": {}, "m/s2": {"m": 1, "s": -2}, "m/s3": {"m": 1, "s": -3},
         "rad/s2": {"rad": 1, "s": -2}, "rad/s3": {"rad": 1, "s": -3}}
#: the hover the reference inputs start at: CoM at (0, 0, 5) m, I_R_d = Rz(pi) (quaternion x, y, z, w)
HOVER_P, HOVER_Q = (0.0, 0.0, 5.0), (0.0, 0.0, 1.0, 0.0)
#: default gains (tuned against jetcub's DART plant: hover from the trimmed start, 5 cm CoM offsets, 10
#: degrees of roll, pitch or yaw; a faster attitude loop (K_P_att 25) tumbles at 5 degrees of roll)
DEFAULTS = {"K_P_lin": 4.0, "K_D_lin": 4.0, "K_P_xy": 1.0, "K_D_xy": 2.0, "K_P_att": 9.0, "K_D_att": 6.0,
            "tilt_max": math.radians(15.0), "W_force_xy": 0.01, "W_torque": 1.0, "K_P_joint": 2.0, "K_D_joint": 0.0,
            "u1_max": 100.0, "u2_max": math.radians(45.0)}


def read_robot(urdf: Path) -> tuple[list[dict], dict[str, float]]:
    """Jets (name, link, axis, T_min, T_max) and the home posture {joint: rad} from the URDF's
    ``<jetcub>`` extension (the controlled joints, in their order)."""
    ext = ET.parse(str(urdf)).getroot().find("jetcub")
    if ext is None:
        raise ValueError(f"{urdf}: no <jetcub> element (jets and home posture)")
    jets = [{"name": e.get("name"), "link": e.get("link"), "axis": np.array([float(x) for x in e.get("axis").split()]),
             "T_min": float(e.get("T_min")), "T_max": float(e.get("T_max"))} for e in ext.findall("jet")]
    home = {e.get("joint"): float(e.get("position")) for e in ext.findall("home")}
    return jets, home


def quat_to_R(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w), normalised here."""
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def axis_angle(phi: np.ndarray) -> np.ndarray:
    """exp of the rotation vector phi (Rodrigues)."""
    theta = float(np.linalg.norm(phi))
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(theta) / theta * K + (1 - math.cos(theta)) / theta**2 * K @ K


class HoverLaw:
    """The control law of the module docstring (plain numpy + pinocchio; no FMI)."""

    def __init__(self, urdf: Path):
        self.jets, self.home = read_robot(urdf)
        self.joint_names = list(self.home)
        self.model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        self.data = self.model.createData()
        self.mass = float(pin.computeTotalMass(self.model))
        missing = [j for j in self.joint_names if not self.model.existJointName(j)]
        if missing:
            raise ValueError(f"{urdf}: joints {missing} of <jetcub> are not in the kinematic tree")
        joints = [self.model.joints[self.model.getJointId(j)] for j in self.joint_names]
        self.iq = np.array([j.idx_q for j in joints])  # pinocchio q / v index of each controlled joint
        self.iv = np.array([j.idx_v for j in joints])
        self.frames = [self.model.getFrameId(j["link"]) for j in self.jets]
        self.axes = np.array([j["axis"] for j in self.jets])
        self.T_min = np.array([j["T_min"] for j in self.jets])
        self.T_max = np.array([j["T_max"] for j in self.jets])
        self.q = pin.neutral(self.model)
        self.v = np.zeros(self.model.nv)

    def kinematics(self, p_B, R, v_B, w_B, s, ds):
        """(p_G, v_G, I_w, A) at the measured state; A (6, m): columns [l_k; (p_k - p_G) x l_k]."""
        q, v = self.q, self.v
        q[:3], q[3:7] = p_B, pin.Quaternion(R).coeffs()  # (x, y, z, w)
        q[self.iq] = s
        v[:3], v[3:6] = R.T @ v_B, R.T @ w_B  # pinocchio's base velocity is in the base frame
        v[self.iv] = ds
        d = self.data
        pin.ccrba(self.model, d, q, v)
        pin.updateFramePlacements(self.model, d)
        p_G = d.com[0].copy()
        v_G = d.hg.linear / self.mass
        I_w = d.Ig.inertia.copy()
        A = np.empty((6, len(self.jets)))
        for k, (fid, axis) in enumerate(zip(self.frames, self.axes)):
            X = d.oMf[fid]
            l = X.rotation @ axis
            A[:3, k] = l
            A[3:, k] = np.cross(X.translation - p_G, l)
        return p_G, v_G, I_w, A

    def step(self, meas: dict, ref: dict, g: dict, period: float, s_r: np.ndarray):
        """One control step: (u1 [N/s], u2 [rad/s], diagnostics)."""
        R = meas["R"]
        p_G, v_G, I_w, A = self.kinematics(meas["p_B"], R, meas["v_B"], meas["w_B"], meas["s"], meas["ds"])
        # CoM PD -> desired force
        Kp = np.array([g["K_P_xy"], g["K_P_xy"], g["K_P_lin"]])
        Kd = np.array([g["K_D_xy"], g["K_D_xy"], g["K_D_lin"]])
        a = ref["a_G"] + Kp * (ref["p_G"] - p_G) + Kd * (ref["v_G"] - v_G)
        f_d = self.mass * (GRAVITY * np.array([0.0, 0.0, 1.0]) + a)
        # tilt the desired attitude so that the thrust points along f_d
        n = f_d / np.linalg.norm(f_d)
        c = np.cross([0.0, 0.0, 1.0], n)
        angle = min(math.atan2(float(np.linalg.norm(c)), float(n[2])), g["tilt_max"])
        phi = c / np.linalg.norm(c) * angle if np.linalg.norm(c) > 1e-12 else np.zeros(3)
        R_t = axis_angle(phi) @ ref["R_d"]
        # attitude PD -> desired torque about the CoM (inertial axes)
        E = R_t.T @ R - R.T @ R_t
        e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
        w_d, alpha_d = ref["R_d"] @ ref["omega_d"], ref["R_d"] @ ref["omega_d_dot"]
        tau_d = I_w @ (alpha_d - g["K_P_att"] * (R @ e_R) - g["K_D_att"] * (meas["w_B"] - w_d))
        # least-squares allocation
        wrench = np.concatenate([f_d, tau_d])
        W = np.array([g["W_force_xy"], g["W_force_xy"], 1.0, g["W_torque"], g["W_torque"], g["W_torque"]])
        T_ls = np.linalg.lstsq(W[:, None] * A, W * wrench, rcond=None)[0]
        T_alloc = np.clip(T_ls, self.T_min, self.T_max)
        u1 = np.clip((T_alloc - meas["T"]) / period, -g["u1_max"], g["u1_max"])
        u2 = np.clip(g["K_P_joint"] * (s_r - meas["s"]) - g["K_D_joint"] * meas["ds"], -g["u2_max"], g["u2_max"])
        residual = float(np.linalg.norm(W * (A @ T_alloc - wrench)))
        return u1, u2, {"T_alloc": T_alloc, "alloc_residual": residual, "com_error": p_G - ref["p_G"]}


class PdHoverController(Fmi2Slave):
    """CoM and attitude PD with least-squares thrust allocation, joint PD to the home posture."""

    author = "example (not jetcub)"
    description = ("PD hover controller of the jet-powered iCub: CoM and attitude PD, least-squares thrust "
                   "allocation, joint PD to the home posture (a foreign controller for jetcub's suite)")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        res = Path(self.resources or ".")
        config = json.loads((res / CONFIG_NAME).read_text()) if (res / CONFIG_NAME).is_file() else {}
        if "sha256" in config:  # deterministic GUID: the build's hash of the sources, URDF and options
            self.guid = uuid.uuid5(uuid.NAMESPACE_URL, f"pd-hover-controller:{config['sha256']}")
        self.law = HoverLaw(res / URDF_NAME)
        J, K = self.law.joint_names, [j["name"] for j in self.law.jets]
        self.J, self.K = J, K
        self.units: dict[str, str] = {}
        self.values: dict[str, object] = {}
        period = float(config.get("period", 0.01))
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=period)
        P, IN, OUT = Fmi2Causality.parameter, Fmi2Causality.input, Fmi2Causality.output
        FIX, TUN = Fmi2Variability.fixed, Fmi2Variability.tunable
        CONT, DISC = Fmi2Variability.continuous, Fmi2Variability.discrete
        decl = self._declare
        # parameters
        decl("period", (), Real, P, FIX, "s", "control period [s] = the only communication step size accepted",
             period)
        for name, unit, what in (("K_P_lin", "1/s2", "vertical CoM position gain"),
                                 ("K_D_lin", "1/s", "vertical CoM velocity gain"),
                                 ("K_P_xy", "1/s2", "horizontal CoM position gain (through the tilt)"),
                                 ("K_D_xy", "1/s", "horizontal CoM velocity gain (through the tilt)"),
                                 ("K_P_att", "1/s2", "attitude gain"), ("K_D_att", "1/s", "angular velocity gain"),
                                 ("tilt_max", "rad", "largest tilt of the desired attitude for the horizontal force"),
                                 ("W_force_xy", "1", "allocation weight of the horizontal force rows"),
                                 ("W_torque", "1/m", "allocation weight of the torque rows (vertical force: 1)"),
                                 ("K_P_joint", "1/s", "joint position gain of the postural PD"),
                                 ("K_D_joint", "1", "joint velocity gain of the postural PD"),
                                 ("u1_max", "N/s", "bound |u1| <= u1_max"),
                                 ("u2_max", "rad/s", "bound |u2| <= u2_max")):
            decl(name, (), Real, P, TUN, unit, f"{what} [{unit}]", DEFAULTS[name])
        decl("s_r", J, Real, P, TUN, "rad", "postural reference of joint {l} [rad]", [self.law.home[j] for j in J])
        # inputs (jetcub's contract; the quaternion only)
        decl("I_p_B", XYZ, Real, IN, CONT, "m", "base position, {l} component [m], inertial frame I", 0.0)
        decl("I_q_B", QUAT, Real, IN, CONT, "1", "base orientation I_R_B as a quaternion, {l} component (x, y, z, w) "
             "[1], normalised here", (0.0, 0.0, 0.0, 1.0))
        decl("I_v_B", XYZ, Real, IN, CONT, "m/s", "base linear velocity, {l} component [m/s], inertial frame I", 0.0)
        decl("I_omega_B", XYZ, Real, IN, CONT, "rad/s", "base angular velocity, {l} component [rad/s], inertial "
             "frame I", 0.0)
        decl("s", J, Real, IN, CONT, "rad", "position of joint {l} [rad]", [self.law.home[j] for j in J])
        decl("ds", J, Real, IN, CONT, "rad/s", "velocity of joint {l} [rad/s]", 0.0)
        decl("T", K, Real, IN, CONT, "N", "thrust of jet {l} [N]", 0.0)
        # the reference inputs (jetcub's contract; start: a level hover at (0, 0, 5) m)
        for name, labels, unit, what, start in (
                ("I_p_G_d", XYZ, "m", "desired CoM position", HOVER_P),
                ("I_v_G_d", XYZ, "m/s", "desired CoM velocity", 0.0),
                ("I_a_G_d", XYZ, "m/s2", "desired CoM acceleration", 0.0),
                ("I_j_G_d", XYZ, "m/s3", "desired CoM jerk (not used)", 0.0)):
            decl(name, labels, Real, IN, CONT, unit, f"{what}, {{l}} component [{unit}], inertial frame I", start)
        decl("I_q_d", QUAT, Real, IN, CONT, "1", "desired base orientation I_R_d as a quaternion, {l} component "
             "(x, y, z, w) [1], normalised here", HOVER_Q)
        for name, unit, what in (("d_omega_d", "rad/s", "desired angular velocity"),
                                 ("d_omega_d_dot", "rad/s2", "its time derivative"),
                                 ("d_omega_d_ddot", "rad/s3", "its second time derivative (not used)")):
            decl(name, XYZ, Real, IN, CONT, unit, f"{what}, {{l}} component [{unit}], desired body frame d", 0.0)
        # outputs
        out = {"causality": OUT, "variability": DISC}
        decl("u1", K, Real, **out, unit="N/s", description="thrust-rate command of jet {l} [N/s]", start=0.0)
        decl("u2", J, Real, **out, unit="rad/s", description="velocity command of joint {l} [rad/s]", start=0.0)
        decl("I_p_G_error", XYZ, Real, **out, unit="m", description="CoM error p_G - p_d, {l} component [m], "
             "inertial frame I (pinocchio's CoM)", start=0.0)
        decl("T_alloc", K, Real, **out, unit="N", description="allocated thrust of jet {l} [N] (least squares, "
             "clipped to its limits)", start=0.0)
        decl("alloc_residual", (), Real, **out, unit=None, description="|W (A T_alloc - wrench_d)| of the "
             "allocation [weighted N]", start=0.0)
        self.t0, self.n, self.failure, self.ready = 0.0, 0, None, False

    # --- declarations ---------------------------------------------------------------------------
    def _declare(self, prefix, labels, cls, causality, variability, unit, description, start):
        values = self.values
        if labels:
            values[prefix] = np.broadcast_to(np.asarray(start, dtype=float), (len(labels),)).copy()
        else:
            values[prefix] = start
        initial = Fmi2Initial.exact if causality in (Fmi2Causality.output, Fmi2Causality.parameter) else None
        for i, name in enumerate([f"{prefix}_{x}" for x in labels] if labels else [prefix]):
            getter, setter = self._accessors(prefix, i if labels else None)
            self.register_variable(cls(name, causality=causality, variability=variability, initial=initial,
                                       description=description.replace("{l}", labels[i]) if labels else description,
                                       getter=getter, setter=setter), nested=False)
            if unit is not None:
                self.units[name] = unit

    def _accessors(self, prefix: str, i: int | None):
        """(getter, setter) of element i of values[prefix] (the scalar itself for i = None)."""
        values = self.values
        if i is None:
            def get():
                return values[prefix]

            def put(v):
                values[prefix] = v
        else:
            def get():
                return float(values[prefix][i])

            def put(v):
                values[prefix][i] = v
        return get, put

    def to_xml(self, model_options=None):
        """pythonfmu's model description plus units and a ModelStructure without feedthrough."""
        root = super().to_xml(model_options or {})
        used, by_name = set(), {v.name: v for v in self.vars.values()}
        for el in root.find("ModelVariables"):
            unit = self.units.get(el.get("name"))
            if unit is not None:
                el[0].set("unit", unit)
                used.add(unit)
            if "start" in el[0].attrib and el[0].tag == "Real":  # 17 digits (pythonfmu writes 16)
                el[0].set("start", repr(float(by_name[el.get("name")].getter())))
        units = Element("UnitDefinitions")
        for name in sorted(used):
            SubElement(SubElement(units, "Unit", name=name), "BaseUnit", {k: str(e) for k, e in UNITS[name].items()})
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)
        structure = root.find("ModelStructure")
        for unknown in structure.iter("Unknown"):
            unknown.set("dependencies", "")  # outputs change in fmi2DoStep only
        return root

    # --- helpers ---------------------------------------------------------------------------------
    def error(self, message: str) -> None:
        self.log(message.replace("%", "%%"), Fmi2Status.error, "logStatusError")

    def _reference(self) -> dict:
        """The reference inputs of this step (I_R_d from the quaternion I_q_d)."""
        x = self.values
        q = x["I_q_d"]
        if not np.linalg.norm(q) > 1e-6:
            raise ValueError(f"input I_q_d = {q.tolist()}; expected a unit quaternion (x, y, z, w)")
        return {"p_G": x["I_p_G_d"], "v_G": x["I_v_G_d"], "a_G": x["I_a_G_d"], "R_d": quat_to_R(q),
                "omega_d": x["d_omega_d"], "omega_d_dot": x["d_omega_d_dot"]}

    def _check_parameters(self) -> None:
        x = self.values
        if not (x["period"] > 0 and math.isfinite(x["period"])):
            raise ValueError(f"parameter 'period' = {x['period']!r}; expected a positive time [s]")
        for name in DEFAULTS:
            if not math.isfinite(x[name]) or x[name] < 0:
                raise ValueError(f"parameter '{name}' = {x[name]!r}; expected a finite number >= 0")

    # --- FMI -------------------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.t0 = float(start_time)

    def exit_initialization_mode(self):
        try:
            self._check_parameters()
            self.n, self.failure, self.ready = 0, None, True
        except Exception as exc:  # noqa: BLE001 - an exception must not reach pythonfmu's C++ wrapper
            self.failure = f"fmi2ExitInitializationMode: {exc}"
            self.error(self.failure)

    def do_step(self, current_time, step_size):
        try:
            if not self.ready:
                raise ValueError(self.failure or "called before fmi2ExitInitializationMode")
            x = self.values
            h = float(x["period"])
            if not abs(step_size - h) <= TIME_TOL:
                raise ValueError(f"communicationStepSize = {step_size!r} s; expected the control period {h!r} s")
            expected = self.t0 + self.n * h
            if not abs(current_time - expected) <= TIME_TOL:
                raise ValueError(f"currentCommunicationPoint = {current_time!r} s; expected {expected!r} s "
                                 f"(start {self.t0!r} s + {self.n} steps of {h!r} s)")
            q = x["I_q_B"]
            if not np.linalg.norm(q) > 1e-6:
                raise ValueError(f"input I_q_B = {q.tolist()}; expected a unit quaternion (x, y, z, w)")
            meas = {"p_B": x["I_p_B"], "R": quat_to_R(q), "v_B": x["I_v_B"], "w_B": x["I_omega_B"], "s": x["s"],
                    "ds": x["ds"], "T": x["T"]}
            for key in ("I_p_B", "I_q_B", "I_v_B", "I_omega_B", "s", "ds", "T", "I_p_G_d", "I_v_G_d", "I_a_G_d",
                        "I_j_G_d", "I_q_d", "d_omega_d", "d_omega_d_dot", "d_omega_d_ddot"):
                bad = np.flatnonzero(~np.isfinite(x[key]))
                if bad.size:
                    raise ValueError(f"input {key} element {int(bad[0])} = {float(x[key][bad[0]])!r}; expected "
                                     "a finite number")
            gains = {k: float(x[k]) for k in DEFAULTS}
            ref = self._reference()
            u1, u2, d = self.law.step(meas, ref, gains, h, np.asarray(x["s_r"], dtype=float))
            x["u1"][:], x["u2"][:] = u1, u2
            x["T_alloc"][:], x["alloc_residual"] = d["T_alloc"], d["alloc_residual"]
            x["I_p_G_error"][:] = d["com_error"]
            self.n += 1
            return True
        except Exception as exc:  # noqa: BLE001
            self.error(f"fmi2DoStep(currentCommunicationPoint={current_time!r}, communicationStepSize="
                       f"{step_size!r}): {exc}")
            return False
