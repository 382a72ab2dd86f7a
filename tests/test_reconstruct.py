"""Reconstruction on analytic fixtures: a box and a box with a drawer, ray-cast exactly."""

import numpy as np
import pytest
import trimesh

from siam.evaluate.metrics import chamfer_distance_mm
from siam.geometry import joint_transform
from siam.kinematics.parts import part_labels, same_motion
from siam.perceive.cloud import CloudConfig
from siam.reconstruct import ReconstructConfig, reconstruct
from siam.reconstruct.split import vertex_labels, voxel_labels
from siam.types import (
    CameraIntrinsics,
    Capture,
    CaptureMeta,
    EETrajectory,
    GraspProposal,
    GraspSource,
    JointEstimate,
    JointType,
    RGBDFrame,
    SolverStatus,
)

K = CameraIntrinsics.realsense_like(320, 240)  # at 160 x 120 a pixel spans two voxels
FLOOR = trimesh.creation.box(extents=(4.0, 4.0, 0.02), transform=trimesh.transformations.translation_matrix((0, 0, -0.01)))

CUT = CloudConfig().cut  # the default depth cut of perception


def look_at(eye, target) -> np.ndarray:
    """OpenCV camera (z forward, y down) at ``eye`` looking at ``target``."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def depth_image(meshes, T_world_cam) -> np.ndarray:
    import open3d.core as o3c

    from siam.raycast import camera_rays, mesh_scene

    scene = mesh_scene(meshes)
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    origins, dirs = camera_rays(K, T_world_cam, u, v)
    rays = np.hstack([origins, dirs]).astype(np.float32)
    t = scene.cast_rays(o3c.Tensor(rays))["t_hit"].numpy()  # along unnormalised dirs: t is the z depth
    return np.where(np.isfinite(t), t, 0.0).reshape(K.height, K.width).astype(np.float32)


def frame(meshes, T, t=0.0) -> RGBDFrame:
    return RGBDFrame(rgb=np.zeros((K.height, K.width, 3), np.uint8), depth=depth_image(meshes, T), T_world_cam=T,
                     K=K, t=t)


def make_capture(pre_meshes, post_meshes, view_meshes_poses, grasp_point=(0.6, 0.0, 0.2), T=None) -> Capture:
    T = look_at(np.array([1.2, -0.5, 0.9]), [0.45, 0.0, 0.15]) if T is None else T
    views = [frame(m, Tv, t=1.0 + i) for i, (m, Tv) in enumerate(view_meshes_poses)]
    n = 5
    trajectory = EETrajectory(t=np.linspace(0, 10, n), positions=np.tile([1.5, 0.0, 1.0], (n, 1)),
                              quaternions=np.tile([1.0, 0, 0, 0], (n, 1)), gripper=np.zeros(n), force=np.zeros(n))
    grasp = GraspProposal(point=np.array(grasp_point), approach=np.array([-1.0, 0, 0]), pull=np.array([1.0, 0, 0]),
                          source=GraspSource.ORACLE)
    meta = CaptureMeta(robot="none", object_name="fixture", grasp_source=GraspSource.ORACLE, moved=True, moved_reason="")
    return Capture(pre=frame(pre_meshes, T), post=frame(post_meshes, T, t=11.0), views=views, trajectory=trajectory,
                   grasp=grasp, meta=meta)


def box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def sample(mesh, n=10_000, seed=0) -> np.ndarray:
    return trimesh.sample.sample_surface(mesh, n, seed=seed)[0]


def object_points(capture: Capture, n=2048) -> np.ndarray:
    from siam.perceive.cloud import object_cloud

    return object_cloud(capture.pre).sampled.points


def test_static_box_is_closed_and_close_to_the_truth():
    obj = box((0.3, -0.2, 0.0), (0.6, 0.2, 0.3))
    side = look_at(np.array([0.45, -1.0, 0.6]), [0.45, 0.0, 0.15])
    capture = make_capture([obj, FLOOR], [obj, FLOOR], [([obj, FLOOR], side)])
    points = object_points(capture)
    rec = reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT,
                      cfg=ReconstructConfig(wall_thickness=None))
    assert set(rec.parts) == {0}
    mesh = rec.parts[0]
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    # The unseen back and bottom close the box: the whole surface is within a few millimetres.
    assert chamfer_distance_mm(sample(mesh), sample(obj, seed=1)) < 5.0  # a pixel spans ~4 mm here
    assert abs(mesh.volume - obj.volume) / obj.volume < 0.1
    # The base frame sits at the bottom of the extent with z up.
    assert rec.T_world_base[2, 3] == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(rec.T_world_base[:3, 2], [0, 0, 1], atol=1e-9)


def test_hollow_prior_adds_an_inner_wall():
    obj = box((0.3, -0.2, 0.0), (0.6, 0.2, 0.3))
    capture = make_capture([obj, FLOOR], [obj, FLOOR], [])
    points = object_points(capture)
    solid = reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT, cfg=ReconstructConfig(wall_thickness=None))
    shell = reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT, cfg=ReconstructConfig(wall_thickness=0.02))
    assert shell.parts[0].is_watertight
    assert shell.parts[0].volume < 0.6 * solid.parts[0].volume  # a 2 cm shell round a 30-40 cm box


def test_no_wall_where_carving_stopped_in_mid_air():
    from siam.reconstruct.meshing import hollow

    # A 40-voxel cube, its front face observed (measured), carving reaching in through a slot
    # and stopping 15 voxels deep: the slot's end is where the rays ended, not a surface.
    n, v = 40, 0.01
    field = np.full((n + 8, n + 8, n + 8), 1.0, np.float32)
    field[4:-4, 4:-4, 4:-4] = -1.0
    field[4:19, 20:28, 20:28] = 1.0  # the carved slot, from the front face (x = 4) inwards
    measured = np.zeros(field.shape, bool)
    measured[2:7, 4:-4, 4:-4] = True  # the front surface's band
    measured[4:19, 20:28, 20:28] = False
    outside = np.ones(field.shape, bool)
    outside[4:-4, 4:-4, 4:-4] = False
    old = hollow(field, measured, v, 0.02, 2.0)
    new = hollow(field, measured, v, 0.02, 2.0, outside)
    end = (slice(19, 20), slice(22, 26), slice(22, 26))  # the voxels just beyond the slot's end
    assert (old[end] < 0).all()  # every boundary of the unseen space made a wall
    assert (new[end] > 0).all()  # only evidence does
    # The walls behind the observed front and the extent's faces stand either way.
    for f in (old, new):
        assert (f[5, 10:15, 10:15] < 0).all() and f[30, 4, 30] < 0 and f[30, 30, -5] < 0
        assert (f[25, 12:30, 12:30] > 0).all()  # the hollow inside


def test_a_solid_no_frame_measured_is_dropped_however_large():
    from siam.reconstruct.meshing import drop_unseen, hollow

    # Two boxes of one field: the first seen (its front measured) and hollowed into a shell
    # round an empty inside, the second unseen space that no observation touches (behind the
    # object, where the rays ran out of range), a third of the first's volume.
    v = 0.01
    field = np.full((44, 30, 30), 1.0, np.float32)
    field[4:24, 4:26, 4:26] = -1.0
    field[30:38, 4:26, 8:22] = -1.0
    measured = np.zeros(field.shape, bool)
    measured[2:7, 4:26, 4:26] = True  # the first box's front band
    shell = hollow(field, measured, v, 0.02, 2.0)
    assert shell[14, 15, 15] > 0 and shell[34, 15, 15] > 0  # both hollow: the shell's inner surface is unmeasured
    kept = drop_unseen(shell, measured, 0.02)
    assert (kept[5, 5:25, 5:25] < 0).all() and (kept[14, 15, 15] > 0)  # the seen shell, still hollow
    assert not (kept[28:, :, :] < 0).any()  # the unseen box is gone
    assert (drop_unseen(shell, measured, 0.0) == shell).all()
    # With nothing measured at all, the solid with the most measured surface (here: any) stays.
    assert (drop_unseen(shell, np.zeros_like(measured), 0.02) < 0).any()


def test_space_seen_past_after_the_motion_is_not_static():
    from siam.reconstruct.meshing import mesh_from_field
    from siam.reconstruct.split import split_parts

    # A 30-voxel block under a 4-voxel lid; the post frame saw past the block's top 6 voxels (the
    # space under an opened lid), but not past where the lid's motion carried them: they may be
    # lid or empty, never static.
    v = 0.01
    field = np.full((40, 40, 48), 1.0, np.float32)
    field[5:35, 5:35, 5:35] = -1.0
    field[5:35, 5:35, 35:39] = -1.0  # the lid, directly on top
    measured = np.zeros(field.shape, bool)
    whole = mesh_from_field(field, np.zeros(3), v)
    verts = np.asarray(whole.vertices)
    points = verts[::7]
    labels = np.where(points[:, 2] > 0.345, 1, 0)
    joint = JointEstimate(type=JointType.REVOLUTE, axis=np.array([0.0, 1.0, 0.0]), origin=np.array([0.35, 0.2, 0.39]),
                          delta=np.radians(40), residual=0.0, status=SolverStatus.CONVERGED)
    not_static = np.zeros(field.shape, bool)
    not_static[8:32, 8:32, 29:35] = True
    cfg = ReconstructConfig(wall_thickness=None)
    before, none = split_parts(field, measured, np.zeros(3), v, whole, points, labels, {1: joint}, cfg)
    parts, unclaimed = split_parts(field, measured, np.zeros(3), v, whole, points, labels, {1: joint}, cfg,
                                   not_static=not_static)
    assert not none.any() and unclaimed.any() and not (unclaimed & ~not_static).any()
    # The base loses the slab (what the lid claims within its reach is the lid's).
    assert parts[0].volume < before[0].volume - 0.5 * unclaimed.sum() * v ** 3
    assert parts[0].contains([[0.2, 0.2, 0.33]]).tolist() == [False] and before[0].contains([[0.2, 0.2, 0.33]]).tolist() == [True]


def drawer_fixture():
    """A carcass and a drawer front proud of it, pulled 8 cm out: (carcass, front, capture, points,
    labels, joint)."""
    carcass = box((0.3, -0.2, 0.0), (0.6, 0.2, 0.3))
    front = box((0.6, -0.18, 0.05), (0.62, 0.18, 0.25))
    delta = 0.08
    moved = front.copy()
    moved.apply_translation((delta, 0, 0))
    capture = make_capture([carcass, front, FLOOR], [carcass, moved, FLOOR], [])
    points = object_points(capture)
    labels = np.where(points[:, 0] > 0.6 - 1e-3, 1, 0)
    joint = JointEstimate(type=JointType.PRISMATIC, axis=np.array([1.0, 0, 0]), origin=None, delta=delta,
                          residual=0.0, status=SolverStatus.CONVERGED)
    return carcass, front, capture, points, labels, joint


def test_drawer_is_split_from_its_carcass_and_mapped_back():
    carcass, front, capture, points, labels, joint = drawer_fixture()
    rec = reconstruct(capture, points, labels, {1: joint}, CUT, cfg=ReconstructConfig(wall_thickness=None))
    assert set(rec.parts) == {0, 1}
    for mesh in rec.parts.values():
        assert mesh.is_watertight and mesh.is_winding_consistent
    # The drawer is reconstructed where it was before the interaction, not where it moved to.
    drawer_front = sample(rec.parts[1])
    assert np.percentile(drawer_front[:, 0], 99) < 0.63
    assert chamfer_distance_mm(sample(rec.whole), sample(trimesh.util.concatenate([carcass, front]), seed=1)) < 6.0


def test_vertex_vote_takes_the_majority_and_static_far_away():
    vertices = np.array([[0, 0, 0], [0.01, 0, 0], [1.0, 0, 0], [5.0, 0, 0]], float)
    points = np.array([[0, 0, 0], [0.005, 0, 0], [0.011, 0, 0], [1.0, 0, 0]], float)
    labels = np.array([2, 2, 0, 2])
    out = vertex_labels(vertices, points, labels, [0, 2], neighbours=2, reach=0.5)
    assert out[0] == 2 and out[2] == 2
    assert out[3] == 0  # no vote and nothing voted within reach: static


def test_proposals_with_one_motion_are_one_part():
    a = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0, 0]), None, 0.1, 0.0, SolverStatus.CONVERGED)
    b = JointEstimate(JointType.PRISMATIC, np.array([0.9995, 0.0316, 0]) / np.linalg.norm([0.9995, 0.0316, 0]), None,
                      0.105, 0.0, SolverStatus.CONVERGED)
    c = JointEstimate(JointType.REVOLUTE, np.array([0, 0, 1.0]), np.zeros(3), 0.3, 0.0, SolverStatus.CONVERGED)
    assert same_motion(a, b) and not same_motion(a, c)
    masks = np.zeros((3, 10), bool)
    masks[0, :5], masks[1, 5:7], masks[2, 7:] = True, True, True
    labels, joints, groups = part_labels(masks, {0: a, 1: b, 2: c})
    assert groups == {1: [0, 1], 2: [2]}  # part ids from 1: 0 is the static base
    assert joints[1] is a and joints[2] is c
    np.testing.assert_array_equal(labels, [1] * 7 + [2] * 3)


def test_a_lid_lifted_off_is_not_swept_into_its_pot():
    """The drawer prior (a prismatic part owns the inside behind its front) is for parts sliding
    sideways; a lid lifted upwards keeps to its own slab."""
    body = box((0.3, -0.15, 0.0), (0.6, 0.15, 0.2))
    lid = box((0.3, -0.15, 0.2), (0.6, 0.15, 0.22))
    delta = 0.05
    lifted = lid.copy()
    lifted.apply_translation((0, 0, delta))
    capture = make_capture([body, lid, FLOOR], [body, lifted, FLOOR], [])
    points = object_points(capture)
    labels = np.where(points[:, 2] > 0.2 + 1e-3, 1, 0)
    joint = JointEstimate(type=JointType.PRISMATIC, axis=np.array([0.0, 0, 1.0]), origin=None, delta=delta,
                          residual=0.0, status=SolverStatus.CONVERGED)
    rec = reconstruct(capture, points, labels, {1: joint}, CUT, cfg=ReconstructConfig(wall_thickness=None))
    assert rec.parts[1].is_watertight
    lo, hi = rec.parts[1].bounds
    assert lo[2] > 0.15 and hi[2] < 0.24  # the lid's slab, not the pot below it


def test_a_voxel_seen_empty_in_the_parts_frame_is_not_part():
    """Voxels near a moving part's surface join it, unless a frame after the motion saw past
    where the motion carried them (then they stay with the base)."""
    vertices = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    vlabels = np.array([1, 0])
    coords = np.array([[0.01, 0, 0], [0.02, 0, 0], [0.09, 0, 0]])
    joint = JointEstimate(JointType.REVOLUTE, np.array([0.0, 0, 1.0]), np.zeros(3), 0.3, 0.0, SolverStatus.CONVERGED)
    cfg = ReconstructConfig()
    np.testing.assert_array_equal(voxel_labels(coords, vertices, vlabels, {1: joint}, cfg), [1, 1, 0])

    def seen_empty(part, where):
        assert part == 1
        return where[:, 0] > 0.015

    np.testing.assert_array_equal(voxel_labels(coords, vertices, vlabels, {1: joint}, cfg, seen_empty), [1, 0, 0])


def _painted(meshes, T, lo, hi, t=0.0) -> RGBDFrame:
    """A frame whose RGB is the seen point's position, scaled from ``lo``..``hi`` to 0..255."""
    depth = depth_image(meshes, T)
    from siam.raycast import camera_rays

    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    origins, dirs = camera_rays(K, T, u, v)
    points = origins + depth.reshape(-1, 1) * dirs
    rgb = np.clip((points - lo) / (hi - lo) * 255, 0, 255).reshape(K.height, K.width, 3).astype(np.uint8)
    return RGBDFrame(rgb=rgb, depth=depth, T_world_cam=T, K=K, t=t)


