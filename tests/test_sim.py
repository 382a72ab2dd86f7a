"""Reduced simulated interactions (160x120, two views) on the CPU."""

import json

import mujoco
import numpy as np
import pytest

from siam.capture import read_capture, read_ground_truth, validate_capture
from siam.errors import ObjectFormatError
from siam.pipeline import SimulateConfig, simulate
from siam.sim.interaction import (
    PROTOCOL_MAX_FRACTION,
    InteractionConfig,
    Recording,
    depth_changed_share,
    run_interaction,
)
from siam.sim.render import DepthNoiseConfig, apply_depth_noise, opengl_to_opencv
from siam.sim.scene import build_scene, random_object_pose
from siam.types import CameraIntrinsics, GraspProposal, GraspSource, JointType

SMALL = dict(views=2, width=160, height=120, grasp="oracle")  # the robot, not the prior, under test

HINGE_SLIDE_MJCF = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 .1"/>
    <body name="cabinet" pos="0 0 0">
      <geom type="box" pos="-0.15 0 0.2" size="0.01 0.2 0.2" rgba=".6 .5 .4 1"/>
      <geom type="box" pos="0 0.19 0.2" size="0.15 0.01 0.2" rgba=".6 .5 .4 1"/>
      <geom type="box" pos="0 -0.19 0.2" size="0.15 0.01 0.2" rgba=".6 .5 .4 1"/>
      <geom type="box" pos="0 0 0.39" size="0.15 0.2 0.01" rgba=".6 .5 .4 1"/>
      <geom type="box" pos="0 0 0.01" size="0.15 0.2 0.01" rgba=".6 .5 .4 1"/>
      <body name="door" pos="0.16 0.18 0.2">
        <joint name="door_hinge" type="hinge" axis="0 0 1" range="0 100"/>
        <geom type="box" pos="0 -0.18 0" size="0.01 0.18 0.18" rgba=".3 .4 .6 1"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

NESTED_URDF = """<?xml version="1.0"?>
<robot name="lamp_box">
  <link name="base"><visual><geometry><box size="0.3 0.3 0.2"/></geometry><origin xyz="0 0 0.1"/></visual></link>
  <link name="plate"><visual><geometry><box size="0.3 0.3 0.01"/></geometry></visual></link>
  <joint name="plate_fix" type="fixed"><parent link="base"/><child link="plate"/><origin xyz="0 0 0.205"/></joint>
  <link name="slider"><visual><geometry><box size="0.04 0.25 0.15"/></geometry><origin xyz="0.02 0 0"/></visual>
    <visual><geometry><cylinder radius="0.01" length="0.1"/></geometry><origin xyz="0.05 0 0" rpy="1.5708 0 0"/></visual></link>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="slider"/><origin xyz="0.15 0 0.1"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.2" effort="10" velocity="1"/></joint>
  <link name="dial"><visual><geometry><sphere radius="0.03"/></geometry></visual></link>
  <joint name="spin" type="continuous"><parent link="plate"/><child link="dial"/><origin xyz="0 0 0.04"/><axis xyz="0 0 1"/></joint>
</robot>
"""


def check_interaction(result, capture_dir, expected_type):
    assert result.moved, result.reason
    assert 0.05 <= result.moved_fraction <= PROTOCOL_MAX_FRACTION
    cap = read_capture(capture_dir, with_labels=True)
    gt = read_ground_truth(capture_dir)
    assert validate_capture(capture_dir) == []
    assert gt.moved_part is not None
    joint = gt.joint_of(gt.moved_part)
    assert joint.type is expected_type
    assert abs(np.linalg.norm(joint.axis) - 1) < 1e-9
    np.testing.assert_allclose(cap.pre.T_world_cam, cap.post.T_world_cam, atol=5e-3)
    assert len(cap.views) == 2 and cap.meta.grasp_source is GraspSource.ORACLE
    assert [a["action"] for a in cap.meta.attempts] == ["proposed"]  # every attempt recorded (one here)
    assert cap.meta.attempts[0]["held_point_moved_m"] >= 0.01
    # The part moved only while the gripper held it: force flows through the grasp.
    assert cap.trajectory.force.max() > 0.5
    # Labels: background/robot -1 and object part ids only; the moved part is seen before and after.
    ids = {p.id for p in gt.parts}
    assert set(np.unique(cap.pre.labels)) <= ids | {-1}
    assert (cap.pre.labels == gt.moved_part).sum() > 50 and (cap.post.labels == gt.moved_part).sum() > 50
    # Frames and intrinsics agree: a labelled pixel back-projects onto the ground-truth part surface.
    ys, xs = np.nonzero((cap.pre.labels == gt.moved_part) & (cap.pre.depth > 0))
    i = len(ys) // 2
    z = cap.pre.depth[ys[i], xs[i]]
    K = cap.pre.K
    p_cam = np.array([(xs[i] - K.cx) / K.fx * z, (ys[i] - K.cy) / K.fy * z, z])
    p_world = cap.pre.T_world_cam[:3, :3] @ p_cam + cap.pre.T_world_cam[:3, 3]
    import trimesh

    _, dist, _ = trimesh.proximity.closest_point(gt.meshes[gt.moved_part], p_world[None])
    assert dist[0] < 0.01 + 0.005 * z  # depth noise and quantisation
    return cap, gt


