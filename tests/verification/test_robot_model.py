"""The generated robot description: structure, jets, caching, TOML overrides, bad JetSpecs."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from verification.robot import spec as rs
from verification.robot import urdf as ru


def test_generated_urdf_structure(urdf):
    root = ET.parse(urdf).getroot()
    movable = [j.get("name") for j in root.findall("joint") if j.get("type") != "fixed"]
    assert sorted(movable) == sorted(rs.CONTROLLED_JOINTS) and len(movable) == 25
    links = {l.get("name"): l for l in root.findall("link")}
    assert all(l.find("inertial") is not None for l in links.values()), "massless links left"
    assert not root.findall(".//visual") and not root.findall(".//collision") and not root.findall("gazebo")
    jets = root.find("jetcub").findall("jet")
    assert [j.get("name") for j in jets] == ["left_arm", "right_arm", "left_foot", "right_foot"]
    for j, spec in zip(jets, rs.DEFAULT_JETS):
        mass = float(links[j.get("link")].find("inertial/mass").get("value"))
        assert mass == spec.mass and float(j.get("T_max")) == spec.T_max


def test_jet_mounting_matches_source_frames(model):
    """The jet link sits exactly at the DH frame it is mounted on (frame kept in pinocchio's
    model of the SOURCE urdf), with the thrust along −x (hands) / +x (feet) of that frame."""
    import pinocchio as pin

    src, _ = ru._source_urdf()
    src_model = pin.buildModelFromUrdf(str(src), pin.JointModelFreeFlyer())
    src_data = src_model.createData()
    q = pin.neutral(src_model)
    for jname, value in zip(model.joint_names, model.home):
        jid = src_model.getJointId(jname)
        q[src_model.joints[jid].idx_q] = value
    pin.framesForwardKinematics(src_model, src_data, q)
    k = model.evaluate(np.zeros(3), np.eye(3), model.home)
    for i, spec in enumerate(rs.DEFAULT_JETS):
        X = src_data.oMf[src_model.getFrameId(spec.parent_frame)]
        np.testing.assert_allclose(k.I_p_jets[i], X.translation, atol=1e-12)
        np.testing.assert_allclose(k.I_l_jets[i], X.rotation @ np.array(spec.axis), atol=1e-12)


def test_cache_key_follows_inputs(tmp_path, monkeypatch):
    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    p1 = ru.urdf_path()
    assert ru.urdf_path() == p1  # reused
    jets = list(rs.DEFAULT_JETS)
    jets[0] = dataclasses.replace(jets[0], T_max=150.0)
    p2 = ru.urdf_path(rs.RobotSpec(jets=tuple(jets)))
    assert p2 != p1 and 'T_max="150.0"' in p2.read_text()
    assert not list(tmp_path.glob("*.tmp"))


def test_toml_override(tmp_path):
    f = tmp_path / "robot.toml"
    f.write_text('[jets.left_arm]\nT_max = 150.0\nxyz = [0.0, 0.0, 0.01]\n[home]\nl_elbow = 0.6\n')
    spec = rs.spec_from_toml(f)
    assert spec.jets[0].T_max == 150.0 and spec.jets[0].xyz == (0.0, 0.0, 0.01)
    assert dict(spec.home)["l_elbow"] == 0.6 and spec.jets[1] == rs.DEFAULT_JETS[1]
    f.write_text('[jets.nose]\nT_max = 1.0\n')
    with pytest.raises(ValueError, match="jets.nose: unknown jet"):
        rs.spec_from_toml(f)
    f.write_text('[jets.left_arm]\nthrust = 1.0\n')
    with pytest.raises(ValueError, match=r"unknown fields \['thrust'\]"):
        rs.spec_from_toml(f)


@pytest.mark.parametrize(
    "change, field",
    [({"mass": -1.0}, "mass"), ({"T_max": 0.0}, "T_max"), ({"T_min": 200.0}, "T_max"),
     ({"axis": (1.0, 1.0, 0.0)}, "axis"), ({"axis": (np.nan, 0.0, 0.0)}, "axis"), ({"rate_max": 0}, "rate_max")],
)
def test_bad_jetspec_names_field(change, field):
    with pytest.raises(ValueError, match=f"JetSpec 'left_arm': field '{field}'"):
        dataclasses.replace(rs.DEFAULT_JETS[0], **change)


def test_unknown_parent_frame_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    jets = list(rs.DEFAULT_JETS)
    jets[2] = dataclasses.replace(jets[2], parent_frame="l_toe")
    with pytest.raises(ValueError, match="parent_frame' = 'l_toe'"):
        ru.urdf_path(rs.RobotSpec(jets=tuple(jets)))


# --- model mismatch: a perturbed robot (RobotSpec.perturbation), pinocchio as the oracle ------------
def _perturbed_model(tmp_path, monkeypatch, **kwargs):
    from controller.model import RobotModel

    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    spec = rs.RobotSpec(perturbation=rs.ModelPerturbation(**kwargs))
    path = ru.urdf_path(spec)
    return spec, path, RobotModel(path)


def _home_kinematics(model):
    return model.evaluate(np.zeros(3), np.eye(3), model.home)


def test_perturbed_total_mass_differs_by_the_stated_percentage(tmp_path, monkeypatch, model):
    """+7 % on every link (jets included): pinocchio's total mass is 1.07 × the nominal, the CoM
    does not move, the locked inertia scales by 1.07 too; the nominal URDF is untouched."""
    nominal_text = ru.urdf_path().read_text()
    spec, path, pert = _perturbed_model(tmp_path, monkeypatch, mass_percent=7.0)
    assert pert.mass == pytest.approx(1.07 * model.mass, rel=1e-12)
    k0, k1 = _home_kinematics(model), _home_kinematics(pert)
    np.testing.assert_allclose(k1.I_p_G, k0.I_p_G, atol=1e-12)
    np.testing.assert_allclose(k1.G_I_Ilock, 1.07 * k0.G_I_Ilock, rtol=1e-11, atol=1e-12)
    jets = ET.parse(path).getroot().find("jetcub").findall("jet")
    assert [float(j.get("mass")) for j in jets] == pytest.approx([1.07 * j.mass for j in rs.DEFAULT_JETS], rel=1e-12)
    assert ru.urdf_path(spec.nominal()).read_text() == nominal_text  # the nominal file stays what it is
    assert path != ru.urdf_path(spec.nominal())


def test_perturbed_link_com_moves_the_robot_com_by_m_link_over_m_times_the_offset(tmp_path, monkeypatch, model):
    """A 3 cm CoM offset of ``chest`` (link frame): the robot's CoM moves by m_chest/M · I_R_chest
    · offset, mass unchanged (pinocchio's frame of the link gives I_R_chest)."""
    offset = np.array([0.02, -0.01, 0.03])
    _, path, pert = _perturbed_model(tmp_path, monkeypatch, links=(rs.LinkPerturbation("chest", tuple(offset)),))
    root = ET.parse(path).getroot()
    chest = next(l for l in root.findall("link") if l.get("name") == "chest")
    m_chest = float(chest.find("inertial/mass").get("value"))
    k0, k1 = _home_kinematics(model), _home_kinematics(pert)
    R_chest = model.data.oMf[model.model.getFrameId("chest")].rotation.copy()  # at k0's state
    assert pert.mass == pytest.approx(model.mass, rel=1e-14)
    np.testing.assert_allclose(k1.I_p_G - k0.I_p_G, m_chest / model.mass * R_chest @ offset, atol=1e-12)
    assert np.linalg.norm(k1.I_p_G - k0.I_p_G) > 1e-3


def test_inertia_scale_changes_the_inertia_only(tmp_path, monkeypatch, model):
    """inertia_scale 1.3: mass and CoM unchanged, the locked inertia grows (by 0.3 × the links'
    own rotational inertias, less than 0.3 × the total), every <inertia> element × 1.3."""
    _, path, pert = _perturbed_model(tmp_path, monkeypatch, inertia_scale=1.3)
    k0, k1 = _home_kinematics(model), _home_kinematics(pert)
    assert pert.mass == pytest.approx(model.mass, rel=1e-14)
    np.testing.assert_allclose(k1.I_p_G, k0.I_p_G, atol=1e-12)
    d = np.linalg.eigvalsh(k1.G_I_Ilock - k0.G_I_Ilock)
    assert d.min() > 0 and np.linalg.norm(k1.G_I_Ilock - k0.G_I_Ilock) < 0.3 * np.linalg.norm(k0.G_I_Ilock)
    nominal = {l.get("name"): l for l in ET.parse(ru.urdf_path()).getroot().findall("link")}
    for l in ET.parse(path).getroot().findall("link"):
        a, b = l.find("inertial/inertia"), nominal[l.get("name")].find("inertial/inertia")
        assert float(a.get("ixx")) == pytest.approx(1.3 * float(b.get("ixx")), rel=1e-14)


def test_tilted_and_moved_jet(tmp_path, monkeypatch, model):
    """left_arm tilted 4° about its frame's y axis (⊥ its thrust axis −x) and moved by 1 cm in its
    parent frame: its thrust direction turns by exactly 4°, its point moves by the offset
    (|Δp| = 1 cm, rotated into the world by the parent frame), the robot's CoM by m_jet/M · Δp;
    the other jets do not change."""
    offset = np.array([0.006, 0.0, -0.008])
    _, path, pert = _perturbed_model(
        tmp_path, monkeypatch, jets=(rs.JetPerturbation("left_arm", tilt_deg=4.0, tilt_axis=(0.0, 2.0, 0.0),
                                                        offset=tuple(offset)),))
    k0, k1 = _home_kinematics(model), _home_kinematics(pert)
    angle = np.degrees(np.arccos(np.clip(k0.I_l_jets[0] @ k1.I_l_jets[0], -1, 1)))
    assert angle == pytest.approx(4.0, abs=1e-9)
    dp = k1.I_p_jets[0] - k0.I_p_jets[0]
    assert np.linalg.norm(dp) == pytest.approx(0.01, abs=1e-12)
    np.testing.assert_allclose(k1.I_p_G - k0.I_p_G, rs.DEFAULT_JETS[0].mass / model.mass * dp, atol=1e-12)
    np.testing.assert_allclose(k1.I_l_jets[1:], k0.I_l_jets[1:], atol=1e-14)
    np.testing.assert_allclose(k1.I_p_jets[1:], k0.I_p_jets[1:], atol=1e-14)
    ext = ET.parse(path).getroot().find("jetcub")
    assert ext.find("perturbation") is not None and ext.find("jet").get("axis") == "-1.0 0.0 0.0"


def test_perturbation_digest_and_cache(tmp_path, monkeypatch):
    """The perturbation is part of the spec's hash: no perturbation = the nominal digest; two
    different perturbations, two files; the same one, the same file."""
    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    a = rs.RobotSpec(perturbation=rs.ModelPerturbation(mass_percent=5.0))
    b = rs.RobotSpec(perturbation=rs.ModelPerturbation(mass_percent=-5.0))
    assert a.nominal() == rs.RobotSpec() and a.nominal().digest() == rs.RobotSpec().digest()
    assert len({a.digest(), b.digest(), rs.RobotSpec().digest()}) == 3
    assert ru.urdf_path(a) == ru.urdf_path(rs.RobotSpec(perturbation=rs.ModelPerturbation(mass_percent=5.0)))
    assert ru.urdf_path(a) != ru.urdf_path(b)
    assert rs.RobotSpec(perturbation=rs.ModelPerturbation()).digest() != rs.RobotSpec().digest()


@pytest.mark.parametrize(
    "make, match",
    [(lambda: rs.ModelPerturbation(mass_percent=-100.0), "field 'mass_percent' = -100.0; expected"),
     (lambda: rs.ModelPerturbation(inertia_scale=0.0), "field 'inertia_scale' = 0.0; expected"),
     (lambda: rs.LinkPerturbation("chest", (0.0, np.nan, 0.0)), "'chest': field 'com_offset'"),
     (lambda: rs.JetPerturbation("left_arm", tilt_deg=120.0), "'left_arm': field 'tilt_deg' = 120.0"),
     (lambda: rs.JetPerturbation("left_arm", tilt_axis=(0.0, 0.0, 0.0)), "field 'tilt_axis'"),
     (lambda: rs.JetPerturbation("left_arm", offset=(0.0, 1.0)), "field 'offset'"),
     (lambda: rs.ModelPerturbation(jets=(rs.JetPerturbation("left_arm"), rs.JetPerturbation("left_arm"))),
      "field 'jets' names"),
     (lambda: rs.RobotSpec(perturbation=rs.ModelPerturbation(jets=(rs.JetPerturbation("nose"),))),
      r"perturbs jets \['nose'\]"),
     (lambda: rs.RobotSpec(perturbation={"mass_percent": 5}), "field 'perturbation'")],
)
def test_bad_perturbations_name_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_unknown_perturbed_link_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    spec = rs.RobotSpec(perturbation=rs.ModelPerturbation(links=(rs.LinkPerturbation("l_toe", (0.01, 0, 0)),)))
    with pytest.raises(ValueError, match=r"field 'links' names \['l_toe'\]; expected links with mass"):
        ru.urdf_path(spec)


def test_toml_perturbation(tmp_path):
    f = tmp_path / "robot.toml"
    f.write_text('[perturbation]\nmass_percent = 5.0\n[[perturbation.links]]\nlink = "chest"\n'
                 'com_offset = [0.01, 0.0, 0.0]\n[[perturbation.jets]]\njet = "left_arm"\ntilt_deg = 3.0\n')
    spec = rs.spec_from_toml(f)
    assert spec.perturbation == rs.ModelPerturbation(
        mass_percent=5.0, links=(rs.LinkPerturbation("chest", (0.01, 0.0, 0.0)),),
        jets=(rs.JetPerturbation("left_arm", tilt_deg=3.0),))
    f.write_text('[perturbation]\nmass = 5.0\n')
    with pytest.raises(ValueError, match=r"perturbation: unknown fields \['mass'\]"):
        rs.spec_from_toml(f)


def test_perturbed_plant_with_the_nominal_controller(tmp_path, monkeypatch, urdf):
    """The plant gets the perturbed URDF (+2 % mass, a 2° tilted foot jet), the controller the
    nominal one (run_closed_loop's ``controller_urdf``): 1 s of hover runs to the end without a
    QP failure, and the CoM error the mismatch causes (~5 cm after 1 s: the controller has no
    integral action on the CoM) is far above the matched loop's."""
    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.closed_loop import run_closed_loop

    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    spec = rs.RobotSpec(perturbation=rs.ModelPerturbation(
        mass_percent=2.0, jets=(rs.JetPerturbation("left_foot", tilt_deg=2.0, tilt_axis=(0.0, 1.0, 0.0)),)))
    ref = make_reference("hover")
    nominal = ru.urdf_path(spec.nominal())
    matched = run_closed_loop(nominal, ref, ControllerParams(), 1.0, record_links=False)
    mismatched = run_closed_loop(ru.urdf_path(spec), ref, ControllerParams(), 1.0, record_links=False,
                                 controller_urdf=nominal)
    e0 = np.linalg.norm(matched["com_error"], axis=1).max()
    e1 = np.linalg.norm(mismatched["com_error"], axis=1).max()
    assert mismatched.meta["diverged"] is None and len(mismatched["t"]) == len(matched["t"]) == 101
    assert e1 > 1e-2 > 1e3 * e0 and mismatched["qp_status"].sum() == 0