def _painted_box():
    """(lo, hi, the box, a capture of it whose RGB is each seen point's position, see ``_painted``)."""
    lo, hi = np.array([0.3, -0.2, 0.0]), np.array([0.6, 0.2, 0.3])
    obj = box(lo, hi)
    capture = make_capture([obj, FLOOR], [obj, FLOOR], [])
    T = capture.pre.T_world_cam
    capture = Capture(pre=_painted([obj, FLOOR], T, lo, hi), post=_painted([obj, FLOOR], T, lo, hi, 11.0), views=[],
                      trajectory=capture.trajectory, grasp=capture.grasp, meta=capture.meta)
    return lo, hi, obj, capture


def test_the_mesh_takes_the_colours_the_frames_saw():
    lo, hi, obj, capture = _painted_box()
    points = object_points(capture)
    rec = reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT,
                      cfg=ReconstructConfig(wall_thickness=None))
    mesh, colours = rec.parts[0], rec.colours[0]
    assert colours.shape == (len(mesh.vertices), 3) and colours.dtype == np.uint8
    v = np.asarray(mesh.vertices)
    expected = np.clip((v - lo) / (hi - lo) * 255, 0, 255)
    # The top and the two faces the camera sees (+x, -y): each vertex the colour of where it is,
    # to within about a pixel's and a voxel's worth of the gradient.
    seen = (v[:, 2] > hi[2] - 0.004) | (v[:, 0] > hi[0] - 0.004) | (v[:, 1] < lo[1] + 0.004)
    seen &= np.all((v > lo + 0.01) | (v < lo + 0.004), axis=1) & np.all((v < hi - 0.01) | (v > hi - 0.004), axis=1)
    assert np.median(np.abs(colours[seen] - expected[seen])) < 6
    # The unseen back takes its nearest seen neighbour's colour, not grey.
    back = v[:, 1] > hi[1] - 0.004
    assert not np.all(colours[back] == 128)
    off = ReconstructConfig(wall_thickness=None, colour=False)
    assert reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT, cfg=off).colours == {}


