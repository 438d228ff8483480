"""The DART plant as an FMI 2.0 co-simulation FMU (pythonfmu slave ``JetcubPlant``).

One instance = one :class:`plant.dart_plant.JetPlant` (DART world, four jets, 25 joints) with the
robot URDF bundled in the FMU's resources. Variables (value references in this order; names
match the controller FMU's, so a master connects them by name):

Parameters (fixed): dt [s] physics step, joint_mode ('ideal' | 'torque'), K_P_s, K_I_s (eq. 9),
  the plant-side imperfections of PlantConfig, each off at its default (see plant.dart_plant):
  thrust_tau [s], thrust_omega_n [rad/s], thrust_zeta [1], thrust_rate_limit [N/s],
  thrust_noise_std [1], thrust_noise_bandwidth [Hz, declared as 1/s], seed (Integer),
  fault_jet ('' or a jet name), fault_jet_T_max_fraction [1], fault_jet_t [s],
  fault_joint ('' or a joint name), fault_joint_t [s];
  and the start state (the keyword arguments of JetPlant.reset): I_p_B0_{x,y,z},
  I_R_B0_{11..33} (row-major rotation matrix: exact, no quaternion round trip), I_v_B0_*,
  I_omega_B0_*, s0_<joint>, ds0_<joint>, T0_<jet>. A master that wants the trimmed start of the
  in-process loop computes it there (verification.loops.closed_loop) and sets these.
Inputs: u1_<jet> = dT/dt [N/s], u2_<joint> = ds*/dt [rad/s], held over the communication step.
Outputs (the state at the communication point, paper convention, inertial frame I):
  I_p_B_*, I_q_B_{x,y,z,w} (w >= 0), I_R_B_{11..33}, I_v_B_*, I_omega_B_*, s_<joint>,
  ds_<joint>, T_<jet> (the ACTUAL thrust), T_cmd_<jet> (the commanded thrust: = T_<jet> without
  a jet imperfection), and DART's CoM I_p_G_*, I_v_G_*, jet points jet_p_<jet>_* and thrust
  directions jet_l_<jet>_*, rate_saturations (physics steps with a clipped |u1|), and JetPlant's
  clip counters since initialization: thrust_clip_count_<jet>, thrust_clip_max_<jet> [N] (of
  the command), joint_clip_count_<joint>, joint_clip_max_<joint> [rad/s],
  thrust_rate_limit_count_<jet>, thrust_bound_clip_count_<jet> (of the actual thrust) (Integer
  counts are one variable each: the FMI layer labels Real groups only).

Timing (FMI 2.0 §4.2.2): fmi2DoStep(t, h) requires h = m·dt (m >= 1 integer) and t = start +
(physics steps so far)·dt; it holds the inputs for m physics steps (JetPlant.advance) and the
outputs are then the state at t + h. A step that fails (e.g. the plant diverges) restores the
state it started from and returns fmi2Error.

FMU state (fmi2GetFMUstate): DART's generalized positions and velocities, the thrusts, the
eq. (9) integral, the step and clip counters, the world time and JetPlant.imperfection_state()
(commanded thrust, jet-model state, noise generator) — everything JetPlant.advance reads or
counts; a restored state before a joint fault's time unlocks the joint again.
"""

from __future__ import annotations

import importlib
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any


def _project(module: str) -> ModuleType:
    """A jetcub module: the copy bundled in this FMU's resources when running as an FMU (the
    build writes jetcub_bundle.json next to the script), else the project's own. (The same lines
    stand in controller_fmu.py: the bundle must be found before any project module can be imported.)"""
    meta = Path(__file__).with_name("jetcub_bundle.json")
    prefix = json.loads(meta.read_text())["package"] + "." if meta.is_file() else ""
    return importlib.import_module(prefix + module)


# the floating-point environment every jetcub process pins (controller.numerics: the same numbers
# on every x86-64 machine), set here before numpy is first imported in a host that embeds Python
_project("controller.numerics").pin()

import numpy as np  # noqa: E402

if TYPE_CHECKING:  # mypy reads the project's modules (an FMU imports its bundled copies of the same sources)
    from fmus import fmi_declarations as _decl
    from fmus import fmi_layer as _layer
    from plant import dart_plant as _dart
else:
    _layer = _project("fmus.fmi_layer")
    _decl = _project("fmus.fmi_declarations")
    _dart = _project("plant.dart_plant")

Group = _decl.Group
Fmi2Slave = _layer.Fmi2Slave
SlaveError = _decl.SlaveError
from pythonfmu import DefaultExperiment  # noqa: E402

