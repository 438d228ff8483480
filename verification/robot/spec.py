"""The robot's specification: which iCub, which joints it controls, its home posture and its four
jet engines (:class:`JetSpec`, :class:`RobotSpec`), optionally perturbed away from the nominal
robot (:class:`ModelPerturbation`), validated on construction and readable from TOML
(:func:`spec_from_toml`). :mod:`verification.robot.urdf` turns a spec into the one URDF file
both engines load.

Units: metres, radians, kilograms, newtons, seconds.
"""


from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SOURCE_MODEL = "iCubGazeboV2_5"

#: Joints controlled by the flight controller, in the order used everywhere in jetcub
#: (this is also the URDF/pinocchio/DART order of the generated model; both sides map by name).
CONTROLLED_JOINTS: tuple[str, ...] = (
    "torso_pitch", "torso_roll", "torso_yaw",
    "l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow", "l_wrist_prosup",
    "r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow", "r_wrist_prosup",
    "l_hip_pitch", "l_hip_roll", "l_hip_yaw", "l_knee", "l_ankle_pitch", "l_ankle_roll",
    "r_hip_pitch", "r_hip_roll", "r_hip_yaw", "r_knee", "r_ankle_pitch", "r_ankle_roll",
)

#: Revolute joints of the source model frozen at 0 (not used by the flight controller).
FIXED_JOINTS: tuple[str, ...] = (
    "neck_pitch", "neck_roll", "neck_yaw",
    "l_wrist_pitch", "l_wrist_yaw", "r_wrist_pitch", "r_wrist_yaw",
)

#: Massless frames kept in the generated model (everything else massless and leaf goes).
#: Empty: the soles are not used in flight, and a massless body makes DART warn of a
#: "zero mass ... can cause segfault" at every load. Jets hang from massive links.
KEPT_FRAMES: tuple[str, ...] = ()

#: Home posture [rad] in which hover is feasible with root_link upright (roll = pitch = 0):
#: arms forward and down so the hand jets point mostly downwards (thrust up), legs straight.
#: Torso leaned 28° forward, upper arms slightly forward and out, elbows bent 23°, knees bent
#: 11°. Found once by the least-squares search :func:`verification.robot.trim.search_home`
#: (trim residual of A(q) T = m g e3 with root_link level, rounded to 1e-6 rad: 7e-5 N;
#: thrusts ~70 N per arm jet, ~126 N per foot jet; thrust axes' world z > 0.98).
#: ``jetcub model info`` recomputes and prints the residual.
HOME_POSTURE: dict[str, float] = {
    "torso_pitch": 0.48556, "torso_roll": 0.0, "torso_yaw": 0.0,
    "l_shoulder_pitch": -0.156114, "l_shoulder_roll": 0.208776, "l_shoulder_yaw": 0.0,
    "l_elbow": 0.402129, "l_wrist_prosup": 0.0,
    "r_shoulder_pitch": -0.156421, "r_shoulder_roll": 0.208904, "r_shoulder_yaw": 0.0,
    "r_elbow": 0.401953, "r_wrist_prosup": 0.0,
    "l_hip_pitch": 0.05085, "l_hip_roll": 0.0, "l_hip_yaw": 0.0,
    "l_knee": -0.200645, "l_ankle_pitch": -0.081204, "l_ankle_roll": 0.0,
    "r_hip_pitch": 0.050672, "r_hip_roll": 0.0, "r_hip_yaw": 0.0,
    "r_knee": -0.200782, "r_ankle_pitch": -0.08102, "r_ankle_roll": 0.0,
}