def test_a_surface_within_the_sensors_noise_of_where_the_pre_frame_saw_it_stays_static():
    from scipy.spatial import cKDTree

    from siam.camera import backproject
    from siam.reconstruct.fusion import STATIC, _Frame, _segment

    # A wall 2.3 m ahead. A later view reads part of it 2 cm nearer than the pre frame did (the
    # noise of a depth sensor at that range is about that), where no pre surface lies within
    # 1.5 cm. A moving part, mapped back, could explain it only behind the wall, where the pre
    # camera saw nothing. Static it is: the pre camera did not see past it by more than its noise.
    T = look_at(np.array([0.0, 0.0, 1.0]), [1.0, 0.0, 1.0])
    wall = box((2.3, -3.0, -2.0), (2.4, 3.0, 4.0))
    pre = frame([wall], T)
    wall_points, _ = backproject(pre)
    nearer = wall_points[::50] + np.array([-0.02, 0.0, 0.0])
    door = box((2.25, 1.0, 0.0), (2.3, 1.8, 2.0))  # a part's pre surface, off to the side
    M = np.eye(4)
    M[:3, 3] = [-0.5, 0.0, 0.0]  # the part's motion from pre to the view: towards the camera
    view = _Frame("view 000", frame([wall], T, t=5.0), {1: M}, moved=True, points=nearer)
    refs = {STATIC: cKDTree(wall_points), 1: cKDTree(sample(door, 2000))}
    labels = _segment(view, refs, pre, ReconstructConfig())
    assert (labels == STATIC).mean() > 0.99


