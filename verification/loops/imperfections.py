"""The imperfection axes of the robustness margins, and one imperfect loop's configuration.

An *imperfection* is a set of magnitudes on named axes, e.g. ``{"jet-lag": 0.05, "meas-delay": 1}``
(or the text ``"jet-lag=0.05,meas-delay=1"`` of a replay command). :func:`loop_config` turns it
into what the loops take: the plant's URDF (a perturbed robot for the model axes), the
controller's URDF (always the nominal robot), a :class:`plant.dart_plant.PlantConfig` and a
:class:`plant.sensors.InterfaceConfig`. Magnitude 0 on every axis is the perfect loop, exactly.

Each :class:`Axis` states its bracket [0, hi] (the magnitudes the margin search explores), its
tolerance (the bisection stops when the bracket around the first failure is that narrow) or, for
an integer axis, its values, and what its magnitude sets. Axes (``AXES``; the jets named in
``AXIS_JETS``):

==============  =====================================================================================
jet-lag         PlantConfig.thrust_tau = m [s]: first-order lag of every jet's actual thrust
meas-delay      InterfaceConfig.measurement_delay = m control periods (10 ms each), 0..3
cmd-delay       InterfaceConfig.command_delay = m control periods, 0..1
att-noise       InterfaceConfig.attitude_noise_deg = m [deg]: body-frame attitude noise σ
gyro-noise      InterfaceConfig.omega_noise = m [rad/s]: angular-velocity noise σ per component
joint-noise     InterfaceConfig.joint_position_noise = m [rad] and joint_velocity_noise = 10 m [rad/s]
thrust-noise    PlantConfig.thrust_noise_std = m [1]: relative actual-thrust noise σ, 10 Hz band
mass            ModelPerturbation.mass_percent = m [%]: the plant is m % heavier than the model
inertia         ModelPerturbation.inertia_scale = 1 + m [1]: every link's inertia (1 + m) x the model's
jet-tilt        JetPerturbation(tilt_deg = m) of one jet about its frame's y axis [deg]
jet-offset      JetPerturbation(offset = (0, m, 0)) of one jet [m], perpendicular to its thrust axis
weak-jet        PlantConfig.fault_jet: one jet gives at most (1 − m) of its T_max from t = 0 [1]
==============  =====================================================================================

``flameout`` (value ``JET@T``: a jet's flame-out at time T [s]) is not a margin axis: it is the
fault of the FAULT-FLAMEOUT runs, accepted here so one replay grammar covers them. Noise draws
come from ``seed`` (the same seed at every magnitude: the noise path is scaled, not redrawn, so
a run is a continuous function of the magnitude). This module imports no simulation package
at import time (the registry reads ``AXES``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # at import time no simulation package (module docstring)
    from plant.dart_plant import PlantConfig
    from plant.sensors import InterfaceConfig

#: the jets the single-jet axes act on: tilt and offset on an arm jet (the arm jets saturate at
#: 130 N in Tasks 1 and 3: the smallest headroom), the weak engine on a foot jet (peak 165 N of 220 N)
AXIS_JETS = {"jet-tilt": "left_arm", "jet-offset": "left_arm", "weak-jet": "right_foot"}
#: joint-noise: the joint-velocity noise σ per unit of joint-position noise σ [1/s]
JOINT_VELOCITY_NOISE_RATIO = 10.0
#: the replay key of a jet's flame-out (not a margin axis; see the module docstring)
FLAMEOUT = "flameout"


@dataclass(frozen=True)
class Axis:
    """One imperfection axis: ``name`` (replay key), ``rid`` (its MARGIN-... verdict), ``title``,
    ``symbol`` and ``unit`` of the magnitude, bracket [0, ``hi``], bisection ``tol`` (same unit),
    ``values`` (an integer axis: every value is flown, no bisection), ``side`` (plant, interface or
    model), ``quick_hi`` / ``quick_tol`` (the --quick search)."""

    name: str
    rid: str
    title: str
    symbol: str
    unit: str
    hi: float
    tol: float
    side: str
    values: tuple[int, ...] | None = None
    quick_hi: float | None = None
    quick_tol: float | None = None

    def fmt(self, m: float) -> str:
        """``symbol = m unit`` with the precision of the tolerance."""
        if self.values is not None:
            return f"{self.symbol} = {int(round(m))}{'' if not self.unit else ' ' + self.unit}"
        digits = max(0, -math.floor(math.log10(self.tol)) + 1) if self.tol > 0 else 3
        return f"{self.symbol} = {m:.{digits}f}{'' if not self.unit else ' ' + self.unit}"

    def bracket_text(self, quick: bool = False) -> str:
        if self.values is not None:
            return f"{self.symbol} ∈ {{{', '.join(str(v) for v in self.values)}}} {self.unit}".rstrip()
        hi = self.quick_hi if quick and self.quick_hi is not None else self.hi
        tol = self.quick_tol if quick and self.quick_tol is not None else self.tol
        return f"{self.symbol} ∈ [0, {hi:g}] {self.unit}, tolerance {tol:g} {self.unit}".replace("  ", " ")


AXES: tuple[Axis, ...] = (
    Axis("jet-lag", "MARGIN-JET-LAG", "jet lag (first-order, every jet)", "τ", "s", 0.3, 0.005, "plant",
         quick_hi=0.5, quick_tol=0.125),
    Axis("meas-delay", "MARGIN-MEAS-DELAY", "measurement delay", "k", "periods", 3, 1, "interface",
         values=(0, 1, 2, 3)),
    Axis("cmd-delay", "MARGIN-CMD-DELAY", "command delay", "d", "periods", 1, 1, "interface", values=(0, 1)),
    Axis("att-noise", "MARGIN-ATT-NOISE", "attitude sensor noise (σ per body axis)", "σ_R", "deg", 3.0, 0.05,
         "interface"),
    Axis("gyro-noise", "MARGIN-GYRO-NOISE", "angular-velocity sensor noise (σ per axis)", "σ_ω", "rad/s", 0.45, 0.01,
         "interface"),
    Axis("joint-noise", "MARGIN-JOINT-NOISE", "joint sensor noise (σ_s; σ_ṡ = 10 σ_s)", "σ_s", "rad", 0.03, 0.0005,
         "interface"),
    Axis("thrust-noise", "MARGIN-THRUST-NOISE", "actual-thrust noise (relative σ, 10 Hz band)", "σ_T", "", 0.2, 0.0025,
         "plant"),
    Axis("mass", "MARGIN-MASS", "plant heavier than the controller's model", "Δm", "%", 3.0, 0.05, "model",
         quick_hi=2.0, quick_tol=0.5),
    Axis("inertia", "MARGIN-INERTIA", "plant link inertias larger than the model's (× (1 + m))", "ΔI", "", 3.0, 0.05,
         "model"),
    Axis("jet-tilt", "MARGIN-JET-TILT", f"{AXIS_JETS['jet-tilt']} jet axis tilted (about its frame's y)", "θ", "deg",
         6.0, 0.1, "model"),
    Axis("jet-offset", "MARGIN-JET-OFFSET", f"{AXIS_JETS['jet-offset']} jet moved ⊥ its thrust (frame y)", "δ", "m",
         0.045, 0.001, "model"),
    Axis("weak-jet", "MARGIN-WEAK-JET", f"{AXIS_JETS['weak-jet']} jet weak from t = 0 (T_max lost)", "w", "", 0.9,
         0.02, "plant"),
)
BY_NAME = {a.name: a for a in AXES}


def parse_spec(text: str) -> dict:
    """``"jet-lag=0.05,meas-delay=1,flameout=left_arm@5"`` -> {"jet-lag": 0.05, "meas-delay": 1.0,
    "flameout": ("left_arm", 5.0)}; ValueError naming the bad item. An empty text is no imperfection."""
    out: dict = {}
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"imperfection '{item}': expected AXIS=VALUE (axes: {', '.join(BY_NAME)}, {FLAMEOUT})")
        if key == FLAMEOUT:
            jet, at, t = value.partition("@")
            try:
                out[key] = (jet.strip(), float(t) if at else 0.0)
            except ValueError:
                raise ValueError(f"imperfection '{item}': expected {FLAMEOUT}=JET@TIME [s]") from None
            continue
        if key not in BY_NAME:
            raise ValueError(f"imperfection '{item}': unknown axis {key!r}; expected one of {', '.join(BY_NAME)}, "
                             f"{FLAMEOUT}")
        try:
            m = float(value)
        except ValueError:
            raise ValueError(f"imperfection '{item}': value {value!r} is not a number") from None
        if not math.isfinite(m) or m < 0:
            raise ValueError(f"imperfection '{item}': expected a finite magnitude >= 0")
        out[key] = m
    return out


def spec_text(imperfection: dict) -> str:
    """The inverse of :func:`parse_spec` (``repr`` of the floats: exact)."""
    parts = []
    for k, v in imperfection.items():
        parts.append(f"{k}={v[0]}@{v[1]!r}" if k == FLAMEOUT else f"{k}={float(v)!r}")
    return ",".join(parts)


@dataclass(frozen=True)
class LoopConfig:
    """What the loops take for one imperfection: ``urdf`` (the plant's robot), ``controller_urdf``
    (the nominal robot when the plant's is perturbed, else None), ``plant_config``, ``interface``
    (None when perfect)."""

    urdf: Path
    controller_urdf: Path | None
    plant_config: PlantConfig
    interface: InterfaceConfig | None


def loop_config(imperfection: dict, seed: int = 0, joint_mode: str = "ideal") -> LoopConfig:
    """The loop configuration of ``imperfection`` ({axis name: magnitude}, see the module docstring;
    ``seed`` for every noise; magnitudes outside an axis's valid range raise the configuration's
    own ValueError). Every magnitude 0: the perfect loop (nominal URDF, PlantConfig(), no interface)."""
    from plant.dart_plant import PlantConfig
    from plant.sensors import InterfaceConfig
    from verification.robot.spec import JetPerturbation, ModelPerturbation, RobotSpec
    from verification.robot.urdf import urdf_path

    unknown = [k for k in imperfection if k not in BY_NAME and k != FLAMEOUT]
    if unknown:
        raise ValueError(f"imperfection axes {unknown} unknown; expected some of {', '.join(BY_NAME)}, {FLAMEOUT}")
    m = {k: v for k, v in imperfection.items() if k != FLAMEOUT and float(v) != 0.0}
    for k, v in m.items():
        ax = BY_NAME[k]
        if ax.values is not None and float(v) not in ax.values:
            raise ValueError(f"imperfection '{k}' = {v!r}; expected one of {ax.values} {ax.unit}")
    plant: dict = {}
    if "jet-lag" in m:
        plant["thrust_tau"] = float(m["jet-lag"])
    if "thrust-noise" in m:
        plant.update(thrust_noise_std=float(m["thrust-noise"]), seed=seed)
    if "weak-jet" in m:
        plant.update(fault_jet=AXIS_JETS["weak-jet"], fault_jet_T_max_fraction=max(0.0, 1.0 - float(m["weak-jet"])),
                     fault_jet_t=0.0)
    if FLAMEOUT in imperfection:
        if "weak-jet" in m:
            raise ValueError("imperfection: 'flameout' and 'weak-jet' both set a jet fault; expected one of them")
        jet, t_f = imperfection[FLAMEOUT]
        plant.update(fault_jet=jet, fault_jet_T_max_fraction=0.0, fault_jet_t=float(t_f))
    iface: dict = {}
    if "meas-delay" in m:
        iface["measurement_delay"] = int(m["meas-delay"])
    if "cmd-delay" in m:
        iface["command_delay"] = int(m["cmd-delay"])
    if "att-noise" in m:
        iface["attitude_noise_deg"] = float(m["att-noise"])
    if "gyro-noise" in m:
        iface["omega_noise"] = float(m["gyro-noise"])
    if "joint-noise" in m:
        iface.update(joint_position_noise=float(m["joint-noise"]),
                     joint_velocity_noise=JOINT_VELOCITY_NOISE_RATIO * float(m["joint-noise"]))
    if any(k in m for k in ("att-noise", "gyro-noise", "joint-noise")):
        iface["seed"] = seed
    pert: dict = {}
    if "mass" in m:
        pert["mass_percent"] = float(m["mass"])
    if "inertia" in m:
        pert["inertia_scale"] = 1.0 + float(m["inertia"])
    jets: dict = {}
    if "jet-tilt" in m:
        jets.setdefault(AXIS_JETS["jet-tilt"], {}).update(tilt_deg=float(m["jet-tilt"]), tilt_axis=(0.0, 1.0, 0.0))
    if "jet-offset" in m:
        jets.setdefault(AXIS_JETS["jet-offset"], {}).update(offset=(0.0, float(m["jet-offset"]), 0.0))
    if jets:
        pert["jets"] = tuple(JetPerturbation(name, **kw) for name, kw in sorted(jets.items()))
    nominal = RobotSpec()
    urdf, controller_urdf = urdf_path(nominal), None
    if pert:
        urdf, controller_urdf = urdf_path(RobotSpec(perturbation=ModelPerturbation(**pert))), urdf
    return LoopConfig(urdf, controller_urdf, PlantConfig(joint_mode=joint_mode, **plant),
                      InterfaceConfig(**iface) if iface else None)


__all__ = ["AXES", "AXIS_JETS", "BY_NAME", "FLAMEOUT", "Axis", "LoopConfig", "loop_config", "parse_spec", "spec_text"]