@dataclass(frozen=True)
class JetSpec:
    """One jet engine rigidly mounted on the robot.

    Fields (SI units):
      name: identifier, unique among jets (``left_arm`` ...).
      parent_frame: link or frame of the source URDF the jet is mounted on.
      xyz: position of the jet frame in ``parent_frame`` [m].
      rpy: orientation of the jet frame in ``parent_frame``, URDF roll-pitch-yaw [rad].
      axis: unit direction, in the jet frame, of the thrust FORCE ON THE ROBOT.
      mass: turbine mass [kg], > 0.
      radius, length: solid-cylinder size used for the turbine's inertia [m], > 0.
      T_min, T_max: thrust bounds [N], 0 <= T_min < T_max.
      rate_max: bound on |dT/dt| [N/s], > 0.
    """

    name: str
    parent_frame: str
    axis: tuple[float, float, float]
    mass: float
    T_max: float
    radius: float
    length: float
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    T_min: float = 0.0
    rate_max: float = 100.0

    def __post_init__(self) -> None:
        def bad(field_name: str, value: object, expected: str) -> ValueError:
            return ValueError(f"JetSpec '{self.name}': field '{field_name}' = {value!r}; expected {expected}")

        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise bad("name", self.name, "a non-empty identifier")
        if not isinstance(self.parent_frame, str) or not self.parent_frame:
            raise bad("parent_frame", self.parent_frame, "a frame name of the source URDF")
        for fname in ("axis", "xyz", "rpy"):
            v = getattr(self, fname)
            try:
                arr = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise bad(fname, v, "3 finite numbers") from None
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise bad(fname, v, "3 finite numbers")
            object.__setattr__(self, fname, tuple(float(x) for x in arr))
        if abs(np.linalg.norm(self.axis) - 1.0) > 1e-9:
            raise bad("axis", self.axis, "a unit vector (norm 1)")
        for fname in ("mass", "radius", "length", "T_max", "rate_max"):
            v = getattr(self, fname)
            if not _is_finite_number(v) or v <= 0:
                raise bad(fname, v, "a finite number > 0")
        if not _is_finite_number(self.T_min) or self.T_min < 0:
            raise bad("T_min", self.T_min, "a finite number >= 0")
        if self.T_max <= self.T_min:
            raise bad("T_max", self.T_max, f"a value > T_min = {self.T_min}")

    def inertia_jet_frame(self) -> np.ndarray:
        """Solid-cylinder inertia about the turbine's CoM (jet frame origin), jet-frame axes [kg m²]."""
        a = np.asarray(self.axis)
        i_axial = 0.5 * self.mass * self.radius**2
        i_trans = self.mass * (3 * self.radius**2 + self.length**2) / 12.0
        return i_trans * (np.eye(3) - np.outer(a, a)) + i_axial * np.outer(a, a)


def _is_finite_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


# JetCat P130-RX class on the arms (130 N, ~1.4 kg), P220-RXi on the feet (220 N, 1.91 kg).
# Cylinder sizes from the manufacturers' outline drawings, rounded.
DEFAULT_JETS: tuple[JetSpec, ...] = (
    JetSpec("left_arm", "l_hand_dh_frame", (-1.0, 0.0, 0.0), mass=1.4, T_max=130.0, radius=0.055, length=0.30),
    JetSpec("right_arm", "r_hand_dh_frame", (-1.0, 0.0, 0.0), mass=1.4, T_max=130.0, radius=0.055, length=0.30),
    JetSpec("left_foot", "l_foot_dh_frame", (1.0, 0.0, 0.0), mass=1.91, T_max=220.0, radius=0.0625, length=0.35),
    JetSpec("right_foot", "r_foot_dh_frame", (1.0, 0.0, 0.0), mass=1.91, T_max=220.0, radius=0.0625, length=0.35),
)


def _vector3(owner: str, field_name: str, v: object, unit: str) -> tuple[float, float, float]:
    """3 finite numbers as a tuple of floats, else ValueError naming ``owner`` and the field."""
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}: field '{field_name}' = {v!r}; expected 3 finite numbers [{unit}]")
    x, y, z = (float(c) for c in arr)
    return x, y, z


@dataclass(frozen=True)
class LinkPerturbation:
    """A link whose centre of mass is not where the nominal model has it.

    Fields:
      link: a link with mass of the generated model (a source link such as ``chest``, or a jet
        link ``jet_<name>``).
      com_offset: added to the link's CoM position, in the LINK frame [m] (the inertia about the
        CoM is unchanged).
    """

    link: str
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.link, str) or not self.link:
            raise ValueError(f"LinkPerturbation: field 'link' = {self.link!r}; expected a link name")
        object.__setattr__(self, "com_offset", _vector3(f"LinkPerturbation '{self.link}'", "com_offset",
                                                        self.com_offset, "m"))