def test_a_drawer_keeps_the_inside_it_sweeps():
    # Hollow carcass prior on: the drawer owns the unseen inside behind its front, swept against its
    # axis. That inside holds none of the drawer's proposal points and is the drawer's all the same.
    _, _, capture, points, labels, joint = drawer_fixture()
    rec = reconstruct(capture, points, labels, {1: joint}, CUT)
    assert rec.parts[1].bounds[0, 0] < 0.45  # reaches well into the 30 cm deep carcass


def test_a_cavity_the_pre_frame_never_saw_behind_is_kept():
    """An oven-like carcass seen level from the front: before, only its closed door; after the door
    swings open, the back wall 0.4 m behind it. The surfaces the motion revealed bound the object
    too, a wall's thickness behind them, so the back wall is not cut away as lying outside the
    pre cloud's box."""
    from siam.perceive.cloud import object_cloud

    carcass = [box((0.0, -0.2, 0.0), (0.02, 0.2, 0.3)), box((0.0, -0.2, 0.0), (0.4, -0.18, 0.3)),
               box((0.0, 0.18, 0.0), (0.4, 0.2, 0.3)), box((0.0, -0.2, 0.0), (0.4, 0.2, 0.02)),
               box((0.0, -0.2, 0.28), (0.4, 0.2, 0.3))]
    door = box((0.4, -0.2, 0.0), (0.42, 0.2, 0.3))
    axis, origin, angle = np.array([0.0, 0.0, 1.0]), np.array([0.42, -0.2, 0.0]), np.radians(-80.0)
    opened = door.copy().apply_transform(joint_transform(JointType.REVOLUTE, axis, origin, angle))
    T = look_at(np.array([1.4, 0.05, 0.15]), [0.0, 0.0, 0.15])  # level with the cavity: no top in view
    capture = make_capture([*carcass, door, FLOOR], [*carcass, opened, FLOOR], [], grasp_point=(0.42, 0.15, 0.15), T=T)
    points = object_points(capture)
    assert points[:, 0].min() > 0.39  # the pre frame saw the door alone
    labels = np.ones(len(points), np.int64)
    joint = JointEstimate(JointType.REVOLUTE, axis, origin, angle, 0.0, SolverStatus.CONVERGED)
    post_points = object_cloud(capture.post).dense.points
    cfg = ReconstructConfig()  # 2 cm walls

    def back_wall_hit(rec) -> float:
        hits, _, _ = rec.parts[0].ray.intersects_location([T[:3, 3]], [[-1.0, -0.05 / 1.4, 0.0]])
        return float(hits[:, 0].min()) if len(hits) else np.inf  # the deepest surface along the ray

    assert back_wall_hit(reconstruct(capture, points, labels, {1: joint}, CUT, cfg)) > 0.1  # no back wall
    rec = reconstruct(capture, points, labels, {1: joint}, CUT, cfg, post_points=post_points)
    assert back_wall_hit(rec) == pytest.approx(0.0, abs=0.006)  # a wall's thickness behind its inside face