def test_prismatic_interaction(small_capture):
    check_interaction(small_capture, small_capture.capture_dir, JointType.PRISMATIC)
    cfg = json.loads((small_capture.capture_dir / "config.json").read_text())
    assert cfg["seed"] == 3 and "git_commit" in cfg


def test_revolute_interaction(tmp_path):
    r = simulate(SimulateConfig(out=tmp_path / "cap", category="safe", seed=1, **SMALL))
    cap, gt = check_interaction(r, r.capture_dir, JointType.REVOLUTE)
    joint = gt.joint_of(gt.moved_part)
    assert abs(joint.axis[2]) > 0.99  # a safe door hinges about a vertical axis


def test_same_seed_same_capture(tmp_path, small_capture):
    again = simulate(SimulateConfig(out=tmp_path / "again", category="storage", seed=3, part="drawer_1_0",
                                    storage_layout=[["door"], ["drawer"]], size="tabletop", **SMALL))
    a, b = read_capture(small_capture.capture_dir), read_capture(again.capture_dir)
    np.testing.assert_array_equal(a.post.depth, b.post.depth)
    np.testing.assert_array_equal(a.views[1].rgb, b.views[1].rgb)
    np.testing.assert_array_equal(a.trajectory.positions, b.trajectory.positions)


def test_external_mjcf_hinge(tmp_path):
    path = tmp_path / "cabinet.xml"
    path.write_text(HINGE_SLIDE_MJCF)
    r = simulate(SimulateConfig(out=tmp_path / "cap", mjcf=path, seed=0, **SMALL))
    _, gt = check_interaction(r, r.capture_dir, JointType.REVOLUTE)
    joint = gt.joints[0]
    assert joint.name == "door_hinge" and np.isclose(joint.upper, np.radians(100))
    assert (r.capture_dir / "gt" / "object" / "cabinet.xml").is_file()


def test_external_urdf_primitives_fixed_and_continuous(tmp_path):
    path = tmp_path / "obj" / "mobility.urdf"
    path.parent.mkdir()
    path.write_text(NESTED_URDF)
    r = simulate(SimulateConfig(out=tmp_path / "cap", urdf=path, seed=0, part="slider", **SMALL))
    _, gt = check_interaction(r, r.capture_dir, JointType.PRISMATIC)
    names = {p.name: p for p in gt.parts}
    assert names["base"].links == ["base", "plate"]  # fixed joints fuse links into one part
    types = {j.name: j.type for j in gt.joints}
    assert types == {"slide": JointType.PRISMATIC, "spin": JointType.REVOLUTE}
    spin = next(j for j in gt.joints if j.name == "spin")
    assert spin.parent_part == names["base"].id and np.isclose(spin.upper - spin.lower, 2 * np.pi)


def _cabinet_scene(tmp_path):
    """The test cabinet (HINGE_SLIDE_MJCF) placed before the fixed arm, and its object pose."""
    path = tmp_path / "cabinet.xml"
    path.write_text(HINGE_SLIDE_MJCF)
    T = random_object_pose(np.array([[-0.16, -0.2, 0.0], [0.17, 0.2, 0.4]]), np.random.default_rng(0))
    return build_scene(T, CameraIntrinsics.realsense_like(160, 120), mjcf=path), T