REAL, INTEGER, STRING = _decl.REAL, _decl.INTEGER, _decl.STRING
P, IN, OUT = _decl.PARAMETER, _decl.INPUT, _decl.OUTPUT
FIXED, CONTINUOUS, DISCRETE, CALCULATED = _decl.FIXED, _decl.CONTINUOUS, _decl.DISCRETE, _decl.CALCULATED
EXACT = _decl.EXACT

XYZ = ("x", "y", "z")
QUAT = ("x", "y", "z", "w")
MAT3 = tuple(f"{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
URDF_NAME = "robot.urdf"
START = ("I_p_B0", "I_R_B0", "I_v_B0", "I_omega_B0", "s0", "ds0", "T0")
#: JetPlant's clip counter arrays and their dtypes (FMU state)
CLIP_COUNTERS = {"thrust_clip_count": int, "thrust_clip_max": float, "joint_clip_count": int, "joint_clip_max": float}
#: PlantConfig's imperfection fields: FMU parameter = field name (type, unit, description)
IMPERFECTIONS = {
    "thrust_tau": (REAL, "s", ("first-order lag time constant tau of every jet's actual thrust behind its command [s]; "
                               "0: no lag")),
    "thrust_omega_n": (REAL, "rad/s", ("natural frequency omega_n of a second-order jet response [rad/s]; 0: none "
                                       "(not together with thrust_tau > 0)")),
    "thrust_zeta": (REAL, "1", "damping ratio zeta of the second-order jet response [1], > 0"),
    "thrust_rate_limit": (REAL, "N/s", "bound on |dT/dt| of every jet's actual thrust [N/s]; 0: no bound"),
    "thrust_noise_std": (REAL, "1", ("relative thrust noise: stationary std of T/T_noise_free - 1 [1], in [0, 1); 0: "
                                     "none")),
    "thrust_noise_bandwidth": (REAL, "1/s", ("cutoff frequency f_c of the thrust noise's first-order filter [1/s] "
                                             "(= Hz), in (0, 1/(2 dt)]")),
    "seed": (INTEGER, None, ("seed (integer >= 0) of the thrust noise's random generator, re-seeded at "
                             "initialization")),
    "fault_jet": (STRING, None, "name of the jet that weakens at fault_jet_t, or empty for none"),
    "fault_jet_T_max_fraction": (REAL, "1", ("T_max of the faulty jet after its fault as a fraction of the nominal "
                                             "[1], in [0, 1]; 0: flame-out")),
    "fault_jet_t": (REAL, "s", "time of the jet fault [s], >= 0"),
    "fault_joint": (STRING, None, ("name of the joint that freezes (held at its position, u2 ignored) at "
                                   "fault_joint_t, or empty for none")),
    "fault_joint_t": (REAL, "s", "time of the joint fault [s], >= 0"),
}


def plant_groups(joint_names: Iterable[str], jet_names: Iterable[str], home: np.ndarray) -> list[Group]:
    """Every variable of the plant FMU (value references in this order)."""
    d = _dart.PlantConfig()
    J, K = tuple(joint_names), tuple(jet_names)
    depends = ("dt", "joint_mode", "K_P_s", "K_I_s") + tuple(IMPERFECTIONS) + START

    def p(prefix: str, labels: tuple[str, ...], t: str, desc: str, unit: str | None = None, start: object = 0.0,
          **kw: Any) -> Group:
        return Group(prefix, labels, t, P, FIXED, desc, unit, start, **kw)

    def o(prefix: str, labels: tuple[str, ...], desc: str, unit: str) -> Group:
        return Group(prefix, labels, REAL, OUT, CONTINUOUS, desc, unit, initial=CALCULATED, depends=depends)

    groups: list[Group] = [
        p("dt", (), REAL, "physics step of DART [s]; every communication step is a multiple of it", "s",
          start=d.dt, min=1e-5, max=0.01),
        p("joint_mode", (), STRING, "joint actuation: 'ideal' (VELOCITY actuators, Assumption 1) or 'torque' "
          "(eq. 9 torque loop)", start=d.joint_mode, choices=_dart.JOINT_MODES),
        p("K_P_s", (), REAL, "eq. (9) gain on the joint-velocity error [1/s] (torque mode)", "1/s", start=d.K_P_s),
        p("K_I_s", (), REAL, "eq. (9) gain on the integral of the joint-velocity error [1/s2] (torque mode)",
          "1/s2", start=d.K_I_s),
    ]
    choices = {"fault_jet": ("",) + K, "fault_joint": ("",) + J}
    for name, (kind, unit, desc) in IMPERFECTIONS.items():
        groups.append(p(name, (), kind, desc, unit, start=getattr(d, name), choices=choices.get(name)))
    groups += [
        p("I_p_B0", XYZ, REAL, "start base position, {label} component [m], inertial frame I", "m"),
        p("I_R_B0", MAT3, REAL, "start base rotation matrix I_R_B element {label} (row, column) [1]; a rotation "
          "(orthonormal within 1e-9, det +1)", "1", start=np.eye(3).ravel()),
        p("I_v_B0", XYZ, REAL, "start base linear velocity, {label} component [m/s], inertial frame I", "m/s"),
        p("I_omega_B0", XYZ, REAL, "start base angular velocity, {label} component [rad/s], inertial frame I axes",
          "rad/s"),
        p("s0", J, REAL, "start position of joint {label} [rad], within its limits", "rad", start=home),
        p("ds0", J, REAL, "start velocity of joint {label} [rad/s]", "rad/s"),
        p("T0", K, REAL, "start thrust of jet {label} [N], within [T_min, T_max] of the jet", "N"),
        Group("u1", K, REAL, IN, CONTINUOUS, "u1 = dT/dt, thrust rate of jet {label} [N/s], held over the step "
              "(clipped to the jet's rate limit)", "N/s"),
        Group("u2", J, REAL, IN, CONTINUOUS, "u2 = ds*/dt, commanded velocity of joint {label} [rad/s], held over "
              "the step", "rad/s"),
        o("I_p_B", XYZ, "base (root_link) position I_p_B, {label} component [m], inertial frame I", "m"),
        o("I_q_B", QUAT, "base orientation I_R_B as a quaternion, {label} component (x, y, z, w), w >= 0 [1]", "1"),
        o("I_R_B", MAT3, "base rotation matrix I_R_B element {label} (row, column) [1], maps B to I", "1"),
        o("I_v_B", XYZ, "base linear velocity I_v_B, {label} component [m/s], inertial frame I", "m/s"),
        o("I_omega_B", XYZ, "base angular velocity I_omega_B, {label} component [rad/s], inertial frame I axes",
          "rad/s"),
        o("s", J, "position of joint {label} [rad]", "rad"),
        o("ds", J, "velocity of joint {label} [rad/s]", "rad/s"),
        o("T", K, "actual thrust of jet {label} [N], along its thrust axis", "N"),
        o("T_cmd", K, "commanded thrust of jet {label} [N] (the integral of u1; equals T without a jet "
          "imperfection)", "N"),
        o("I_p_G", XYZ, "centre of mass I_p_G (DART), {label} component [m], inertial frame I", "m"),
        o("I_v_G", XYZ, "centre-of-mass velocity I_v_G (DART), {label} component [m/s], inertial frame I", "m/s"),
    ]
    groups += [o(f"jet_p_{k}", XYZ, f"application point of jet {k}, {{label}} component [m], inertial frame I", "m")
               for k in K]
    groups += [o(f"jet_l_{k}", XYZ, f"unit thrust direction of jet {k}, {{label}} component [1], inertial frame I",
                 "1") for k in K]
    groups.append(Group("rate_saturations", (), INTEGER, OUT, DISCRETE, "physics steps so far in which some "
                        "|u1| exceeded its jet's rate limit (clipped)", start=0, initial=EXACT))
    groups.append(Group("thrust_clip_max", K, REAL, OUT, DISCRETE, "largest |clipped - unclipped| so far of jet "
                        "{label}'s thrust update T <- clip(T + rate dt, T_min, T_max) [N]", "N", start=0.0,
                        initial=EXACT))
    groups.append(Group("joint_clip_max", J, REAL, OUT, DISCRETE, "largest change so far of joint {label}'s "
                        "commanded velocity by its position-limit clip [rad/s]", "rad/s", start=0.0,
                        initial=EXACT))
    groups += [Group(f"thrust_clip_count_{k}", (), INTEGER, OUT, DISCRETE, "physics steps so far in which the clip "
                     f"to [T_min, T_max] changed jet {k}'s thrust", start=0, initial=EXACT) for k in K]
    groups += [Group(f"joint_clip_count_{j}", (), INTEGER, OUT, DISCRETE, "physics steps so far in which the "
                     f"position limit of joint {j} changed its commanded velocity", start=0, initial=EXACT)
               for j in J]
    groups += [Group(f"thrust_rate_limit_count_{k}", (), INTEGER, OUT, DISCRETE, "physics steps so far in which "
                     f"the thrust_rate_limit changed jet {k}'s actual thrust", start=0, initial=EXACT)
               for k in K]
    groups += [Group(f"thrust_bound_clip_count_{k}", (), INTEGER, OUT, DISCRETE, "physics steps so far in which "
                     f"jet {k}'s actual thrust was clipped to its bounds (reduced after a jet fault)", start=0,
                     initial=EXACT) for k in K]
    return groups


def start_values(start: dict[str, Any], config: _dart.PlantConfig, joint_names: Sequence[str],
                 jet_names: Sequence[str]) -> dict[str, float | str]:
    """FMU parameter values {variable name: value} for a start state (JetPlant.reset keywords:
    I_p_B, I_R_B, s, I_v_B, I_omega_B, ds, T; missing ones are zero, s = home is required)
    and a PlantConfig. The imperfection parameters are included where they differ from their
    defaults (so a perfect plant's values are what they always were)."""
    out: dict[str, float | str] = {"dt": float(config.dt), "joint_mode": config.joint_mode,
                                   "K_P_s": float(config.K_P_s), "K_I_s": float(config.K_I_s)}
    default = type(config)()
    for name, (kind, _, _) in IMPERFECTIONS.items():
        value = getattr(config, name)
        if value != getattr(default, name):
            out[name] = float(value) if kind == REAL else int(value) if kind == INTEGER else str(value)
    n, m = len(joint_names), len(jet_names)
    zero = {"I_p_B": np.zeros(3), "I_R_B": np.eye(3), "I_v_B": np.zeros(3), "I_omega_B": np.zeros(3),
            "ds": np.zeros(n), "T": np.zeros(m)}
    labels = {"I_p_B": XYZ, "I_R_B": MAT3, "I_v_B": XYZ, "I_omega_B": XYZ, "s": joint_names, "ds": joint_names,
              "T": jet_names}
    for key, labs in labels.items():
        v = start.get(key)
        if v is None and key not in zero:
            raise ValueError(f"start state: '{key}' is required (joint positions [rad], {n} values)")
        v = zero[key] if v is None else np.asarray(v, dtype=float).ravel()
        out.update({f"{key}0_{lab}": float(x) for lab, x in zip(labs, v)})
    return out


def quat_from_rotation_vector(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of DART's rotation vector r (|r| <= pi gives w >= 0)."""
    theta = math.sqrt(float(r @ r))
    k = 0.5 - theta * theta / 48.0 if theta < 1e-6 else math.sin(0.5 * theta) / theta  # sin(θ/2)/θ
    return np.array([k * r[0], k * r[1], k * r[2], math.cos(0.5 * theta)])


class JetcubPlant(Fmi2Slave):
    """The jet-powered iCub in DART (plant.dart_plant.JetPlant) as an FMI 2.0 CS slave."""

    author = "jetcub"
    description = ("DART simulation of the jet-powered iCub: inputs thrust rates and joint-velocity commands, "
                   "outputs the state")
    single_quantum = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.urdf = self.resource(URDF_NAME)
        self.plant = _dart.JetPlant(self.urdf)  # default config: names, limits; rebuilt at initialization
        pl = self.plant
        self.jet_names = [j.name for j in pl.jets]
        for g in plant_groups(pl.joint_names, self.jet_names, pl.home):
            self.declare(g)
        self.default_experiment = DefaultExperiment(start_time=0.0, step_size=0.01)
        self._write_outputs()

    # --- helpers ------------------------------------------------------------------------------
    def _config(self) -> _dart.PlantConfig:
        v = self.values
        return _dart.PlantConfig(dt=v["dt"], joint_mode=v["joint_mode"], K_P_s=v["K_P_s"], K_I_s=v["K_I_s"],
                                 **{name: v[name] for name in IMPERFECTIONS})

    def _start(self, plant: _dart.JetPlant) -> None:
        x = self.values
        plant.reset(I_p_B=x["I_p_B0"], I_R_B=x["I_R_B0"].reshape(3, 3), s=x["s0"], I_v_B=x["I_v_B0"],
                    I_omega_B=x["I_omega_B0"], ds=x["ds0"], T=x["T0"])

    def _write_outputs(self) -> None:
        pl, x = self.plant, self.values
        ps = pl.state()
        x["I_p_B"][:], x["I_R_B"][:] = ps.I_p_B, ps.I_R_B.ravel()
        x["I_q_B"][:] = quat_from_rotation_vector(pl.skel.getPositions()[:3])
        x["I_v_B"][:], x["I_omega_B"][:] = ps.I_v_B, ps.I_omega_B
        x["s"][:], x["ds"][:], x["T"][:] = ps.s, ps.ds, ps.T
        x["T_cmd"][:] = pl.T_cmd
        x["I_p_G"][:], x["I_v_G"][:] = pl.com(), pl.com_velocity()
        p, l = pl.jet_frames()
        for k, name in enumerate(self.jet_names):
            x[f"jet_p_{name}"][:], x[f"jet_l_{name}"][:] = p[k], l[k]
        x["rate_saturations"] = int(pl.rate_saturations)
        x["thrust_clip_max"][:], x["joint_clip_max"][:] = pl.thrust_clip_max, pl.joint_clip_max
        for name, count in zip(self.jet_names, pl.thrust_clip_count.tolist()):
            x[f"thrust_clip_count_{name}"] = count
        for name, count in zip(pl.joint_names, pl.joint_clip_count.tolist()):
            x[f"joint_clip_count_{name}"] = count
        for name, rl, bc in zip(self.jet_names, pl.thrust_rate_limit_count.tolist(),
                                pl.thrust_bound_clip_count.tolist()):
            x[f"thrust_rate_limit_count_{name}"], x[f"thrust_bound_clip_count_{name}"] = rl, bc

    # JetPlant has no state API: these read/write exactly what JetPlant.advance depends on.
    def _snapshot(self) -> dict[str, Any]:
        pl = self.plant
        return {"positions": [float(v) for v in pl.skel.getPositions()],
                "velocities": [float(v) for v in pl.skel.getVelocities()], "T": [float(v) for v in pl.T],
                "z_s": [float(v) for v in pl.z_s], "steps": int(pl.steps),
                "rate_saturations": int(pl.rate_saturations), "world_time": float(pl.world.getTime()),
                "clips": {name: getattr(pl, name).tolist() for name in CLIP_COUNTERS},
                "imperfections": pl.imperfection_state()}

    def _restore(self, snap: dict[str, Any]) -> None:
        pl = self.plant
        pl.skel.setPositions(np.array(snap["positions"]))
        pl.skel.setVelocities(np.array(snap["velocities"]))
        pl.skel.clearExternalForces()
        pl.world.setTime(snap["world_time"])
        pl.T = np.array(snap["T"], dtype=float)
        pl.z_s = np.array(snap["z_s"], dtype=float)
        pl.steps, pl.rate_saturations = int(snap["steps"]), int(snap["rate_saturations"])
        for name, dtype in CLIP_COUNTERS.items():
            setattr(pl, name, np.array(snap["clips"][name], dtype=dtype))
        pl.set_imperfection_state(snap["imperfections"])  # after steps: a joint fault follows them

    # --- FMI hooks ----------------------------------------------------------------------------
    def preview(self) -> None:
        """The outputs of the start state set by the parameters."""
        try:
            self._start(self.plant)
            self._write_outputs()
        except ValueError:
            pass  # an invalid start state is reported by fmi2ExitInitializationMode

    def initialize(self) -> None:
        """The plant of the parameters' PlantConfig (rebuilt if it changed), reset to the start state."""
        config = self._config()
        plant = _dart.JetPlant(self.urdf, config) if config != self.plant.config else self.plant
        self._start(plant)
        self.plant, self.quantum = plant, config.dt
        self._write_outputs()

    def apply_tunables(self) -> None:
        """No tunable parameters."""

    def step(self, n_quanta: int) -> None:
        """``n_quanta`` physics steps with the inputs held; undone if the plant fails."""
        x = self.values
        before = self._snapshot()
        try:
            self.plant.advance(x["u1"].copy(), x["u2"].copy(), n_quanta)
        except _dart.PlantDiverged as exc:
            self._restore(before)
            raise SlaveError(f"{exc}; the step was undone") from None
        except Exception:
            self._restore(before)
            raise
        self._write_outputs()

    def save_state(self) -> dict[str, Any]:
        """Everything JetPlant.advance reads or counts (see the module docstring)."""
        return self._snapshot()

    def load_state(self, state: dict[str, Any]) -> None:
        """The saved plant state (the plant rebuilt first if the parameters' PlantConfig differs)."""
        config = self._config()
        if config != self.plant.config:
            self.plant = _dart.JetPlant(self.urdf, config)
            self.quantum = config.dt
        self._restore(state)
        self._write_outputs()