def test_a_revealed_wall_ends_where_the_pre_frame_saw_the_outside():
    """A thin-walled carcass (6 mm panels) seen from above: the pre frame saw its top, which reaches
    the back. The back wall's inside, revealed through the opened door, gets no wall past the box
    the pre cloud already bounds: the model's back stays at the true back, not 2 cm behind the
    inside face."""
    from siam.perceive.cloud import object_cloud

    t = 0.006
    carcass = [box((0.0, -0.2, 0.0), (t, 0.2, 0.3)), box((0.0, -0.2, 0.0), (0.4, -0.2 + t, 0.3)),
               box((0.0, 0.2 - t, 0.0), (0.4, 0.2, 0.3)), box((0.0, -0.2, 0.0), (0.4, 0.2, t)),
               box((0.0, -0.2, 0.3 - t), (0.4, 0.2, 0.3))]
    door = box((0.4, -0.2, 0.0), (0.4 + t, 0.2, 0.3))
    axis, origin, angle = np.array([0.0, 0.0, 1.0]), np.array([0.4 + t, -0.2, 0.0]), np.radians(-80.0)
    opened = door.copy().apply_transform(joint_transform(JointType.REVOLUTE, axis, origin, angle))
    T = look_at(np.array([1.2, 0.05, 0.7]), [0.2, 0.0, 0.15])  # from above: the top is in view
    capture = make_capture([*carcass, door, FLOOR], [*carcass, opened, FLOOR], [], grasp_point=(0.4 + t, 0.15, 0.15), T=T)
    points = object_points(capture)
    labels = np.where(points[:, 0] > 0.39, 1, 0)
    joint = JointEstimate(JointType.REVOLUTE, axis, origin, angle, 0.0, SolverStatus.CONVERGED)
    post_points = object_cloud(capture.post).dense.points
    seen_back = post_points[post_points[:, 0] < 0.02]
    assert len(seen_back) > 50  # the back wall's inside was revealed through the opening
    rec = reconstruct(capture, points, labels, {1: joint}, CUT, ReconstructConfig(), post_points=post_points)
    assert rec.whole.bounds[0, 0] > -0.007  # the true back is at x = 0 (a 2 cm wall behind the inside face: -0.020)