def test_a_grasp_on_the_base_records_no_motion(tmp_path):
    scene, T = _cabinet_scene(tmp_path)
    top = T[:3, :3] @ np.array([0.12, 0.0, 0.4]) + T[:3, 3]  # the front of the cabinet top panel

    def grasp_top(s, pre, rigid=()):
        front = T[:3, :3] @ np.array([1.0, 0.0, 0.0])
        approach = -front + np.array([0.0, 0.0, -1.0])
        return GraspProposal(point=top, approach=approach / np.linalg.norm(approach), pull=front,
                             source=GraspSource.USER)

    result, _ = run_interaction(scene, grasp_top, InteractionConfig(), np.random.default_rng(0), Recording(views=0))
    assert not result.moved and "static base" in result.reason
    assert result.states_after == pytest.approx(result.states_before, abs=1e-4)
    # Every attempt is recorded. The gripper held on, the pull stalled both ways: the robot's own
    # evidence that the face is rigid, so the next candidate (this grasp function has no other).
    assert [a["action"] for a in result.attempts] == ["proposed", "next candidate", "next candidate"]
    assert all(a["held"] and a["rigid"] and a["directions_pulled"] == 2 for a in result.attempts)
    assert all(a["held_point_moved_m"] < 0.01 for a in result.attempts)
    # Back at the viewpoint after each, the wrist camera saw nothing move either.
    assert all(a["seen_moved_share"] < 0.01 for a in result.attempts)


def test_a_door_grasped_beside_its_hinge_moves_and_the_wrist_camera_sees_it(tmp_path):
    """A grasp a centimetre from the hinge swings the door to the protocol's cap, counted from the
    pre frame (the code before counted each pull's cap from its own start and took the door to
    its stop), while the held point travels millimetres: the robot's own camera, back at the
    viewpoint, sees the door moved, and the attempt is one that moved it."""
    scene, T = _cabinet_scene(tmp_path)
    front = T[:3, :3] @ np.array([1.0, 0.0, 0.0])
    beside_hinge = T[:3, :3] @ np.array([0.17, 0.175, 0.2]) + T[:3, 3]  # 1.1 cm from the hinge's axis

    def grasp_fn(s, pre, rigid=()):
        return GraspProposal(point=beside_hinge, approach=-front, pull=front, source=GraspSource.USER, part="door")

    result, _ = run_interaction(scene, grasp_fn, InteractionConfig(), np.random.default_rng(0), Recording(views=0))
    (attempt,) = result.attempts
    assert attempt["held_point_moved_m"] < 0.01 and attempt["seen_moved_share"] >= 0.01
    assert result.moved and not attempt["rigid"]
    (part,) = scene.part_joint
    assert result.states_after[part] - result.states_before[part] > 0.2


def test_the_camera_counts_a_changed_depth_and_not_a_pixel_of_shift_or_far_noise():
    rng = np.random.default_rng(0)
    _, xx = np.mgrid[0:120, 0:160]
    before = (1.0 + 0.002 * xx + 0.5 * (xx > 80)).astype(np.float32)  # a step edge at column 80
    before[:10] = 2.9 + rng.normal(0, 0.01, (10, 160))  # a far floor at the edge of the range
    before[100:, :20] = 0.0  # no depth there
    shifted = before.copy()
    shifted[:, 1:] = before[:, :-1]  # the camera back a pixel off
    shifted[:10] = 2.9 + rng.normal(0, 0.01, (10, 160))
    assert depth_changed_share(before, shifted, 0.03) == 0.0
    opened = shifted.copy()
    opened[40:60, 20:60] -= 0.1  # a door swung 10 cm towards the camera over 800 of the pixels
    share = depth_changed_share(before, opened, 0.03)
    assert share == pytest.approx(800 / (before > 0).sum(), rel=0.01)
    assert depth_changed_share(before, np.zeros_like(before), 0.03) == 0.0


