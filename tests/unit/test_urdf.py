"""The URDF generated from the configuration (recording/urdf.py) is the arm: a URDF library
(yourdfpy) parses it, and its forward kinematics agrees with kinematics/ to < 1e-6 m on random
configurations (the TCP and every DH frame, the PTU head, the cameras' and IR sensors' places)."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.config import load_config
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import head_point_to_base, pose_base_head
from rigconsole.recording.urdf import (
    ROOT_LINK,
    compose,
    quaternion,
    robot_tree,
    rpy_matrix,
    rpy_of,
    urdf_xml,
)
from rigconsole.sim.cameras import CAMERA_OFFSET_HEAD_M

yourdfpy = pytest.importorskip("yourdfpy", reason="pip install yourdfpy (the [test] extra)")

TOL_M = 1e-6
CFG = load_config()
JOINTS = ["base", "shoulder", "elbow", "pitch", "roll"]


def _tree():
    offsets = [s.offset_head_m for s in CFG.rig.range.sensors]
    return robot_tree(CFG.arm, CFG.rig.cameras, offsets)


def _urdf(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(urdf_xml(_tree()))
    return yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)


def _random_configs(n: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    lo = np.array([j.min_rad for j in CFG.arm.joints])
    hi = np.array([j.max_rad for j in CFG.arm.joints])
    return rng.uniform(lo, hi, size=(n, 5)), rng.uniform([-2.7, -0.8], [2.7, 0.5], size=(n, 2))


def test_urdf_fk_matches_dh_kinematics_on_random_configurations(tmp_path):
    robot = _urdf(tmp_path)
    kin = ArmKinematics(CFG.arm)
    qs, ptus = _random_configs(200)
    for q, (pan, tilt) in zip(qs, ptus, strict=True):
        robot.update_cfg({**dict(zip(JOINTS, q, strict=True)), "ptu_pan": pan, "ptu_tilt": tilt})
        frames = kin.frames(q)
        for i in range(1, 6):
            T = robot.get_transform(f"link{i}", ROOT_LINK)
            assert np.max(np.abs(T[:3, 3] - frames[i][:3, 3])) < TOL_M, (i, q)
            assert np.max(np.abs(T[:3, :3] - frames[i][:3, :3])) < 1e-9, (i, q)
        tcp = robot.get_transform("tcp", ROOT_LINK)[:3, 3]
        assert np.max(np.abs(tcp - kin.tcp_m(q))) < TOL_M
        head = pose_base_head(kin, q, pan, tilt, CFG.arm.ptu_mount)
        T_head = robot.get_transform("ptu_head", ROOT_LINK)
        assert np.max(np.abs(T_head - head)) < TOL_M
        for i, sensor in enumerate(CFG.rig.range.sensors):
            p = head_point_to_base(head, np.asarray(sensor.offset_head_m))
            assert np.max(np.abs(robot.get_transform(f"ir{i}", ROOT_LINK)[:3, 3] - p)) < TOL_M
        b = CFG.rig.cameras.baseline_m
        for side, sign in (("left", 0.5), ("right", -0.5)):
            offset = np.asarray(CAMERA_OFFSET_HEAD_M) + np.array([0.0, sign * b, 0.0])
            cam = robot.get_transform(f"camera_{side}_optical", ROOT_LINK)
            assert np.max(np.abs(cam[:3, 3] - head_point_to_base(head, offset))) < TOL_M
            # optical frame: z looks where the head looks (+x), y points down (-z of the head)
            assert np.allclose(cam[:3, 2], head[:3, 0], atol=1e-9)
            assert np.allclose(cam[:3, 1], -head[:3, 2], atol=1e-9)


def test_urdf_tree_transforms_match_the_library(tmp_path):
    """The recorder's /tf comes from the same tree: its poses equal yourdfpy's for every link."""
    robot = _urdf(tmp_path)
    tree = _tree()
    qs, ptus = _random_configs(50, seed=11)
    for q, (pan, tilt) in zip(qs, ptus, strict=True):
        values = {**dict(zip(JOINTS, q, strict=True)), "ptu_pan": pan, "ptu_tilt": tilt}
        robot.update_cfg(values)
        for link, T in tree.poses_root(values).items():
            assert np.max(np.abs(T - robot.get_transform(link, ROOT_LINK))) < TOL_M, link


def test_urdf_carries_joint_limits_and_every_capsule(tmp_path):
    robot = _urdf(tmp_path)
    for lim in CFG.arm.joints:
        joint = robot.joint_map[lim.name]
        assert joint.type == "revolute"
        assert joint.limit.lower == pytest.approx(lim.min_rad, abs=1e-12)
        assert joint.limit.upper == pytest.approx(lim.max_rad, abs=1e-12)
        assert joint.limit.velocity == pytest.approx(lim.max_speed_rad_s)
    names = {c.name for link in robot.robot.links for c in link.collisions}
    visuals = {v.name for link in robot.robot.links for v in link.visuals}
    for capsule in CFG.arm.capsules:
        assert f"{capsule.name}_end0" in names and f"{capsule.name}_end0" in visuals
    # a capsule's cylinder spans its segment: its ends are the capsule's end points
    kin = ArmKinematics(CFG.arm)
    q = np.array([0.3, -0.8, 0.9, -0.6, 0.4])
    robot.update_cfg(dict(zip(JOINTS, q, strict=True)))
    frames = kin.frames(q)
    for capsule in CFG.arm.capsules:
        if np.allclose(capsule.p0_m, capsule.p1_m):
            continue
        link = ROOT_LINK if capsule.link == 0 else f"link{capsule.link}"
        body = next(c for c in robot.link_map[link].collisions if c.name == f"{capsule.name}_body")
        T = robot.get_transform(link, ROOT_LINK) @ body.origin
        half = body.geometry.cylinder.length / 2
        ends = [T[:3, 3] - half * T[:3, 2], T[:3, 3] + half * T[:3, 2]]
        want = [frames[capsule.link][:3, :3] @ p + frames[capsule.link][:3, 3]
                for p in (np.asarray(capsule.p0_m), np.asarray(capsule.p1_m))]  # fmt: skip
        assert np.max(np.abs(np.array(ends) - np.array(want))) < TOL_M
        assert body.geometry.cylinder.radius == pytest.approx(capsule.radius_m)


def test_rpy_round_trips_including_gimbal_lock():
    rng = np.random.default_rng(3)
    for r, p, y in [*rng.uniform(-3, 3, size=(100, 3)), (0.2, np.pi / 2, 0.5), (0, -np.pi / 2, 1)]:
        R = rpy_matrix(r, p, y)
        assert np.allclose(rpy_matrix(*rpy_of(R)), R, atol=1e-12)


def test_quaternion_transforms_agree_with_the_matrices():
    """The recorder's per-tick /tf and TCP (plain-float quaternions) equal the tree's matrix
    transforms, which the tests above hold to yourdfpy and kinematics/."""
    tree = _tree()
    qs, ptus = _random_configs(100, seed=5)
    kin = ArmKinematics(CFG.arm)
    for q, (pan, tilt) in zip(qs, ptus, strict=True):
        values = {**dict(zip(JOINTS, q, strict=True)), "ptu_pan": pan, "ptu_tilt": tilt}
        mats = tree.transforms(values)
        quats = tree.quat_transforms(values)
        for (p, c, T), (p2, c2, t, quat) in zip(mats, quats, strict=True):
            assert (p, c) == (p2, c2)
            assert np.allclose(t, T[:3, 3], atol=1e-12)
            assert np.allclose(quat_matrix(quat), T[:3, :3], atol=1e-12)
        tcp_t, tcp_q = compose(quats, "tcp")
        assert np.max(np.abs(np.array(tcp_t) - kin.tcp_m(q))) < TOL_M
        assert np.allclose(quat_matrix(tcp_q), kin.frames(q)[5][:3, :3], atol=1e-9)


def quat_matrix(q):
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def test_matrix_to_quaternion_on_every_branch():
    rng = np.random.default_rng(8)
    cases = [rpy_matrix(*a) for a in rng.uniform(-3.2, 3.2, size=(300, 3))]
    cases += [rpy_matrix(np.pi, 0, 0), rpy_matrix(0, np.pi, 0), rpy_matrix(0, 0, np.pi)]
    for R in cases:
        assert np.allclose(quat_matrix(quaternion(R)), R, atol=1e-12)