def test_only_what_lay_behind_the_pre_surface_counts_as_revealed():
    """A post point the pre frame saw at its own depth (a surface both frames saw alike) was not
    revealed by the motion and gets no wall behind it; one behind the pre surface was."""
    from siam.perceive.cloud import object_cloud
    from siam.reconstruct.fusion import _revealed_walls, _upright_box

    carcass = [box((0.0, -0.2, 0.0), (0.02, 0.2, 0.3)), box((0.0, -0.2, 0.0), (0.4, -0.18, 0.3)),
               box((0.0, 0.18, 0.0), (0.4, 0.2, 0.3)), box((0.0, -0.2, 0.0), (0.4, 0.2, 0.02)),
               box((0.0, -0.2, 0.28), (0.4, 0.2, 0.3))]
    door = box((0.4, -0.2, 0.0), (0.42, 0.2, 0.3))
    opened = door.copy().apply_transform(joint_transform(JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]),
                                                         np.array([0.42, -0.2, 0.0]), np.radians(-80.0)))
    T = look_at(np.array([1.4, 0.05, 0.15]), [0.0, 0.0, 0.15])
    closed = make_capture([*carcass, door, FLOOR], [*carcass, door, FLOOR], [], T=T)
    cfg = ReconstructConfig()
    pre_points = object_cloud(closed.pre).sampled.points
    pre_box = _upright_box(pre_points, 0.0, T[:3, 3], cfg.extent_margin)
    same, _ = _revealed_walls(object_cloud(closed.post).dense.points, closed.pre, closed.post, pre_box, cfg)
    assert len(same) == 0  # nothing moved, nothing revealed
    moved = make_capture([*carcass, door, FLOOR], [*carcass, opened, FLOOR], [], T=T)
    revealed, _ = _revealed_walls(object_cloud(moved.post).dense.points, moved.pre, moved.post, pre_box, cfg)
    assert len(revealed) > 100 and revealed[:, 0].max() < 0.405  # the carcass behind where the door was (its front at 0.42)


def test_a_lid_opened_against_no_background_keeps_its_slab_and_its_pre_colours():
    """A box's lid (2 cm thick) swung open 40 degrees about its back edge, nothing behind it
    that the camera reads (a far floor beyond the sensor's range). The opened lid's underside,
    mapped back, lies 2 cm from any pre surface: it is the lid's, not a static slab floating
    above the box. The post frame sees the box's inside through where the lid was: that free
    space does not erase the lid's old place. The post frame reads every colour darker (the light
    falls differently once the lid tilts): the lid keeps the colour the pre frame saw."""
    from dataclasses import replace

    from scipy.spatial import cKDTree

    floor = box((0.25, -0.25, -0.02), (0.65, 0.25, 0.0))  # only under the box: the rest reads nothing
    walls = [box((0.3, -0.2, 0.0), (0.6, 0.2, 0.02)), box((0.3, -0.2, 0.0), (0.32, 0.2, 0.28)),
             box((0.58, -0.2, 0.0), (0.6, 0.2, 0.28)), box((0.3, -0.2, 0.0), (0.6, -0.18, 0.28)),
             box((0.3, 0.18, 0.0), (0.6, 0.2, 0.28))]
    lid = box((0.3, -0.2, 0.28), (0.6, 0.2, 0.3))
    angle = np.radians(40.0)
    hinge = joint_transform(JointType.REVOLUTE, np.array([0.0, -1.0, 0.0]), np.array([0.3, 0.0, 0.3]), angle)
    opened = lid.copy().apply_transform(hinge)
    assert opened.bounds[1][2] > 0.45  # the front edge went up
    capture = make_capture([floor, *walls, lid], [floor, *walls, opened], [])
    bright, dark = np.full_like(capture.pre.rgb, 200), np.full_like(capture.post.rgb, 80)
    capture = replace(capture, pre=replace(capture.pre, rgb=bright), post=replace(capture.post, rgb=dark))
    points = object_points(capture)
    labels = np.where(points[:, 2] > 0.28 + 1e-3, 1, 0)
    joint = JointEstimate(JointType.REVOLUTE, np.array([0.0, -1.0, 0.0]), np.array([0.3, 0.0, 0.3]), angle, 0.0,
                          SolverStatus.CONVERGED)
    rec = reconstruct(capture, points, labels, {1: joint}, CUT, cfg=ReconstructConfig(wall_thickness=None))
    top = sample(lid, 4000)
    top = top[top[:, 2] > 0.3 - 1e-6]
    d_lid = cKDTree(np.asarray(rec.parts[1].vertices)).query(top)[0]
    assert (d_lid < 0.01).mean() > 0.95  # the whole top of the lid, no holes
    local = (sample(opened, 4000) - [0.3, 0.0, 0.3]) @ hinge[:3, :3]  # in the closed lid's frame
    underside = local[(np.abs(local[:, 2] + 0.02) < 1e-6) & (local[:, 0] > 0.1)] @ hinge[:3, :3].T + [0.3, 0.0, 0.3]
    assert cKDTree(np.asarray(rec.parts[0].vertices)).query(underside)[0].min() > 0.03  # no static lid in mid-air
    v = np.asarray(rec.parts[1].vertices)
    on_top = v[:, 2] > 0.295
    assert np.median(rec.colours[1][on_top]) > 180