def test_a_rigid_face_is_not_proposed_again(tmp_path):
    """After a grasp found rigid, the grasp function is told where; one that honours it moves on
    to the door, on the second attempt."""
    scene, T = _cabinet_scene(tmp_path)
    front = T[:3, :3] @ np.array([1.0, 0.0, 0.0])
    top = T[:3, :3] @ np.array([0.12, 0.0, 0.4]) + T[:3, 3]
    edge = T[:3, :3] @ np.array([0.17, -0.12, 0.2]) + T[:3, 3]
    told = []

    def grasp_fn(s, pre, rigid=()):
        told.append(len(rigid))
        if not any(np.linalg.norm(np.asarray(r) - top) < 1e-6 for r in rigid):
            approach = -front + np.array([0.0, 0.0, -1.0])
            return GraspProposal(point=top, approach=approach / np.linalg.norm(approach), pull=front,
                                 source=GraspSource.USER)
        return GraspProposal(point=edge, approach=-front, pull=front, source=GraspSource.USER)

    result, grasp = run_interaction(scene, grasp_fn, InteractionConfig(), np.random.default_rng(0), Recording(views=0))
    assert told == [0, 1]
    assert [a["rigid"] for a in result.attempts] == [True, False]
    assert result.moved and np.allclose(grasp.point, edge)


def test_a_wrong_direction_is_retried_the_other_way(tmp_path):
    """The robot pushes a door shut against its stop, senses that the held point does not move,
    and pulls instead, without letting go: judged from its own sensing, recorded in the attempt
    (the push as proposed, the pull as the last direction)."""
    scene, T = _cabinet_scene(tmp_path)
    front = T[:3, :3] @ np.array([1.0, 0.0, 0.0])
    edge = T[:3, :3] @ np.array([0.17, -0.12, 0.2]) + T[:3, 3]  # the door's free edge, outer face

    def push_in(s, pre, rigid=()):
        return GraspProposal(point=edge, approach=-front, pull=-front, source=GraspSource.USER, part="door")

    result, grasp = run_interaction(scene, push_in, InteractionConfig(), np.random.default_rng(0), Recording(views=0))
    # One grasp: the push stalls, the pull the other way while still holding moves the door.
    (attempt,) = result.attempts
    assert attempt["action"] == "proposed" and attempt["directions_pulled"] == 2 and not attempt["rigid"]
    assert attempt["primitive"] == "pull" and attempt["held_point_moved_m"] >= 0.01
    assert attempt["proposed_primitive"] == "push" and np.allclose(attempt["proposed_direction"], -front)
    assert np.allclose(attempt["approach"], -front)
    assert result.moved and np.dot(grasp.pull, front) > 0.99
    (part,) = scene.part_joint
    assert result.states_after[part] - result.states_before[part] > 0.1


def test_a_gripper_that_closed_on_nothing_reaches_deeper_and_holds(tmp_path):
    """The contact point lies 2.5 cm in front of the door (as a noisy cloud at range gives it):
    the gripper closes on air, senses it, opens, reaches further along the approach and closes
    on the door; the attempt records how much deeper. With reaching deeper off, it holds nothing."""
    scene, T = _cabinet_scene(tmp_path)
    front = T[:3, :3] @ np.array([1.0, 0.0, 0.0])
    edge = T[:3, :3] @ np.array([0.17 + 0.025, -0.12, 0.2]) + T[:3, 3]  # 2.5 cm in front of the outer face

    def pull_out(s, pre, rigid=()):
        return GraspProposal(point=edge, approach=-front, pull=front, source=GraspSource.USER, part="door")

    result, _ = run_interaction(scene, pull_out, InteractionConfig(max_attempts=1), np.random.default_rng(0),
                                Recording(views=0))
    (attempt,) = result.attempts
    assert attempt["held"] and attempt["reached_deeper_m"] == pytest.approx(0.015) and result.moved
    (tmp_path / "again").mkdir()
    scene, _ = _cabinet_scene(tmp_path / "again")
    result, _ = run_interaction(scene, pull_out, InteractionConfig(max_attempts=1, reach_deeper_m=0.0),
                                np.random.default_rng(0), Recording(views=0))
    (attempt,) = result.attempts
    assert not attempt["held"] and "reached_deeper_m" not in attempt and not result.moved


def test_object_without_joints_is_rejected(tmp_path):
    path = tmp_path / "rock.urdf"
    path.write_text('<robot name="rock"><link name="base"><visual><geometry><box size=".1 .1 .1"/></geometry></visual></link></robot>')
    with pytest.raises(ObjectFormatError, match="no movable joint"):
        build_scene(np.eye(4), CameraIntrinsics.realsense_like(160, 120), urdf=path)