@dataclass(frozen=True)
class JetPerturbation:
    """A jet mounted differently from its :class:`JetSpec`.

    Fields:
      jet: a jet name of the spec.
      tilt_deg: rotation of the whole turbine (thrust axis, inertia) about ``tilt_axis`` [deg],
        |tilt_deg| <= 90: the jet frame becomes X_jet · Rot(tilt_axis, tilt_deg), so the thrust
        direction a turns into Rot(tilt_axis, tilt_deg) a (by exactly tilt_deg when tilt_axis ⊥ a).
      tilt_axis: the rotation axis in the (nominal) JET frame, a nonzero vector (stored normalized).
      offset: added to the jet's position, in ``parent_frame`` axes [m] (like ``JetSpec.xyz``).
    """

    jet: str
    tilt_deg: float = 0.0
    tilt_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        owner = f"JetPerturbation '{self.jet}'"
        if not isinstance(self.jet, str) or not self.jet:
            raise ValueError(f"JetPerturbation: field 'jet' = {self.jet!r}; expected a jet name")
        if not _is_finite_number(self.tilt_deg) or abs(self.tilt_deg) > 90:
            raise ValueError(f"{owner}: field 'tilt_deg' = {self.tilt_deg!r}; expected a finite angle in "
                             "[-90, 90] deg")
        axis = np.asarray(_vector3(owner, "tilt_axis", self.tilt_axis, "1"))
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise ValueError(f"{owner}: field 'tilt_axis' = {self.tilt_axis!r}; expected a nonzero direction")
        object.__setattr__(self, "tilt_axis", tuple(float(x) for x in axis / norm))
        object.__setattr__(self, "tilt_deg", float(self.tilt_deg))
        object.__setattr__(self, "offset", _vector3(owner, "offset", self.offset, "m"))

    def rotation(self) -> np.ndarray:
        """Rot(tilt_axis, tilt_deg) (3x3), in the jet frame (Rodrigues)."""
        a = np.asarray(self.tilt_axis)
        th = math.radians(self.tilt_deg)
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * K @ K


@dataclass(frozen=True)
class ModelPerturbation:
    """How a (plant's) robot differs from the nominal one (step 5 of the module docstring).

    Fields:
      mass_percent: every link's mass, jets included, and its inertia (same geometry) scaled by
        (1 + mass_percent/100) [%], in (-100, 100]: the total mass changes by exactly that
        percentage, the links' and the robot's CoM do not move.
      inertia_scale: every link's rotational inertia about its CoM scaled by this factor [1], > 0
        (on top of mass_percent; masses unchanged).
      links: :class:`LinkPerturbation` s (CoM offsets), one per link at most.
      jets: :class:`JetPerturbation` s (tilts, position offsets), one per jet at most.
    """

    mass_percent: float = 0.0
    inertia_scale: float = 1.0
    links: tuple[LinkPerturbation, ...] = ()
    jets: tuple[JetPerturbation, ...] = ()

    def __post_init__(self) -> None:
        if not _is_finite_number(self.mass_percent) or not -100 < self.mass_percent <= 100:
            raise ValueError(f"ModelPerturbation: field 'mass_percent' = {self.mass_percent!r}; expected a "
                             "percentage in (-100, 100] [%]")
        if not _is_finite_number(self.inertia_scale) or self.inertia_scale <= 0:
            raise ValueError(f"ModelPerturbation: field 'inertia_scale' = {self.inertia_scale!r}; expected a "
                             "finite factor > 0 [1]")
        for name, cls, key in (("links", LinkPerturbation, "link"), ("jets", JetPerturbation, "jet")):
            items = tuple(getattr(self, name))
            if not all(isinstance(x, cls) for x in items):
                raise ValueError(f"ModelPerturbation: field '{name}' = {items!r}; expected {cls.__name__} objects")
            keys = [getattr(x, key) for x in items]
            if len(set(keys)) != len(keys):
                raise ValueError(f"ModelPerturbation: field '{name}' names {keys}; expected each {key} once")
            object.__setattr__(self, name, items)

    @property
    def mass_factor(self) -> float:
        """1 + mass_percent / 100 [1]."""
        return 1.0 + self.mass_percent / 100.0