def test_a_near_view_outweighs_far_ones_by_the_sensors_noise():
    """Two far frames (about 1 m) that read 6 mm deep and one near view (0.5 m) that reads true:
    weighted by the noise at each depth, the top lies nearer the truth than with equal weights."""
    from dataclasses import replace

    obj = box((0.3, -0.2, 0.0), (0.6, 0.2, 0.3))
    near = look_at(np.array([0.8, -0.15, 0.6]), [0.45, 0.0, 0.25])
    capture = make_capture([obj, FLOOR], [obj, FLOOR], [([obj, FLOOR], near)])

    def deep(f):
        return replace(f, depth=np.where(f.depth > 0, f.depth + 0.006, 0.0).astype(np.float32))

    capture = replace(capture, pre=deep(capture.pre), post=deep(capture.post))
    points = object_points(capture)
    error = {}
    for weighted in (True, False):
        rec = reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT,
                          cfg=ReconstructConfig(wall_thickness=None, noise_weights=weighted, colour=False))
        v = np.asarray(rec.parts[0].vertices)
        top = (v[:, 2] > 0.28) & np.all((v[:, :2] > [0.33, -0.17]) & (v[:, :2] < [0.57, 0.17]), axis=1)
        error[weighted] = float(np.mean(np.abs(v[top, 2] - 0.3)))
    assert error[True] < 0.75 * error[False]


def test_the_splatting_stage_keeps_a_closed_coloured_surface_near_the_truth():
    lo, hi, obj, capture = _painted_box()
    points = object_points(capture)
    cfg = ReconstructConfig(wall_thickness=None, splat=True, splat_iterations=20, splat_surfels=3000)
    rec = reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT, cfg=cfg)
    mesh = rec.parts[0]
    assert mesh.is_watertight and mesh.volume > 0
    # Exact depth here: the TSDF alone gives 4.5 mm, the stage with these few steps 5.7 mm (it
    # loses on the benchmark too, docs/benchmarks.md); a broken render or fit leaves holes or slabs.
    assert chamfer_distance_mm(sample(mesh), sample(obj, seed=1)) < 7.0
    assert rec.colours[0].shape == (len(mesh.vertices), 3)
    assert "splat" in rec.timing_s and any(n.startswith("splatting:") for n in rec.notes)


def test_space_seen_empty_on_one_side_is_empty_on_the_other():
    """A table seen from a corner: the extent's front faces the camera's side (world -y), and
    under the top the rays reach the half nearer the camera's x. Mirrored across the extent's
    left-right mid-plane (world x = 0.45), the space seen empty there empties the other half."""
    legs = [box((x, y, 0.0), (x + 0.03, y + 0.03, 0.28)) for x in (0.3, 0.57) for y in (-0.2, 0.17)]
    top = box((0.3, -0.2, 0.28), (0.6, 0.2, 0.31))
    table = trimesh.util.concatenate(legs + [top])
    T = look_at(np.array([0.95, -0.75, 0.55]), [0.45, 0.0, 0.12])
    capture = make_capture(legs + [top, FLOOR], legs + [top, FLOOR], [], T=T)
    points = object_points(capture)
    error = {}
    for mirror in (True, False):
        rec = reconstruct(capture, points, np.zeros(len(points), np.int64), {}, CUT,
                          cfg=ReconstructConfig(mirror_free=mirror, colour=False))
        assert rec.parts[0].is_watertight
        error[mirror] = chamfer_distance_mm(sample(rec.parts[0]), sample(table, seed=1))
    assert error[True] < 0.6 * error[False]  # 7.4 against 15.3 mm when written


