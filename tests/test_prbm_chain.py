"""PRBM description, URDF (writer, strict reader, round trip, check_urdf) and the two kinematic
views (Pinocchio from the URDF, CasADi from the description)."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from catheter_prbm import ConfigError
from catheter_prbm.prbm import (
    PrbmChain,
    PrbmParameters,
    chain_from_urdf,
    params_from_dict,
    parse_urdf,
    urdf_from_chain,
)
from catheter_prbm.prbm.casadi_view import ChainKinematics
from catheter_prbm.prbm.joints import Gimbal, Planar, RotationVector, joint_model
from catheter_prbm.prbm.pinocchio_view import PinocchioChain

ROOT = Path(__file__).resolve().parents[1]
LAYOUTS = [(False, False), (True, False), (True, True)]  # (spatial, torsion)
JOINT_TYPES = ["rotation-vector", "gimbal"]

# Pinocchio vs CasADi: the same products of rotations in a different order; 1e-12 [m, 1] is
# ~1e4 ulp of the unit-sized entries, the bound, and far above the ~1e-17 seen.
VIEW_TOLERANCE = 1e-12


def random_parameters(rng, n):
    r = rng.uniform(0.05, 1.0, n + 1)
    return PrbmParameters(tuple(r / r.sum()), tuple(rng.uniform(0.5, 20.0, n)))


@pytest.mark.parametrize("joint_type", JOINT_TYPES)
@pytest.mark.parametrize(("spatial", "torsion"), LAYOUTS)
@pytest.mark.parametrize("n", [1, 3, 5])
def test_pinocchio_and_casadi_views_agree(config, spatial, torsion, n, joint_type):
    """Placements and frame Jacobians at random configurations, and at small ones where the
    rotation-vector formulas switch to their series (|theta| = 0.1) or sit at 0."""
    if not spatial and joint_type == "gimbal":
        pytest.skip("planar chains have one joint model")
    rng = np.random.default_rng(n + 10 * spatial + 100 * torsion)
    for _ in range(3):
        chain = PrbmChain.from_config(
            config,
            random_parameters(rng, n),
            extra_points=[0.01, 0.05],
            joint=joint_model(spatial, torsion, joint_type),
        )
        pin_view = PinocchioChain(chain)
        kin = ChainKinematics(chain)
        poses, jacobians = kin.poses_function(), kin.jacobians_function()
        scales = [1.5, 1.5, 1.5, 0.1 / np.sqrt(3), 1e-3, 0.0]
        for scale in scales:
            q = rng.uniform(-scale, scale, chain.n_dofs)
            r = chain.parameters.link_lengths
            positions, rotations = (np.array(v) for v in poses(q, r))
            jac = np.array(jacobians(q, r))
            placements, pin_jac = pin_view.placements(q), pin_view.jacobians(q)
            for i, point in enumerate(chain.points):
                rotation, position = placements[point.name]
                np.testing.assert_allclose(positions[:, i], position, rtol=0, atol=VIEW_TOLERANCE)
                np.testing.assert_allclose(
                    rotations[:, 3 * i : 3 * i + 3], rotation, rtol=0, atol=VIEW_TOLERANCE
                )
                block = jac[:, i * chain.n_dofs : (i + 1) * chain.n_dofs]
                np.testing.assert_allclose(block, pin_jac[point.name], rtol=0, atol=VIEW_TOLERANCE)


def test_unloaded_chain_is_straight(config):
    chain = PrbmChain.from_config(config, joint=RotationVector())
    placements = PinocchioChain(chain).placements(np.zeros(chain.n_dofs))
    for point in chain.points:
        rotation, position = placements[point.name]
        np.testing.assert_allclose(position, [0, 0, point.s], atol=1e-16)
        np.testing.assert_allclose(rotation, np.eye(3), atol=0)


@pytest.mark.parametrize("joint_type", JOINT_TYPES)
@pytest.mark.parametrize(("spatial", "torsion"), LAYOUTS)
def test_urdf_round_trip(config, spatial, torsion, joint_type):
    rng = np.random.default_rng(3)
    chain = PrbmChain.from_config(
        config, random_parameters(rng, 6), joint=joint_model(spatial, torsion, joint_type)
    )
    back = chain_from_urdf(urdf_from_chain(chain))
    # Lengths are read back from joint offsets, so the last one is L minus a rounded sum.
    np.testing.assert_allclose(
        back.parameters.link_lengths, chain.parameters.link_lengths, rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(back.parameters.stiffness, chain.parameters.stiffness, rtol=1e-15)
    assert back.topology() == chain.topology()
    assert [(p.name, p.mass) for p in back.points] == [(p.name, p.mass) for p in chain.points]
    np.testing.assert_allclose([p.s for p in back.points], [p.s for p in chain.points], atol=1e-17)
    assert (back.spatial, back.torsion, back.length) == (spatial, torsion, chain.length)
    assert back.structure_name == chain.structure_name


def test_version_1_urdf_reads_as_gimbal(config):
    """Files written before joint_type existed described revolute (gimbal) joints."""
    chain = PrbmChain.from_config(config, joint=Gimbal())
    text = (
        urdf_from_chain(chain)
        .replace(' joint_type="gimbal"', "")
        .replace('version="2"', 'version="1"')
    )
    assert chain_from_urdf(text).joint_type == "gimbal"


def test_urdf_layout(config):
    chain = PrbmChain.from_config(config, joint=RotationVector())
    root = parse_urdf(urdf_from_chain(chain))
    links = {link.attrib["name"] for link in root.findall("link")}
    assert {f"link_{i}" for i in range(chain.n_joints + 1)} | {"coil1", "coil2", "tip"} <= links
    revolutes = [j.attrib["name"] for j in root.findall("joint[@type='revolute']")]
    assert revolutes == chain.dof_names()
    springs = {
        g.attrib["reference"]: float(g.findtext("springStiffness")) for g in root.findall("gazebo")
    }
    np.testing.assert_allclose(
        [springs[name] for name in revolutes], chain.physical_stiffness(), rtol=1e-16
    )
    assert root.find("link[@name='coil1']/inertial/mass").attrib["value"] == "0.001"


def check_urdf_available():
    if shutil.which("check_urdf") is None:
        if os.environ.get("CATHETER_PRBM_SKIP_CHECK_URDF") == "1":
            pytest.skip("check_urdf not installed and CATHETER_PRBM_SKIP_CHECK_URDF=1")
        pytest.fail("check_urdf not found: install Debian's liburdfdom-tools (.ci/run does)")


@pytest.mark.parametrize(("spatial", "torsion"), LAYOUTS)
@pytest.mark.parametrize("n", [1, 4])
def test_check_urdf_accepts_every_layout(config, tmp_path, spatial, torsion, n):
    check_urdf_available()
    chain = PrbmChain.from_config(
        config,
        PrbmParameters.hencky(n),
        extra_points=[0.011],
        joint=joint_model(spatial, torsion, "rotation-vector"),
    )
    path = tmp_path / "chain.urdf"
    path.write_text(urdf_from_chain(chain))
    result = subprocess.run(["check_urdf", str(path)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Successfully Parsed XML" in result.stdout


@pytest.mark.parametrize("joint_type", JOINT_TYPES)
def test_yourdfpy_loads_the_urdf(config, tmp_path, joint_type):
    """yourdfpy's revolutes at :meth:`PinocchioChain.revolute_angles` give the model's poses
    (for rotation-vector joints: the x-y-z angles of each joint's exponential)."""
    import yourdfpy

    chain = PrbmChain.from_config(config, joint=joint_model(True, True, joint_type))
    path = tmp_path / "chain.urdf"
    path.write_text(urdf_from_chain(chain))
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=True)
    assert robot.actuated_joint_names == chain.dof_names()
    q = np.random.default_rng(0).uniform(-1, 1, chain.n_dofs)
    view = PinocchioChain(chain)
    robot.update_cfg(view.revolute_angles(q))
    placements = view.placements(q)
    for point in chain.points:
        transform = robot.get_transform(point.name, "link_0")
        np.testing.assert_allclose(transform[:3, 3], placements[point.name][1], atol=1e-12)
        np.testing.assert_allclose(transform[:3, :3], placements[point.name][0], atol=1e-12)