@dataclass(frozen=True)
class RobotSpec:
    """Everything the generated URDF depends on.

    Fields:
      jets: the jets, in the order used everywhere (thrust vector T follows it).
      home: home joint positions [rad] for all of :data:`CONTROLLED_JOINTS`.
      perturbation: None (the nominal robot), or a :class:`ModelPerturbation` that makes this
        robot differ from the nominal one (a plant whose controller has the nominal model:
        ``urdf_path(spec)`` for the plant, ``urdf_path(spec.nominal())`` for the controller).
    """

    jets: tuple[JetSpec, ...] = DEFAULT_JETS
    home: tuple[tuple[str, float], ...] = field(default_factory=lambda: tuple(HOME_POSTURE.items()))
    perturbation: ModelPerturbation | None = None

    def __post_init__(self) -> None:
        names = [j.name for j in self.jets]
        if len(names) == 0:
            raise ValueError("RobotSpec: field 'jets' is empty; expected at least one JetSpec")
        if len(set(names)) != len(names):
            raise ValueError(f"RobotSpec: field 'jets' has duplicate names {names}; expected unique names")
        pert = self.perturbation
        if pert is not None:
            if not isinstance(pert, ModelPerturbation):
                raise ValueError(f"RobotSpec: field 'perturbation' = {pert!r}; expected None or a ModelPerturbation")
            unknown = [jp.jet for jp in pert.jets if jp.jet not in names]
            if unknown:
                raise ValueError(f"RobotSpec: field 'perturbation' perturbs jets {unknown}; expected jets of the "
                                 f"spec {names}")
        home = dict(self.home)
        if set(home) != set(CONTROLLED_JOINTS):
            missing = sorted(set(CONTROLLED_JOINTS) - set(home))
            extra = sorted(set(home) - set(CONTROLLED_JOINTS))
            raise ValueError(f"RobotSpec: field 'home' missing joints {missing}, unknown joints {extra}")
        for k, v in home.items():
            if not _is_finite_number(v):
                raise ValueError(f"RobotSpec: field 'home' joint '{k}' = {v!r}; expected a finite number [rad]")

    def home_vector(self) -> np.ndarray:
        """Home joint positions s [rad], in :data:`CONTROLLED_JOINTS` order."""
        home = dict(self.home)
        return np.array([home[n] for n in CONTROLLED_JOINTS])

    def nominal(self) -> RobotSpec:
        """This spec without its perturbation (the robot the controller's model describes)."""
        return dataclasses.replace(self, perturbation=None)

    def digest(self) -> str:
        parts = [[dataclasses.asdict(j) for j in self.jets], sorted(self.home)]
        if self.perturbation is not None:  # the nominal digest stays what it was
            parts.append(dataclasses.asdict(self.perturbation))
        payload = json.dumps(parts, sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()


def spec_from_toml(path: str | os.PathLike) -> RobotSpec:
    """Read a TOML file that overrides the defaults, e.g.::

        [jets.left_arm]
        T_max = 150.0
        mass = 1.6
        [home]
        l_elbow = 0.6
        [perturbation]            # optional: a perturbed robot (ModelPerturbation)
        mass_percent = 5.0
        [[perturbation.links]]
        link = "chest"
        com_offset = [0.01, 0.0, 0.0]
        [[perturbation.jets]]
        jet = "left_arm"
        tilt_deg = 3.0
        tilt_axis = [0.0, 1.0, 0.0]

    Unknown jet names or fields raise ``ValueError`` naming them.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    unknown_sections = set(data) - {"jets", "home", "perturbation"}
    if unknown_sections:
        raise ValueError(f"{path}: unknown sections {sorted(unknown_sections)}; expected 'jets', 'home' and/or "
                         "'perturbation'")
    jets = {j.name: j for j in DEFAULT_JETS}
    fields = {f.name for f in dataclasses.fields(JetSpec)} - {"name"}
    for name, overrides in data.get("jets", {}).items():
        if name not in jets:
            raise ValueError(f"{path}: jets.{name}: unknown jet; expected one of {sorted(jets)}")
        bad = set(overrides) - fields
        if bad:
            raise ValueError(f"{path}: jets.{name}: unknown fields {sorted(bad)}; expected some of {sorted(fields)}")
        cleaned: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in overrides.items()}
        jets[name] = dataclasses.replace(jets[name], **cleaned)
    home = dict(HOME_POSTURE)
    for k, v in data.get("home", {}).items():
        if k not in home:
            raise ValueError(f"{path}: home.{k}: unknown joint; expected one of the 25 controlled joints")
        home[k] = v
    perturbation = _perturbation_from_toml(path, data["perturbation"]) if "perturbation" in data else None
    return RobotSpec(jets=tuple(jets[j.name] for j in DEFAULT_JETS), home=tuple(home.items()),
                     perturbation=perturbation)


def _perturbation_from_toml(path: Path, data: dict) -> ModelPerturbation:
    """The [perturbation] table of a robot TOML file (see :func:`spec_from_toml`)."""
    def entries(key: str, cls) -> tuple:
        allowed = {f.name for f in dataclasses.fields(cls)}
        out = []
        for i, item in enumerate(data.get(key, [])):
            bad = set(item) - allowed if isinstance(item, dict) else {"(not a table)"}
            if bad:
                raise ValueError(f"{path}: perturbation.{key}[{i}]: unknown fields {sorted(bad)}; expected some of "
                                 f"{sorted(allowed)}")
            out.append(cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in item.items()}))
        return tuple(out)

    allowed = {f.name for f in dataclasses.fields(ModelPerturbation)}
    bad = set(data) - allowed
    if bad:
        raise ValueError(f"{path}: perturbation: unknown fields {sorted(bad)}; expected some of {sorted(allowed)}")
    scalars = {k: v for k, v in data.items() if k not in ("links", "jets")}
    return ModelPerturbation(**scalars, links=entries("links", LinkPerturbation), jets=entries("jets", JetPerturbation))


# ---------------------------------------------------------------------------------------------
# URDF generation
