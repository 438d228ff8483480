"""The generated robot description: structure, jets, caching, TOML overrides, bad JetSpecs."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from verification import robot_model as rm


def test_generated_urdf_structure(urdf):
    root = ET.parse(urdf).getroot()
    movable = [j.get("name") for j in root.findall("joint") if j.get("type") != "fixed"]
    assert sorted(movable) == sorted(rm.CONTROLLED_JOINTS) and len(movable) == 25
    links = {l.get("name"): l for l in root.findall("link")}
    assert all(l.find("inertial") is not None for l in links.values()), "massless links left"
    assert not root.findall(".//visual") and not root.findall(".//collision") and not root.findall("gazebo")
    jets = root.find("jetcub").findall("jet")
    assert [j.get("name") for j in jets] == ["left_arm", "right_arm", "left_foot", "right_foot"]
    for j, spec in zip(jets, rm.DEFAULT_JETS):
        mass = float(links[j.get("link")].find("inertial/mass").get("value"))
        assert mass == spec.mass and float(j.get("T_max")) == spec.T_max


def test_jet_mounting_matches_source_frames(model):
    """The jet link sits exactly at the DH frame it is mounted on (frame kept in pinocchio's
    model of the SOURCE urdf), with the thrust along −x (hands) / +x (feet) of that frame."""
    import pinocchio as pin

    src, _ = rm._source_urdf()
    src_model = pin.buildModelFromUrdf(str(src), pin.JointModelFreeFlyer())
    src_data = src_model.createData()
    q = pin.neutral(src_model)
    for jname, value in zip(model.joint_names, model.home):
        jid = src_model.getJointId(jname)
        q[src_model.joints[jid].idx_q] = value
    pin.framesForwardKinematics(src_model, src_data, q)
    k = model.evaluate(np.zeros(3), np.eye(3), model.home)
    for i, spec in enumerate(rm.DEFAULT_JETS):
        X = src_data.oMf[src_model.getFrameId(spec.parent_frame)]
        np.testing.assert_allclose(k.I_p_jets[i], X.translation, atol=1e-12)
        np.testing.assert_allclose(k.I_l_jets[i], X.rotation @ np.array(spec.axis), atol=1e-12)


def test_cache_key_follows_inputs(tmp_path, monkeypatch):
    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    p1 = rm.urdf_path()
    assert rm.urdf_path() == p1  # reused
    jets = list(rm.DEFAULT_JETS)
    jets[0] = dataclasses.replace(jets[0], T_max=150.0)
    p2 = rm.urdf_path(rm.RobotSpec(jets=tuple(jets)))
    assert p2 != p1 and 'T_max="150.0"' in p2.read_text()
    assert not list(tmp_path.glob("*.tmp"))


def test_toml_override(tmp_path):
    f = tmp_path / "robot.toml"
    f.write_text('[jets.left_arm]\nT_max = 150.0\nxyz = [0.0, 0.0, 0.01]\n[home]\nl_elbow = 0.6\n')
    spec = rm.spec_from_toml(f)
    assert spec.jets[0].T_max == 150.0 and spec.jets[0].xyz == (0.0, 0.0, 0.01)
    assert dict(spec.home)["l_elbow"] == 0.6 and spec.jets[1] == rm.DEFAULT_JETS[1]
    f.write_text('[jets.nose]\nT_max = 1.0\n')
    with pytest.raises(ValueError, match="jets.nose: unknown jet"):
        rm.spec_from_toml(f)
    f.write_text('[jets.left_arm]\nthrust = 1.0\n')
    with pytest.raises(ValueError, match=r"unknown fields \['thrust'\]"):
        rm.spec_from_toml(f)


@pytest.mark.parametrize(
    "change, field",
    [({"mass": -1.0}, "mass"), ({"T_max": 0.0}, "T_max"), ({"T_min": 200.0}, "T_max"),
     ({"axis": (1.0, 1.0, 0.0)}, "axis"), ({"axis": (np.nan, 0.0, 0.0)}, "axis"), ({"rate_max": 0}, "rate_max")],
)
def test_bad_jetspec_names_field(change, field):
    with pytest.raises(ValueError, match=f"JetSpec 'left_arm': field '{field}'"):
        dataclasses.replace(rm.DEFAULT_JETS[0], **change)


def test_unknown_parent_frame_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("JETCUB_CACHE", str(tmp_path))
    jets = list(rm.DEFAULT_JETS)
    jets[2] = dataclasses.replace(jets[2], parent_frame="l_toe")
    with pytest.raises(ValueError, match="parent_frame' = 'l_toe'"):
        rm.urdf_path(rm.RobotSpec(jets=tuple(jets)))