def test_revolute_angles_need_torsion_for_rotation_vectors(config):
    chain = PrbmChain.from_config(config, joint=RotationVector())
    with pytest.raises(ConfigError, match="no exact revolute form"):
        PinocchioChain(chain).revolute_angles(np.full(chain.n_dofs, 0.1))


def test_reader_refuses_dtd_and_entities(tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("do not read")
    attacks = [
        f'<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY x SYSTEM "file://{secret}">]>'
        '<robot name="a"><link name="&x;"/></robot>',
        '<?xml version="1.0"?><!DOCTYPE robot SYSTEM "http://example.invalid/robot.dtd">'
        '<robot name="a"/>',
        '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;">]>'
        '<robot name="&b;"/>',
    ]
    for text in attacks:
        with pytest.raises(ConfigError, match="document type declaration"):
            parse_urdf(text)
        with pytest.raises(ConfigError, match="document type declaration"):
            PinocchioChain(
                PrbmChain(PrbmParameters.hencky(1), 1.0, 1.0, 1.0), urdf=text
            )  # never reaches Pinocchio's parser
    with pytest.raises(ConfigError, match="not well-formed"):
        parse_urdf("<robot><link></robot>")
    with pytest.raises(ConfigError, match="expected <robot>"):
        parse_urdf("<sdf/>")
    with pytest.raises(ConfigError, match="written by catheter-prbm"):
        chain_from_urdf('<robot name="x"><link name="a"/></robot>')


# --------------------------------------------------------------------------------------------
# bad parameters
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("r", "k", "message"),
    [
        ((0.3, 0.3, 0.3), (1.0, 1.0), "sum to 0.9"),
        ((0.5, 0.5000001), (1.0,), "expected 1 within 1e-09"),
        ((0.5, 0.5), (-1.0,), r"stiffness\[0\] = -1.0: expected > 0"),
        ((0.5, 0.5), (0.0,), r"stiffness\[0\] = 0.0: expected > 0"),
        ((1.2, -0.2), (1.0,), r"link_lengths\[1\] = -0.2: expected >= 0"),
        ((0.5, 0.5), (1.0, 1.0), "2 values for 2 joints: expected n_joints \\+ 1 = 3"),
        ((0.5, 0.5), (), "at least one joint"),
        ((0.5, float("nan")), (1.0,), r"link_lengths\[1\] = nan: expected a finite number"),
        ((0.5, "a"), (1.0,), r"link_lengths\[1\] = 'a': expected a number"),
    ],
)
def test_bad_parameters(r, k, message):
    with pytest.raises(ConfigError, match=message):
        PrbmParameters(r, k)


