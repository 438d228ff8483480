"""The robot description: iCub (``iCubGazeboV2_5`` from icub-models) with four jet engines.

This module and :mod:`verification.robot.spec` are the single source of the robot. It turns the
icub-models URDF plus a list of :class:`JetSpec` into ONE generated URDF file that both engines
load (DART in ``plant/``, pinocchio in ``controller/``). Nothing else describes the robot: jets and the home posture
travel inside that file, in a ``<jetcub>`` extension element that URDF parsers ignore::

    <jetcub version="1">
      <jet name="left_arm" link="jet_left_arm" axis="-1 0 0" T_min="0" T_max="130" rate_max="100"/>
      ...
      <home joint="torso_pitch" position="0.0"/>
      ...
    </jetcub>

Generation steps (deterministic, cached by a hash of every input):

1. neck (3) and wrist pitch/yaw (4) become fixed joints at 0 (25 controlled joints remain);
2. every ``<visual>``, ``<collision>``, ``<gazebo>``, ``<sensor>`` and joint ``<dynamics>``
   (damping, friction) tag is stripped;
3. massless leaf links are removed, except the frames in :data:`KEPT_FRAMES`;
4. each jet becomes a fixed link ``jet_<name>`` with the turbine's mass and a solid-cylinder
   inertia about its thrust axis. Its frame is the jet's parent frame composed with
   ``JetSpec.xyz``/``JetSpec.rpy``; when the parent frame is a massless frame (e.g.
   ``l_hand_dh_frame``) the jet link hangs from that frame's massive ancestor with the
   composed pose, so the massless frame itself need not be kept;
5. only with ``RobotSpec.perturbation`` (a :class:`ModelPerturbation`, default None): the robot
   is made to differ from the nominal one, for a plant whose controller keeps the nominal
   model — every link's mass (jets included) and inertia scaled, link CoMs moved, jets
   mounted tilted or moved (step 4 composes the jet's pose with the tilt and the offset). The
   perturbation is part of the spec and of its hash: a perturbed spec has its own cached URDF,
   whose ``<jetcub>`` element carries a ``<perturbation>`` child with the perturbation as JSON.
   Without a perturbation the file is exactly the nominal one.

Units: metres, radians, kilograms, newtons, seconds.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from controller.frames import R_to_rpy, rpy_to_R
from reports.atomic import atomic_write_text
from verification.robot import spec as spec_module
from verification.robot.spec import (
    CONTROLLED_JOINTS,
    FIXED_JOINTS,
    KEPT_FRAMES,
    SOURCE_MODEL,
    JetSpec,
    ModelPerturbation,
    RobotSpec,
)


def _source_urdf() -> tuple[Path, str]:
    import icub_models

    path = Path(icub_models.get_model_file(SOURCE_MODEL))
    version = getattr(icub_models, "__version__", "unknown")
    return path, version


def _origin(joint: ET.Element) -> np.ndarray:
    """Homogeneous transform parent_X_child of a URDF joint's <origin>."""
    o = joint.find("origin")
    xyz = [float(x) for x in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
    rpy = [float(x) for x in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
    X = np.eye(4)
    X[:3, :3] = rpy_to_R(*rpy)
    X[:3, 3] = xyz
    return X


def _find(el: ET.Element, path: str) -> ET.Element:
    """The sub-element ``path`` of ``el``; a ValueError naming both if the URDF lacks it."""
    found = el.find(path)
    if found is None:
        raise ValueError(f"URDF <{el.tag} name={el.get('name')!r}>: no <{path}>; expected one")
    return found


def _attr(el: ET.Element, key: str) -> str:
    """The attribute ``key`` of ``el``; a ValueError naming both if the URDF lacks it."""
    value = el.get(key)
    if value is None:
        raise ValueError(f"URDF <{el.tag} name={el.get('name')!r}>: no attribute {key!r}; expected one")
    return value


def _num(x: float) -> str:
    """Shortest round-trip text of a number (``repr`` of a Python float, never ``np.float64(...)``)."""
    return repr(float(x))


def _fmt(v: Iterable[float]) -> str:
    return " ".join(_num(x) for x in v)


def generate_urdf_text(spec: RobotSpec, source_text: str) -> str:
    """Return the generated URDF (a string) for ``spec`` from the source URDF text (the steps of
    the module docstring, in order)."""
    root = ET.fromstring(source_text)
    links = {_attr(link, "name"): link for link in root.findall("link")}
    joints = root.findall("joint")
    parent_of = {_attr(_find(j, "child"), "link"): j for j in joints}
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(_attr(_find(j, "parent"), "link"), []).append(_attr(_find(j, "child"), "link"))

    revolute = {_attr(j, "name") for j in joints if j.get("type") in ("revolute", "continuous", "prismatic")}
    expected = set(CONTROLLED_JOINTS) | set(FIXED_JOINTS)
    if revolute != expected:
        raise ValueError(f"source URDF {SOURCE_MODEL}: movable joints {sorted(revolute ^ expected)} "
                         "differ from expected")

    jet_mounts = _jet_mounts(spec, links, parent_of)  # before anything is removed
    _freeze_and_strip(root, joints, links)  # 1., 2.
    _remove_massless_leaves(root, links, parent_of, children)  # 3.
    ext = _add_jets(root, spec, jet_mounts)  # 4.
    if spec.perturbation is not None:
        _perturb(root, ext, spec.perturbation)  # 5.

    root.set("name", "icub_jets")
    ET.indent(root)
    return '<?xml version="1.0"?>\n<!-- generated by jetcub from icub-models ' + SOURCE_MODEL + \
        '; do not edit -->\n' + ET.tostring(root, encoding="unicode") + "\n"


def _jet_mounts(spec: RobotSpec, links: dict[str, ET.Element],
                parent_of: dict[str, ET.Element]) -> list[tuple[JetSpec, str, np.ndarray]]:
    """(jet, massive ancestor link, pose of the jet frame in that link) per jet: a jet's parent
    frame resolved to its massive ancestor (through fixed joints), the jet's pose composed, and
    (step 5) its mount perturbation applied."""
    def pose_in_massive_ancestor(frame: str) -> tuple[str, np.ndarray]:
        if frame not in links:
            raise ValueError(f"JetSpec: field 'parent_frame' = {frame!r}; expected a link/frame of {SOURCE_MODEL}")
        X = np.eye(4)
        while links[frame].find("inertial") is None:
            j = parent_of[frame]
            if j.get("type") != "fixed":
                raise ValueError(f"JetSpec: parent_frame {frame!r} is massless and not rigidly attached")
            X = _origin(j) @ X
            frame = _attr(_find(j, "parent"), "link")
        return frame, X

    pert = spec.perturbation
    jet_perts = {} if pert is None else {jp.jet: jp for jp in pert.jets}
    mounts = []
    for jet in spec.jets:
        link, X = pose_in_massive_ancestor(jet.parent_frame)
        X_jet = np.eye(4)
        X_jet[:3, :3] = rpy_to_R(*jet.rpy)
        X_jet[:3, 3] = jet.xyz
        jp = jet_perts.get(jet.name)
        if jp is not None:  # 5. the jet mounted tilted (about an axis of its frame) and moved (parent axes)
            X_jet[:3, 3] = np.asarray(jet.xyz) + np.asarray(jp.offset)
            X_jet[:3, :3] = X_jet[:3, :3] @ jp.rotation()
        mounts.append((jet, link, X @ X_jet))
    return mounts


def _freeze_and_strip(root: ET.Element, joints: list[ET.Element], links: dict[str, ET.Element]) -> None:
    """1. neck and wrist pitch/yaw frozen at 0 (a revolute joint at 0 is its origin transform);
    2. visuals, collisions, gazebo and sensor tags and joint damping/friction stripped (DART would
    apply the URDF's joint damping, pinocchio ignores it; eq. (9) assumes none)."""
    for j in joints:
        if j.get("name") in FIXED_JOINTS:
            j.set("type", "fixed")
            for tag in ("axis", "limit", "dynamics", "safety_controller"):
                for e in j.findall(tag):
                    j.remove(e)
    for j in joints:
        for e in j.findall("dynamics"):
            j.remove(e)
    for e in list(root):
        if e.tag in ("gazebo", "sensor", "transmission"):
            root.remove(e)
    for link in links.values():
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)


def _remove_massless_leaves(root: ET.Element, links: dict[str, ET.Element], parent_of: dict[str, ET.Element],
                            children: dict[str, list[str]]) -> None:
    """3. massless leaf links removed (iteratively: a parent may become a massless leaf), except
    KEPT_FRAMES."""
    changed = True
    while changed:
        changed = False
        for name, link in list(links.items()):
            if (link.find("inertial") is None and not children.get(name) and name not in KEPT_FRAMES
                    and name in parent_of):
                j = parent_of.pop(name)
                root.remove(link)
                root.remove(j)
                children[_attr(_find(j, "parent"), "link")].remove(name)
                del links[name]
                changed = True


def _add_jets(root: ET.Element, spec: RobotSpec, jet_mounts: list[tuple[JetSpec, str, np.ndarray]]) -> ET.Element:
    """4. each jet a fixed link with its mass and cylinder inertia; the <jetcub> extension (jets and
    home posture), returned."""
    ext = ET.SubElement(root, "jetcub", {"version": "1", "source": SOURCE_MODEL})
    for jet, parent_link, X in jet_mounts:
        name = f"jet_{jet.name}"
        link = ET.SubElement(root, "link", {"name": name})
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
        ET.SubElement(inertial, "mass", {"value": _num(jet.mass)})
        I = jet.inertia_jet_frame()
        ET.SubElement(inertial, "inertia", {
            "ixx": _num(I[0, 0]), "ixy": _num(I[0, 1]), "ixz": _num(I[0, 2]),
            "iyy": _num(I[1, 1]), "iyz": _num(I[1, 2]), "izz": _num(I[2, 2]),
        })
        joint = ET.SubElement(root, "joint", {"name": f"{name}_fixed_joint", "type": "fixed"})
        ET.SubElement(joint, "origin", {"xyz": _fmt(X[:3, 3]), "rpy": _fmt(R_to_rpy(X[:3, :3]))})
        ET.SubElement(joint, "parent", {"link": parent_link})
        ET.SubElement(joint, "child", {"link": name})
        ET.SubElement(ext, "jet", {
            "name": jet.name, "link": name, "axis": _fmt(jet.axis),
            "T_min": _num(jet.T_min), "T_max": _num(jet.T_max), "rate_max": _num(jet.rate_max),
            "mass": _num(jet.mass), "parent_frame": jet.parent_frame,
        })
    home = dict(spec.home)
    for jname in CONTROLLED_JOINTS:
        ET.SubElement(ext, "home", {"joint": jname, "position": _num(home[jname])})
    return ext


def _perturb(root: ET.Element, ext: ET.Element, pert: ModelPerturbation) -> None:
    """Step 5 on the generated tree: masses and inertias scaled, link CoMs moved (the jets' mounts
    were moved in step 4); the <jetcub> extension records the jets' new masses and the perturbation."""
    links = {_attr(l, "name"): l for l in root.findall("link") if l.find("inertial") is not None}
    unknown = [lp.link for lp in pert.links if lp.link not in links]
    if unknown:
        raise ValueError(f"ModelPerturbation: field 'links' names {unknown}; expected links with mass of the "
                         f"generated model (e.g. {sorted(links)[:4]} ...)")
    f_mass, f_inertia = pert.mass_factor, pert.mass_factor * pert.inertia_scale
    offsets = {lp.link: np.asarray(lp.com_offset) for lp in pert.links}
    for name, link in links.items():
        inertial = _find(link, "inertial")
        if f_mass != 1.0:
            mass = _find(inertial, "mass")
            mass.set("value", _num(float(_attr(mass, "value")) * f_mass))
        if f_inertia != 1.0:
            inertia = _find(inertial, "inertia")
            for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
                inertia.set(key, _num(float(inertia.get(key, "0")) * f_inertia))
        if name in offsets:  # the inertial origin is in the link frame
            origin = inertial.find("origin")
            if origin is None:
                origin = ET.SubElement(inertial, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
            xyz = np.array([float(x) for x in origin.get("xyz", "0 0 0").split()])
            origin.set("xyz", _fmt(xyz + offsets[name]))
    for e in ext.findall("jet"):
        e.set("mass", _num(float(_attr(_find(links[_attr(e, "link")], "inertial/mass"), "value"))))
    ET.SubElement(ext, "perturbation", {"json": json.dumps(dataclasses.asdict(pert), sort_keys=True)})


def cache_dir() -> Path:
    """Directory of generated files: ``$JETCUB_CACHE`` or the user cache (XDG) under ``jetcub``."""
    env = os.environ.get("JETCUB_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "jetcub"


def urdf_path(spec: RobotSpec | None = None) -> Path:
    """Path of the generated URDF for ``spec`` (default jets and home), generating it if needed.

    The file name carries a hash of the source URDF, of this generator's source and of
    ``spec``, so a changed input never reuses a stale file.
    """
    spec = spec or RobotSpec()
    src, version = _source_urdf()
    source_text = src.read_text()
    # any edit of the generator or of the spec's code regenerates
    generator = hashlib.sha256(b"".join(Path(m).read_bytes() for m in (__file__, spec_module.__file__))).hexdigest()
    key = hashlib.sha256(
        "\n".join([generator, version, hashlib.sha256(source_text.encode()).hexdigest(), spec.digest()]).encode()
    ).hexdigest()[:16]
    out = cache_dir() / f"icub_jets_{key}.urdf"
    if not out.exists():
        atomic_write_text(out, generate_urdf_text(spec, source_text))
    return out