def test_depth_noise_is_seeded_grows_with_depth_and_switches_off():
    depth = np.tile(np.linspace(0.5, 2.5, 200, dtype=np.float32), (200, 1))
    cfg = DepthNoiseConfig(n_holes_max=0)
    a = apply_depth_noise(depth, np.random.default_rng(1), cfg)
    b = apply_depth_noise(depth, np.random.default_rng(1), cfg)
    np.testing.assert_array_equal(a, b)
    err = (a - depth)
    near, far = err[:, :40][a[:, :40] > 0], err[:, -40:][a[:, -40:] > 0]
    assert far.std() > 4 * near.std()
    edges = np.ones((50, 50), np.float32)
    edges[:, 25:] = 2.0
    dropped = apply_depth_noise(edges, np.random.default_rng(0), DepthNoiseConfig(n_holes_max=0, edge_dropout=1.0))
    assert np.all(dropped[:, 24:26] == 0) and np.all(dropped[:, :20] > 0)


def test_opengl_to_opencv_flips_y_and_z_and_is_its_own_inverse():
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    cv = opengl_to_opencv(T)
    np.testing.assert_allclose(cv[:3, 2], [0, 0, -1])  # OpenGL cameras look along -z
    np.testing.assert_allclose(opengl_to_opencv(cv), T)
    assert mujoco.mjtJoint.mjJNT_HINGE == 3  # the scene relies on MuJoCo's enum values