def test_table_iii_is_normalised():
    with pytest.raises(ConfigError, match=r"sum to 1\.00005"):
        PrbmParameters((0.01655, 0.2181, 0.2893, 0.2455, 0.2306), (8.884, 3.659, 3.996, 2.701))
    table = PrbmParameters.table_iii()
    assert abs(sum(table.link_lengths) - 1.0) < 1e-15
    np.testing.assert_allclose(table.link_lengths[1], 0.2181 / 1.00005, rtol=1e-15)


def test_topology_is_enforced(config):
    chain = PrbmChain.from_config(config)
    assert chain.topology() == {"coil1": 2, "coil2": 3, "tip": 4}
    # Joint 3 moved before coil 1 (22.5 mm): coil 1 must be preceded by exactly 2 joints.
    moved = PrbmParameters((0.05, 0.15, 0.1, 0.4, 0.3), (8.0, 4.0, 4.0, 3.0))
    with pytest.raises(ConfigError, match=r"joint 3 at s = 0\.018 m is before coil1"):
        chain.with_parameters(moved)
    with pytest.raises(ConfigError, match=r"joint 2 at s = 0.0252 m is beyond coil1"):
        chain.with_parameters(PrbmParameters((0.02, 0.4, 0.1, 0.2, 0.28), (8.0, 4.0, 4.0, 3.0)))
    with pytest.raises(ConfigError, match=r"topology coil1 = 7: expected an integer"):
        PrbmChain.from_config(config, topology={"coil1": 7})
    with pytest.raises(ConfigError, match="topology names"):
        PrbmChain.from_config(config, topology={"coil9": 1})
    with pytest.raises(ConfigError, match="torsion = True: a planar joint has no twist"):
        PrbmChain.from_config(config, joint=Planar(torsion=True))


def test_params_json_validation():
    good = {"n_joints": 1, "link_lengths": [0.5, 0.5], "stiffness": [1.0]}
    assert params_from_dict(good)[0] == PrbmParameters.hencky(1)
    with pytest.raises(ConfigError, match="missing 'stiffness'"):
        params_from_dict({"n_joints": 1, "link_lengths": [0.5, 0.5]})
    with pytest.raises(ConfigError, match="n_joints = 2 but stiffness has 1"):
        params_from_dict({**good, "n_joints": 2})
    with pytest.raises(ConfigError, match="n_joints = 'x'"):
        params_from_dict({**good, "n_joints": "x"})
    with pytest.raises(ConfigError, match="expected a JSON object"):
        params_from_dict([1, 2])