def test_the_post_frame_trims_a_part_that_bled_past_its_front():
    """Proposal points that took 2 cm of the carcass face round the drawer's front for the drawer:
    the post frame, labelled by the motion that explains each of its points, votes the carcass
    face back to the base."""
    carcass, front, capture, points, labels, joint = drawer_fixture()
    bled = np.where((points[:, 0] > 0.6 - 0.004) & (np.abs(points[:, 1]) < 0.2) & (points[:, 2] > 0.03)
                    & (points[:, 2] < 0.27), 1, 0)
    outside = {}
    for voters in (4000, 0):
        rec = reconstruct(capture, points, bled, {1: joint}, CUT,
                          cfg=ReconstructConfig(wall_thickness=None, post_voters=voters, colour=False))
        s = sample(rec.parts[1], n=20000)
        assert rec.parts[1].is_watertight
        outside[voters] = float(np.mean((np.abs(s[:, 1]) > 0.185) | (s[:, 2] > 0.255) | (s[:, 2] < 0.045)))
    assert outside[4000] < 0.75 * outside[0]  # 0.19 against 0.30 of the part's surface when written


def test_a_door_pushed_away_from_the_camera_is_no_wall_revealed_behind_it():
    """A door in a wall, pushed open away from the camera: in the post frame it stands behind
    where the pre frame saw it. Its free edge, labelled static as the pre cloud's sparse labels
    leave a part's edge, must not be taken for the inside the motion revealed: the base stays
    within the wall's thickness instead of filling the space the door swung into."""
    from siam.perceive.cloud import object_cloud

    wall = [box((0.0, -0.6, 0.0), (0.1, -0.25, 1.2)), box((0.0, 0.25, 0.0), (0.1, 0.6, 1.2)),
            box((0.0, -0.25, 0.9), (0.1, 0.25, 1.2))]
    door = box((0.0, -0.245, 0.005), (0.03, 0.245, 0.895))
    axis, origin, angle = np.array([0.0, 0.0, 1.0]), np.array([0.03, -0.245, 0.0]), np.radians(-35.0)
    pushed = door.copy().apply_transform(joint_transform(JointType.REVOLUTE, axis, origin, angle))
    T = look_at(np.array([-1.5, 0.1, 0.8]), [0.05, 0.0, 0.6])
    capture = make_capture([*wall, door, FLOOR], [*wall, pushed, FLOOR], [], grasp_point=(0.0, 0.2, 0.45), T=T)
    points = object_points(capture)
    on_door = (np.abs(points[:, 1]) < 0.245) & (points[:, 2] < 0.895) & (points[:, 0] < 0.035)
    labels = np.where(on_door & (points[:, 1] < 0.2), 1, 0)  # the free edge's last 4.5 cm read static
    joint = JointEstimate(JointType.REVOLUTE, axis, origin, angle, 0.0, SolverStatus.CONVERGED)
    post_points = object_cloud(capture.post).dense.points
    assert (post_points[:, 0] > 0.15).sum() > 100  # the pushed door stands well behind the wall in post
    rec = reconstruct(capture, points, labels, {1: joint}, CUT, ReconstructConfig(), post_points=post_points)
    assert rec.parts[0].bounds[1, 0] < 0.13  # the wall's back is at x = 0.1 (the swept space filled: 0.28)


def test_a_look_from_the_side_gives_an_object_seen_from_the_front_its_depth():
    """A 0.7 m deep cabinet the pre frame sees only the front of (a refrigerator's door): without
    the robot's look from the side its model is a slab; with it, its depth is the truth's, and a
    box standing 1.6 m behind the front, inside the pre frame's silhouette, is not the object."""
    from dataclasses import replace

    obj = box((0.8, -0.3, 0.0), (1.5, 0.3, 1.2))
    far = box((2.3, -0.2, 0.0), (2.5, 0.2, 0.5))
    world = [obj, far, FLOOR]
    T = look_at(np.array([-0.6, 0.0, 0.8]), [0.8, 0.0, 0.6])
    capture = make_capture(world, world, [], T=T)
    side = look_at(np.array([1.15, -1.5, 1.8]), [1.15, 0.0, 0.55])  # from above: the top and a side
    capture = replace(capture, looks=[frame(world, side, t=-5.0)])
    points = object_points(capture)
    labels = np.zeros(len(points), np.int64)
    slab = reconstruct(capture, points, labels, {}, CUT, cfg=ReconstructConfig(looks=0, wall_thickness=None))
    whole = reconstruct(capture, points, labels, {}, CUT, cfg=ReconstructConfig(wall_thickness=None))
    assert slab.extent[0] < 0.1
    assert whole.extent[0] == pytest.approx(0.7, abs=0.03)
    assert whole.parts[0].bounds[1, 0] < 1.55  # the far box left out
    assert chamfer_distance_mm(sample(slab.parts[0]), sample(obj, seed=1)) > 100.0
    assert chamfer_distance_mm(sample(whole.parts[0]), sample(obj, seed=1)) < 1500 * whole.voxel  # 8.6 mm voxels
    assert abs(whole.parts[0].volume - obj.volume) / obj.volume < 0.05