WORLD_BASE_MJCF = """
<mujoco model="wall_cabinet">
  <compiler angle="degree"/>
  <default><default class="panel"><geom type="box" rgba="0.8 0.7 0.55 1"/></default></default>
  <worldbody>
    <geom class="panel" pos="0 0 0.01" size="0.15 0.2 0.01"/>
    <geom class="panel" pos="0 0 0.39" size="0.15 0.2 0.01"/>
    <geom class="panel" pos="0 -0.19 0.2" size="0.15 0.01 0.18"/>
    <geom class="panel" pos="0 0.19 0.2" size="0.15 0.01 0.18"/>
    <geom class="panel" pos="-0.14 0 0.2" size="0.01 0.18 0.18"/>
    <body name="door" pos="0.16 -0.2 0.2">
      <joint name="door_hinge" type="hinge" axis="0 0 -1" range="0 110"/>
      <geom class="panel" pos="0 0.2 0" size="0.01 0.2 0.19"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_mjcf_whose_world_is_the_base(tmp_path):
    """Static geoms straight in the worldbody, the door jointed to the world (as robosuite and
    other MJCF libraries write it): one fixed base holding the world geoms, the door a part."""
    path = tmp_path / "cabinet.xml"
    path.write_text(WORLD_BASE_MJCF)
    scene = build_scene(np.eye(4), CameraIntrinsics.realsense_like(160, 120), mjcf=path)
    assert [p.name for p in scene.parts] == ["world_base", "door"]
    meshes = scene.part_meshes()
    assert np.ptp(meshes[0].vertices, axis=0) == pytest.approx([0.3, 0.4, 0.4], abs=1e-6)
    (joint,) = scene.gt_joints({1: 0.0}, {1: 0.0})
    assert joint.name == "door_hinge" and np.isclose(joint.upper, np.radians(110))
    assert path.read_text() == WORLD_BASE_MJCF  # the user's file is read, never rewritten


def test_urdf_scale_gives_lengths_and_prismatic_limits_in_metres(tmp_path):
    path = tmp_path / "obj" / "mobility.urdf"
    path.parent.mkdir()
    path.write_text(NESTED_URDF)
    K = CameraIntrinsics.realsense_like(160, 120)
    full, half = build_scene(np.eye(4), K, urdf=path), build_scene(np.eye(4), K, urdf=path, scale=0.5)
    for part in full.part_meshes():
        np.testing.assert_allclose(np.ptp(half.part_meshes()[part].vertices, axis=0),
                                   0.5 * np.ptp(full.part_meshes()[part].vertices, axis=0), atol=1e-6)
    slide = {j.name: j for j in half.gt_joints({1: 0.0, 2: 0.0}, {1: 0.0, 2: 0.0})}["slide"]
    assert np.isclose(slide.upper, 0.1)


def test_mjcf_scale_scales_every_length(tmp_path):
    path = tmp_path / "cabinet.xml"
    path.write_text(WORLD_BASE_MJCF)
    K = CameraIntrinsics.realsense_like(160, 120)
    full, half = build_scene(np.eye(4), K, mjcf=path), build_scene(np.eye(4), K, mjcf=path, scale=0.5)
    for part, mesh in full.part_meshes().items():
        np.testing.assert_allclose(np.ptp(half.part_meshes()[part].vertices, axis=0), 0.5 * np.ptp(mesh.vertices, axis=0),
                                   atol=1e-6)
    (a,), (b,) = full.gt_joints({1: 0.0}, {1: 0.0}), half.gt_joints({1: 0.0}, {1: 0.0})
    np.testing.assert_allclose(b.origin, 0.5 * a.origin, atol=1e-9)
    assert b.upper == pytest.approx(a.upper)  # angles do not scale


def test_scale_only_for_external_objects(tmp_path, capsys):
    from siam.cli import main

    assert main(["simulate", "--category", "box", "--scale", "0.5", "--out", str(tmp_path / "c")]) == 2
    assert "--scale" in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_the_external_set_loads(tmp_path):
    from siam.objects.external_set import CONVENTIONS, write_external_set

    objects = write_external_set(tmp_path)
    assert len(objects) >= 20 and {o.convention for o in objects} == set(CONVENTIONS)
    assert json.loads((tmp_path / "manifest.json").read_text())[0]["path"] == objects[0].path
    K = CameraIntrinsics.realsense_like(160, 120)
    for o in objects:
        scene = build_scene(np.eye(4), K, scale=o.scale, **{o.kind: tmp_path / o.path})
        assert scene.part_joint, o.name


def test_a_link_without_inertial_gets_the_mass_of_its_shape(tmp_path):
    """PartNet-Mobility URDFs give no <inertial>: such a part weighs what its hull of wood would
    (a 1 g placeholder made the grasp so soft that the hand drifted centimetres off the part)."""
    path = tmp_path / "obj" / "mobility.urdf"
    path.parent.mkdir()
    path.write_text(NESTED_URDF)
    scene = build_scene(np.eye(4), CameraIntrinsics.realsense_like(160, 120), urdf=path)
    slider = scene.model.body("object/slider").id
    panel = 400.0 * 0.04 * 0.25 * 0.15  # 0.6 kg; the hull adds the handle bar sticking out of it
    assert panel <= scene.model.body_mass[slider] < 1.5 * panel


def test_the_oracle_grasps_a_handleless_door_at_the_middle_of_its_free_edge(tmp_path):
    """Without handle annotations the oracle grasps the door's free edge; along that edge it takes
    the middle, not an end where the fingers would close on the carcass's top or bottom too."""
    from siam.sim.oracle import surface_grasp
    from siam.types import RGBDFrame
    from test_reconstruct import K, depth_image, look_at

    path = tmp_path / "cabinet.xml"
    path.write_text(WORLD_BASE_MJCF)
    scene = build_scene(np.eye(4), K, mjcf=path)
    meshes = scene.part_meshes()
    T = look_at(np.array([1.0, 0.3, 0.8]), [0.1, 0.0, 0.2])  # from above the front: the top in view
    depths = np.stack([depth_image([meshes[p.id]], T) for p in scene.parts])
    depth = np.where(depths > 0, depths, np.inf).min(axis=0)
    labels = np.where(np.isfinite(depth), np.where(depths > 0, depths, np.inf).argmin(axis=0), -1).astype(np.int32)
    pre = RGBDFrame(rgb=np.zeros((K.height, K.width, 3), np.uint8), depth=np.where(np.isfinite(depth), depth, 0.0).astype(np.float32),
                    T_world_cam=T, K=K, t=0.0, labels=labels)
    grasp = surface_grasp(scene, pre, np.random.default_rng(0))
    assert grasp.point[1] > 0.15  # the free edge (the hinge is at y = -0.2, the door 0.4 m wide)
    assert abs(grasp.point[2] - 0.2) < 0.05, grasp.point  # the door spans z 0.01-0.39: the middle of its edge
