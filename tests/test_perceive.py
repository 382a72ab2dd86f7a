"""Object clouds, scene flow and the segmentation pieces, on synthetic and small simulated data."""

import numpy as np
import pytest
import torch

from siam.capture import read_capture, read_ground_truth
from siam.errors import InvalidInputError
from siam.evaluate import metrics as M
from siam.geometry import kabsch
from siam.perceive.cloud import CloudConfig, farthest_point_sample, object_cloud
from siam.perceive.flow import FlowConfig, estimate_flow
from siam.perceive.segment import (
    PointUNet,
    ProposalConfig,
    Segmenter,
    cluster_proposals,
    focal_loss,
    lovasz_softmax,
)
from siam.truth import true_flow
from siam.types import CameraIntrinsics, RGBDFrame, SceneFlow, SolverStatus


def _box_frame(z_floor_hit=True):
    """A camera 1 m above the floor looking straight down at a 0.3 m cube standing on it."""
    K = CameraIntrinsics(width=80, height=60, fx=60.0, fy=60.0, cx=39.5, cy=29.5)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking down -z
    T[:3, 3] = [0.0, 0.0, 1.0]
    v, u = np.mgrid[0:60, 0:80]
    x = (u - K.cx) / K.fx
    y = (v - K.cy) / K.fy
    depth = np.full((60, 80), 1.0, np.float32)  # the floor
    on_box = (np.abs(x * 0.7) < 0.15) & (np.abs(y * 0.7) < 0.15)
    depth[on_box] = 0.7  # the cube top at z = 0.3
    return RGBDFrame(rgb=np.zeros((60, 80, 3), np.uint8), depth=depth, T_world_cam=T, K=K, t=0.0), on_box


def test_fps_prefix_is_fps():
    pts = np.random.default_rng(0).normal(size=(500, 3))
    a = farthest_point_sample(pts, 64)
    assert np.array_equal(a[:16], farthest_point_sample(pts, 16))
    assert len(set(a.tolist())) == 64


def test_object_cloud_removes_floor():
    frame, on_box = _box_frame()
    oc = object_cloud(frame, CloudConfig(n_points=100, min_points=20, voxel=0.001))
    assert len(oc.sampled.points) == 100
    assert np.allclose(oc.sampled.points[:, 2], 0.3, atol=1e-6)
    assert len(oc.dense.points) == on_box.sum()


def test_too_few_points_is_named():
    frame, _ = _box_frame()
    with pytest.raises(InvalidInputError, match="only .* object points"):
        object_cloud(frame, CloudConfig(min_points=10_000), what="capture/pre")


def test_flow_on_small_capture(small_capture):
    cap = read_capture(small_capture.capture_dir, with_labels=True)
    gt = read_ground_truth(small_capture.capture_dir, load_meshes=False)
    pre, post = object_cloud(cap.pre), object_cloud(cap.post)
    est = estimate_flow(pre, post, cap.pre, cap.post, cap.trajectory)
    assert est.status is SolverStatus.CONVERGED
    truth = true_flow(pre.sampled.points, pre.sampled.labels, gt)
    moving = np.linalg.norm(truth, axis=1) > 0
    fm = M.flow_metrics(est.flow.flow, truth, moving)
    assert fm["epe3d_m"] < 0.02
    assert M.flow_metrics(est.flow.flow, truth)["epe3d_m"] < 0.01


def test_no_motion_fails_softly(small_capture):
    cap = read_capture(small_capture.capture_dir)
    pre = object_cloud(cap.pre)
    est = estimate_flow(pre, pre, cap.pre, cap.pre, cap.trajectory, FlowConfig())
    assert est.status is SolverStatus.FAILED
    assert not est.moving.any() and np.all(est.flow.flow == 0)


def test_kabsch_recovers_transform():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(40, 3))
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Q, [0.1, -0.2, 0.3]
    assert np.allclose(kabsch(src, src @ Q.T + T[:3, 3]), T, atol=1e-9)


def test_clustering_splits_by_space_and_flow():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 0.1, (100, 3))
    b = a + [0.5, 0, 0]
    pts = np.vstack([a, b])
    flow = np.zeros_like(pts)
    flow[:100] = [0.05, 0, 0]
    flow[100:150] = [0.05, 0, 0]
    flow[150:] = [0, 0.05, 0]  # half of blob b turns 90 degrees: split by the flow filter
    sem = np.ones(200, int)
    groups = cluster_proposals(pts, flow, sem, np.zeros_like(pts), ProposalConfig(ball_radius=0.05))
    sizes = sorted(int(m.sum()) for m, _ in groups)
    assert sizes == [50, 50, 100]
    assert all(c == 1 for _, c in groups)


def test_losses_vanish_on_perfect_logits():
    target = torch.tensor([[0, 1, 2, 1]])
    logits = torch.nn.functional.one_hot(target, 3).float() * 50
    assert focal_loss(logits, target) < 1e-6
    assert lovasz_softmax(logits, target) < 1e-6


def test_network_shapes_and_unfitted_error():
    net = PointUNet()
    xyz = torch.randn(2, 2048, 3) * 0.2
    feats, logits, offsets = net(xyz, torch.zeros_like(xyz))
    assert logits.shape == (2, 2048, 3) and offsets.shape == (2, 2048, 3)
    scores = net.score_proposals(feats[0], torch.zeros(3, 2048, dtype=torch.bool).index_fill_(1, torch.arange(10), True))
    assert scores.shape == (3,) and bool(((scores > 0) & (scores < 1)).all())
    with pytest.raises(RuntimeError, match="fit"):
        Segmenter().predict(SceneFlow(points=np.zeros((5, 3)), flow=np.zeros((5, 3))))


def test_split_by_motion_separates_a_mixed_proposal():
    from siam.perceive.segment import split_by_motion
    from siam.types import JointType, PartProposals

    masks = np.zeros((2, 100), bool)
    masks[0, :60] = True  # 30 moving + 30 still: two fronts grouped as one
    masks[1, 60:] = True  # a door with 3 still points along its hinge: kept whole
    moving = np.zeros(100, bool)
    moving[:30] = True
    moving[63:] = True
    props = PartProposals(masks, [JointType.REVOLUTE, JointType.REVOLUTE], np.array([0.9, 0.8]))
    out = split_by_motion(props, moving, min_points=20)
    sizes = sorted(int(m.sum()) for m in out.masks)
    assert sizes == [30, 30, 40]
    assert not any((m & moving).any() and (m & ~moving).sum() >= 20 for m in out.masks)


def test_split_by_motion_separates_two_doors_that_turned_apart():
    """Two doors grouped as one proposal, each moved by a motion of its own (labels 1 and 2),
    with a few still points along one hinge: two parts, the still points with the larger."""
    from siam.perceive.segment import split_by_motion
    from siam.types import JointType, PartProposals

    masks = np.ones((1, 100), bool)
    motion = np.zeros(100, np.int64)
    motion[:55], motion[55:97] = 1, 2
    out = split_by_motion(PartProposals(masks, [JointType.REVOLUTE], np.array([0.9])), motion, min_points=20)
    assert sorted(int(m.sum()) for m in out.masks) == [42, 58]
    assert all(len(np.unique(motion[m][motion[m] > 0])) == 1 for m in out.masks)


def test_moved_points_no_proposal_holds_become_proposals_of_their_own():
    """Two fronts side by side, the right one pulled: the network's only proposal is the left
    front; the right front's moved points become one proposal, the left's few moved points none."""
    from siam.perceive.segment import motion_groups
    from siam.types import JointType, PartProposals

    y, z = np.meshgrid(np.linspace(-0.4, 0.4, 40), np.linspace(0.0, 0.2, 10))
    points = np.c_[np.zeros(y.size), y.ravel(), z.ravel()]
    left, right = points[:, 1] < -0.01, points[:, 1] > 0.01
    moving = right.copy()
    moving[np.nonzero(left)[0][:5]] = True  # a few left points that flow noise called moving
    semantic = np.where(right, 2, 0)
    semantic[np.nonzero(right)[0][:10]] = 1  # the network unsure of the type on some points
    props = PartProposals(left[None], [JointType.PRISMATIC], np.array([0.4]))
    cfg = ProposalConfig(min_proposal_points=20)
    (mask, jtype), = motion_groups(props, points, moving, semantic, cfg)
    assert (mask == right).all() and jtype is JointType.PRISMATIC
    held = PartProposals(np.stack([left, right]), [JointType.PRISMATIC] * 2, np.array([0.4, 0.3]))
    assert motion_groups(held, points, moving, semantic, cfg) == []  # the network found it: nothing added


def test_a_part_moving_straight_at_the_camera_is_seen_moving():
    """A drawer front pulled straight towards a camera on its axis leaves nothing the post camera
    sees past (only points arrive): one-sided evidence still gives the motion."""
    from siam.perceive.cloud import CloudConfig, object_cloud
    from test_reconstruct import box, frame, look_at

    floor = box((-2, -2, -0.02), (2, 2, 0.0))
    carcass = [box((0.3, -0.2, 0.0), (0.6, 0.2, 0.05)), box((0.3, -0.2, 0.35), (0.6, 0.2, 0.4)),
               box((0.3, -0.2, 0.05), (0.6, -0.18, 0.35)), box((0.3, 0.18, 0.05), (0.6, 0.2, 0.35))]
    drawer = box((0.55, -0.18, 0.05), (0.6, 0.18, 0.35))  # a front filling the opening
    T = look_at(np.array([1.25, 0.0, 0.2]), [0.45, 0.0, 0.2])  # on the drawer's axis
    pre_frame = frame([floor, *carcass, drawer], T)
    pulled = drawer.copy().apply_translation((0.06, 0, 0))
    post_frame = frame([floor, *carcass, pulled], T, t=1.0)
    cfg = CloudConfig(floor_margin=0.01)
    pre, post = object_cloud(pre_frame, cfg), object_cloud(post_frame, cfg)
    est = estimate_flow(pre, post, pre_frame, post_frame, None, FlowConfig())
    assert est.status is not SolverStatus.FAILED and est.n_changed < FlowConfig().min_changed_points
    np.testing.assert_allclose(est.T_motion[:3, 3], [0.06, 0, 0], atol=0.006)
    x, y, z = pre.sampled.points.T
    on_front = (x > 0.595) & (np.abs(y) < 0.175) & (z > 0.055) & (z < 0.345)
    assert est.moving[on_front].mean() > 0.9
    # Off the front, only the rim bordering it may look moved: the pulled front, nearer the
    # camera, covers it in the post view but for a one-pixel sliver of the 2 cm side walls,
    # which the flying-pixel filter drops (a pixel no neighbour agrees with).
    near_front = (np.abs(y) < 0.2 + 0.002) & (z > 0.05 - 0.015) & (z < 0.35 + 0.015)
    assert not (est.moving & ~on_front & ~near_front).any()


def test_a_small_object_keeps_enough_points_at_a_finer_voxel():
    """A 4 cm knob on a wall keeps fewer than min_points at the 4 mm voxel: a finer one is used."""
    from siam.perceive.cloud import CloudConfig, object_cloud, voxel_downsample
    from test_reconstruct import box, frame, look_at

    knob = box((0.5, -0.02, 0.28), (0.54, 0.02, 0.32))
    T = look_at(np.array([0.95, 0.0, 0.45]), [0.52, 0.0, 0.3])
    f = frame([knob], T)
    cfg = CloudConfig(n_points=64)
    cloud = object_cloud(f, cfg)
    world = cloud.dense.points
    assert len(world) >= cfg.min_points
    assert len(voxel_downsample(world, cfg.voxel)) < cfg.min_points  # the default voxel would not do


def _turn_axis(T: np.ndarray) -> np.ndarray:
    w = np.array([T[2, 1] - T[1, 2], T[0, 2] - T[2, 0], T[1, 0] - T[0, 1]])
    return w / np.linalg.norm(w)


def test_the_turn_read_from_a_held_point_that_strayed_off_its_arc_is_the_middle_of_those_that_explain_it():
    """A door's handle, held while it turned 28 degrees on a 0.25 m radius, strayed 1.5 mm along
    the hinge midway (the hand is not rigid; the arc bows 7 mm from its chord): the plane fitted
    to the path tilts more than 10 degrees, so the rotation read from it alone does too. The axes
    square to the chord, each with its circle, are scored, and the middle of those that explain
    the change alike (here a score flat within 3 degrees of the hinge, falling off beyond) is the
    guess."""
    from siam.geometry import joint_transform, screw_path
    from siam.perceive.flow import _circle_rotation
    from siam.types import JointType

    axis = np.array([0.0, 0.0, -1.0])
    hinge = joint_transform(JointType.REVOLUTE, axis, np.array([0.42, -0.3, 0.0]), np.radians(28.0))
    path = screw_path(hinge, np.array([0.43, -0.05, 0.25]), 60)
    path[:, 2] += 0.0015 * np.sin(np.linspace(0.0, np.pi, len(path)))

    def off(T: np.ndarray) -> float:
        return float(np.degrees(np.arccos(min(1.0, abs(_turn_axis(T) @ axis)))))

    def score(T: np.ndarray) -> float:  # explained alike within 3 degrees of the hinge
        return 0.98 if off(T) < 3.0 else 0.98 - 0.02 * off(T)

    assert off(_circle_rotation(path)) > 10.0
    T = _circle_rotation(path, score)
    assert off(T) < 0.6
    assert np.linalg.norm(T[:3, :3] @ path[0] + T[:3, 3] - path[-1]) < 0.005


def test_a_door_front_turned_away_from_the_camera_is_not_explained_by_its_inner_face():
    """Seen from the side, a 3 cm thick door turns 40 degrees so that its front faces away from
    the camera, which then sees its inner face. A fit laying the front onto the inner face (the
    turn, then 3 cm back along the front's normal) lands both sides of the change on seen
    surfaces, and scored them better than the true turn, which hides the front. A surface turned
    to face away from the camera is hidden, not explained: the true turn scores at least as well."""
    from scipy.spatial import cKDTree

    from siam.geometry import joint_transform
    from siam.perceive.flow import EXPLAINED, _evidence, _MotionScore
    from siam.types import JointType
    from test_reconstruct import box, frame, look_at

    floor = box((-2, -2, -0.02), (2, 2, 0.0))
    carcass = box((0.0, -0.3, 0.0), (0.4, 0.3, 0.62))
    door = box((0.40, -0.3, 0.02), (0.43, 0.3, 0.6))
    turn = joint_transform(JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]), np.array([0.43, -0.3, 0.0]), np.radians(-40.0))
    T = look_at(np.array([1.0, 1.2, 0.6]), [0.43, 0.0, 0.3])
    pre, post = frame([floor, carcass, door], T), frame([floor, carcass, door.copy().apply_transform(turn)], T, t=1.0)
    cfg = CloudConfig(floor_margin=0.01)
    pre_pts, post_pts = object_cloud(pre, cfg).dense.points, object_cloud(post, cfg).dense.points
    left = pre_pts[(pre_pts[:, 0] > 0.425) & (pre_pts[:, 2] > 0.05)]  # the front, before
    inner = turn[:3, :3] @ np.array([-1.0, 0.0, 0.0])
    arrived = post_pts[np.abs((post_pts - turn[:3, 3] - turn[:3, :3] @ [0.4, 0.0, 0.0]) @ inner) < 0.005]
    assert len(left) > 200 and len(arrived) > 200
    laid_on = turn.copy()
    laid_on[:3, 3] += 0.03 * inner  # the front laid onto the inner face
    trees = cKDTree(pre_pts), cKDTree(post_pts)
    score = _MotionScore(left, arrived, pre, post, *trees, None, FlowConfig())
    explained = [np.mean(_evidence(left @ M[:3, :3].T + M[:3, 3], post, trees[1], FlowConfig()) == EXPLAINED)
                 for M in (turn, laid_on)]
    assert explained[1] > explained[0] + 0.3  # by position alone, the wrong fit explains more
    assert score(turn) >= score(laid_on)


def test_a_held_point_that_swept_an_arc_rules_out_a_slide_to_the_same_end():
    """A lid lifted along its own arc ends where a straight shift would also put the grasped
    point; the recorded path between tells them apart, and a straight path does not."""
    from siam.geometry import joint_transform, screw_path
    from siam.perceive.flow import path_deviation
    from siam.types import JointType

    hinge = joint_transform(JointType.REVOLUTE, np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.3]), 0.6)
    grasp = np.array([0.2, -0.5, 0.3])
    arc = screw_path(hinge, grasp, 40)
    slide = np.eye(4)
    slide[:3, 3] = arc[-1] - arc[0]
    assert path_deviation(arc, hinge) < 1e-3
    sagitta = 0.5 * (1 - np.cos(0.3))  # the arc's height over its chord, radius 0.5 m
    assert path_deviation(arc, slide) > 0.5 * sagitta
    straight = screw_path(slide, grasp, 40)
    assert path_deviation(straight, slide) < 1e-3
    assert path_deviation(straight, hinge) > 0.5 * sagitta


def _double_door(left_deg: float, right_deg: float):
    """Pre and post frames of a cabinet with two doors, and the left handle's path (world)."""
    from siam.geometry import joint_transform, screw_path
    from siam.types import EETrajectory, JointType
    from test_reconstruct import box, frame, look_at

    floor = box((-2, -2, -0.02), (2, 2, 0.0))
    carcass = [box((0.0, -0.3, 0.0), (0.02, 0.3, 0.5)), box((0.0, -0.3, 0.0), (0.4, -0.28, 0.5)),
               box((0.0, 0.28, 0.0), (0.4, 0.3, 0.5)), box((0.0, -0.3, 0.0), (0.4, 0.3, 0.02)),
               box((0.0, -0.3, 0.48), (0.4, 0.3, 0.5))]
    doors = [box((0.4, -0.3, 0.02), (0.42, -0.002, 0.48)), box((0.4, 0.002, 0.02), (0.42, 0.3, 0.48))]
    hinges = [joint_transform(JointType.REVOLUTE, np.array([0.0, 0.0, -1.0]), np.array([0.42, -0.3, 0.0]), np.radians(left_deg)),
              joint_transform(JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]), np.array([0.42, 0.3, 0.0]), np.radians(right_deg))]
    T = look_at(np.array([1.5, -0.1, 1.0]), [0.3, 0.0, 0.25])
    pre = frame([floor, *carcass, *doors], T)
    post = frame([floor, *carcass, *(d.copy().apply_transform(H) for d, H in zip(doors, hinges))], T, t=1.0)
    path = screw_path(hinges[0], np.array([0.43, -0.05, 0.25]), 40)
    n = len(path)
    trajectory = EETrajectory(t=np.linspace(0, 1, n), positions=path, quaternions=np.tile([1.0, 0, 0, 0], (n, 1)),
                              gripper=np.ones(n), force=np.zeros(n))
    cfg = CloudConfig(floor_margin=0.01)
    return object_cloud(pre, cfg), object_cloud(post, cfg), pre, post, trajectory, hinges


def test_a_second_door_that_opened_with_the_first_gets_its_own_motion():
    """The right door of a double door turns with the left one, which the gripper pulled (one
    handle opens both). The change the pulled door's motion leaves unexplained is registered on
    its own: a turn of the same size the other way, which the right door's points follow."""
    pre, post, pre_frame, post_frame, trajectory, hinges = _double_door(-35.0, 35.0)
    est = estimate_flow(pre, post, pre_frame, post_frame, trajectory, FlowConfig())
    assert est.coupled is not None
    R = est.coupled[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(35.0, abs=2.0) and R[1, 0] - R[0, 1] > 0  # about +z
    x, y, _ = pre.sampled.points.T
    right = (x > 0.405) & (y > 0.02)
    carried = pre.sampled.points[right] + est.flow.flow[right]
    expected = pre.sampled.points[right] @ hinges[1][:3, :3].T + hinges[1][:3, 3]
    assert np.median(np.linalg.norm(carried - expected, axis=1)) < 0.01
    assert not est.moving[x < 0.39].any()  # the carcass stays


@pytest.mark.parametrize("deg, z2", [(27.0, 0.0035), (20.0, 0.002)])
def test_a_second_door_is_found_though_nothing_changed_beside_its_hinge_or_at_the_seam(deg, z2):
    """Two doors turned alike by a smaller angle, the second under a noisier sensor's tolerance
    (``static_threshold_z2`` as ``siam model`` widens it): no change shows within 3-4 cm of the
    second door's hinge, so the hinge lies that far from the door's changed points, and at the
    doors' seam the first door's motion takes a strip of the second's points, which the second
    door's turn lands on surface. Neither is the first door's own motion found again."""
    pre, post, pre_frame, post_frame, trajectory, _ = _double_door(deg, deg)  # both swing out
    cfg = FlowConfig(static_threshold_z2=z2, tie_spacings=3.0 if z2 > 0.002 else FlowConfig().tie_spacings)
    est = estimate_flow(pre, post, pre_frame, post_frame, trajectory, cfg)
    assert est.coupled is not None
    R = est.coupled[:3, :3]
    angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(deg, abs=2.0) and R[1, 0] - R[0, 1] > 0  # about +z


def test_a_door_held_beside_its_hinge_turns_about_it():
    """The gripper took the door 2 cm from its hinge: turned 32 degrees, the held point travels a
    1 cm arc, which bows under a millimetre and reads as a straight path, and its slide explains
    nothing (under a noisier sensor's tolerance, as ``siam model`` widens it). A fit to the
    surfaces gets the turn right and its hinge wrong; set to carry the held point where it went,
    it is the door's."""
    from siam.geometry import rotation_axis, screw_path
    from siam.types import EETrajectory

    pre, post, pre_frame, post_frame, _, hinges = _double_door(32.0, 0.0)
    path = screw_path(hinges[0], np.array([0.43, -0.28, 0.25]), 60)
    n = len(path)
    trajectory = EETrajectory(t=np.linspace(0, 1, n), positions=path, quaternions=np.tile([1.0, 0, 0, 0], (n, 1)),
                              gripper=np.ones(n), force=np.zeros(n))
    est = estimate_flow(pre, post, pre_frame, post_frame, trajectory, FlowConfig(static_threshold_z2=0.0028,
                                                                                 tie_spacings=3.0))
    axis = rotation_axis(est.T_motion[:3, :3])
    assert abs(axis[2]) > np.cos(np.radians(5.0))
    corner = np.array([0.42, 0.0, 0.25])  # the door's free edge, 30 cm from the hinge
    carried = est.T_motion[:3, :3] @ corner + est.T_motion[:3, 3]
    assert np.linalg.norm(carried - (hinges[0][:3, :3] @ corner + hinges[0][:3, 3])) < 0.02


def test_noise_round_a_static_base_the_gripper_held_is_not_set_to_carry_the_held_point():
    """Nothing moved: the gripper held the cabinet's side, its held point drifted 2 mm, and 600
    pixels of the post frame read 2-4 cm off. No motion explains that change; a fit to it set to
    carry the held point explains a third of it, too little to be taken for the part's motion."""
    from dataclasses import replace

    from siam.types import EETrajectory
    from test_reconstruct import box, frame, look_at

    floor, cabinet = box((-2, -2, -0.02), (2, 2, 0.0)), box((0.0, -0.3, 0.0), (0.42, 0.3, 0.5))
    T = look_at(np.array([1.5, -0.1, 1.0]), [0.3, 0.0, 0.25])
    pre, post = frame([floor, cabinet], T), frame([floor, cabinet], T, t=1.0)
    rng = np.random.default_rng(2)
    depth = post.depth.copy()
    ys, xs = np.nonzero(depth > 0)
    pick = rng.choice(len(ys), 600, replace=False)
    depth[ys[pick], xs[pick]] += rng.choice([-1, 1], 600) * rng.uniform(0.02, 0.04, 600)
    post = replace(post, depth=depth.astype(post.depth.dtype))
    path = np.array([0.43, -0.1, 0.3]) + np.linspace(0, 1, 40)[:, None] * np.array([0.002, 0.001, 0.0])
    trajectory = EETrajectory(t=np.linspace(0, 1, 40), positions=path, quaternions=np.tile([1.0, 0, 0, 0], (40, 1)),
                              gripper=np.ones(40), force=np.zeros(40))
    cfg = CloudConfig(floor_margin=0.01)
    est = estimate_flow(object_cloud(pre, cfg), object_cloud(post, cfg), pre, post, trajectory, FlowConfig())
    assert "held point" not in est.hypothesis and est.support < 0.5


def test_one_door_pulled_alone_has_no_second_motion():
    pre, post, pre_frame, post_frame, trajectory, _ = _double_door(-35.0, 0.0)
    est = estimate_flow(pre, post, pre_frame, post_frame, trajectory, FlowConfig())
    assert est.coupled is None
    x, y, _ = pre.sampled.points.T
    assert not est.moving[(x > 0.405) & (y > 0.02)].any()


def test_the_one_joint_motion_nearest_a_screw_and_a_slide():
    """A turn with a slide along its axis loses the slide; a pure slide stays a slide, also with
    no turn threshold at all (no axis to read from an identity rotation)."""
    from siam.geometry import joint_transform, one_joint_motion
    from siam.types import JointType

    turn = joint_transform(JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]), np.array([0.4, 0.3, 0.0]), 0.6)
    screw = turn.copy()
    screw[2, 3] += 0.05
    np.testing.assert_allclose(one_joint_motion(screw, 4.0), turn, atol=1e-9)
    slide = np.eye(4)
    slide[:3, 3] = [0.1, 0.0, 0.02]
    for threshold in (4.0, 0.0):
        np.testing.assert_allclose(one_joint_motion(slide, threshold), slide, atol=1e-12)


def _pulled_out(static, part, distance, T, grip):
    """Clouds and frames (from camera ``T``) of ``part`` pulled ``distance`` (m) along +x out of
    ``static``, and the straight path of the gripper holding it at ``grip``."""
    from siam.types import EETrajectory
    from test_reconstruct import frame

    pre_frame = frame([*static, *part], T)
    post_frame = frame([*static, *(m.copy().apply_translation((distance, 0, 0)) for m in part)], T, t=1.0)
    path = np.asarray(grip, float) + np.linspace(0, 1, 30)[:, None] * np.array([distance, 0.0, 0.0])
    trajectory = EETrajectory(t=np.linspace(0, 1, 30), positions=path, quaternions=np.tile([1.0, 0, 0, 0], (30, 1)),
                              gripper=np.ones(30), force=np.zeros(30))
    cfg = CloudConfig(floor_margin=0.01)
    return object_cloud(pre_frame, cfg), object_cloud(post_frame, cfg), pre_frame, post_frame, trajectory


def test_a_pulled_drawer_beside_a_revealed_inside_has_no_second_motion():
    """A drawer pulled out of a cabinet reveals the inside behind it and leaves change the slide
    does not explain; the search for a second moving part (no turn to mirror) finds none."""
    from test_reconstruct import box, look_at

    floor = box((-2, -2, -0.02), (2, 2, 0.0))
    carcass = [box((0.0, -0.3, 0.0), (0.02, 0.3, 0.5)), box((0.0, -0.3, 0.0), (0.4, -0.28, 0.5)),
               box((0.0, 0.28, 0.0), (0.4, 0.3, 0.5)), box((0.0, -0.3, 0.0), (0.4, 0.3, 0.02)),
               box((0.0, -0.3, 0.48), (0.4, 0.3, 0.5)), box((0.02, -0.28, 0.25), (0.4, 0.28, 0.27))]
    drawer = [box((0.38, -0.28, 0.27), (0.42, 0.28, 0.48)), box((0.05, -0.27, 0.27), (0.38, 0.27, 0.29))]
    T = look_at(np.array([1.4, -0.3, 1.0]), [0.3, 0.0, 0.3])
    pre, post, pre_frame, post_frame, trajectory = _pulled_out([floor, *carcass], drawer, 0.15, T, (0.43, 0.0, 0.4))
    est = estimate_flow(pre, post, pre_frame, post_frame, trajectory, FlowConfig())
    np.testing.assert_allclose(est.T_motion[:3, 3], [0.15, 0, 0], atol=0.01)
    assert est.coupled is None


def test_a_tray_sliding_in_its_own_plane_moves_as_a_whole():
    """A tray drawer in an open-topped shelf, seen from above, pulled 5 cm: its bottom slides in
    its own plane, so only its rim shows the motion (the front, the strip of floor 6 mm below it
    that the pull uncovered), but the whole bottom moved; the shelf's floor and walls did not."""
    from test_reconstruct import box, look_at

    floor = box((-2, -2, -0.02), (2, 2, 0.0))
    shelf = [box((0.0, -0.3, 0.0), (0.4, 0.3, 0.02)), box((0.0, -0.3, 0.02), (0.4, -0.28, 0.3)),
             box((0.0, 0.28, 0.02), (0.4, 0.3, 0.3)), box((0.0, -0.3, 0.02), (0.02, 0.3, 0.3))]
    tray = [box((0.03, -0.27, 0.026), (0.38, 0.27, 0.032)), box((0.38, -0.27, 0.02), (0.4, 0.27, 0.08))]
    T = look_at(np.array([1.1, 0.0, 1.1]), [0.2, 0.0, 0.05])
    pre, post, pre_frame, post_frame, trajectory = _pulled_out([floor, *shelf], tray, 0.05, T, (0.4, 0.0, 0.06))
    est = estimate_flow(pre, post, pre_frame, post_frame, trajectory, FlowConfig())
    np.testing.assert_allclose(est.T_motion[:3, 3], [0.05, 0, 0], atol=0.006)
    x, y, z = pre.sampled.points.T
    bottom = (x > 0.1) & (x < 0.33) & (np.abs(y) < 0.24) & (np.abs(z - 0.032) < 0.003)
    assert bottom.sum() > 100 and est.moving[bottom].mean() > 0.95
    shelf_pts = (np.abs(y) > 0.28) | (x < 0.02)
    assert est.moving[shelf_pts].mean() < 0.02
    old = estimate_flow(pre, post, pre_frame, post_frame, trajectory, FlowConfig(tie_component_share=1.0))
    assert old.moving[bottom].mean() < 0.5  # point by point, the inside of the bottom stays


def test_a_piece_that_barely_moved_is_no_sliding_surface():
    """Points both hypotheses explain because the motion hardly moves them (the strip along a lid's
    hinge) are settled point by point, however their rim voted; a piece the motion carries 5 cm
    along itself moves as a whole."""
    from scipy.spatial import cKDTree

    from siam.perceive.flow import _settle_ties

    g = np.linspace(0.0, 0.3, 31)
    plane = np.array([(x, y, 0.0) for x in g for y in g])  # 1 cm grid, 961 points
    rim = np.array([(x, -0.01, 0.0) for x in g] + [(x, 0.31, 0.0) for x in g])  # decided, all moved
    P = np.vstack([plane, rim])
    both = np.arange(len(plane))
    sure_tree = cKDTree(rim)
    sure_moving = np.ones(len(rim), bool)
    inside = (plane[:, 1] > 0.05) & (plane[:, 1] < 0.25)
    slid = _settle_ties(P, both, np.full(len(plane), 0.05), sure_moving, sure_tree, FlowConfig())
    assert slid.all()
    barely = _settle_ties(P, both, np.full(len(plane), 0.002), sure_moving, sure_tree, FlowConfig())
    assert not barely[inside].any() and barely[~inside].any()  # the local vote near the rim only


def _full_size_door(deg: float, seed: int = 0):
    """Noisy pre and post frames (the structured sensor, sigma 0.5 mm + 1.5 mm x depth^2) of a
    2 m door in a wall, 2.3 m from the camera, swung ``deg`` towards it, and the handle's path."""
    from dataclasses import replace

    from siam.geometry import joint_transform, screw_path
    from siam.sim.render import DepthNoiseConfig, apply_depth_noise
    from siam.types import EETrajectory, JointType
    from test_reconstruct import box, frame, look_at

    floor = box((-3, -3, -0.02), (3, 3, 0.0))
    wall = [box((-0.1, -1.0, 0.0), (0.0, -0.45, 2.3)), box((-0.1, 0.45, 0.0), (0.0, 1.0, 2.3)),
            box((-0.1, -0.45, 2.05), (0.0, 0.45, 2.3))]
    door = box((-0.04, -0.448, 0.01), (0.0, 0.448, 2.04))
    hinge = joint_transform(JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]), np.array([0.0, -0.45, 0.0]), np.radians(deg))
    T = look_at(np.array([2.3, 0.3, 1.4]), [0.0, 0.0, 1.0])
    rng, noise = np.random.default_rng(seed), DepthNoiseConfig(n_holes_max=0, edge_dropout=0.0)
    frames = frame([floor, *wall, door], T), frame([floor, *wall, door.copy().apply_transform(hinge)], T, t=1.0)
    pre, post = (replace(f, depth=apply_depth_noise(f.depth, rng, noise)) for f in frames)
    path = screw_path(hinge, np.array([0.02, 0.35, 1.0]), 40)
    n = len(path)
    trajectory = EETrajectory(t=np.linspace(0, 1, n), positions=path, quaternions=np.tile([1.0, 0, 0, 0], (n, 1)),
                              gripper=np.ones(n), force=np.zeros(n))
    return pre, post, trajectory


def test_a_far_wall_that_stood_still_is_not_read_as_moved_within_the_sensor_noise():
    """At 2.3 m the structured sensor's sigma is 8 mm, as much as the flow's fixed evidence
    tolerance: a fifth of the wall round a swung door read as "seen past", so moved. The model
    widens the tolerance by one sigma of the noise it measures between the pre and post frames,
    at any noise level, and the wall stands still."""
    from types import SimpleNamespace

    from siam.camera import depth_noise_level
    from siam.pipeline import ModelConfig, _noise_aware

    pre_frame, post_frame, trajectory = _full_size_door(20.0)
    cfg = CloudConfig(floor_margin=0.02)
    pre, post = object_cloud(pre_frame, cfg), object_cloud(post_frame, cfg)
    level = depth_noise_level(pre_frame, post_frame)
    assert level is not None and 0.0012 < level < 0.002  # under the level the other tolerances were set for
    model_cfg, check = _noise_aware(ModelConfig(capture="unused"), SimpleNamespace(pre=pre_frame, post=post_frame))
    assert model_cfg.flow.static_threshold_z2 == pytest.approx(level) and "8 mm + " in check.detail
    assert model_cfg.flow.tie_spacings == ModelConfig(capture="unused").flow.tie_spacings  # not above the reference
    x, y, z = pre.sampled.points.T
    door, wall = (x > -0.045) & (np.abs(y) < 0.43) & (z > 0.03) & (z < 2.02), (np.abs(y) > 0.47) | (z > 2.07)
    est = estimate_flow(pre, post, pre_frame, post_frame, trajectory, model_cfg.flow)
    assert est.moving[door].mean() > 0.9 and est.moving[wall].mean() < 0.05
    fixed = estimate_flow(pre, post, pre_frame, post_frame, trajectory, FlowConfig())
    assert fixed.moving[wall].mean() > 0.1


def test_fragments_of_one_still_front_are_joined_and_abutting_fronts_are_not():
    """A refrigerator's other door (0.7 x 1.7 m, nothing moved it) came out as two fragments
    with unclaimed door points between them: one proposal, the door. Two drawer fronts that
    abut (the network told them apart) stay two, and a proposal alone never runs on over a
    flush neighbour that no proposal holds."""
    from siam.perceive.segment import join_front_fragments
    from siam.types import JointType, PartProposals

    rng = np.random.default_rng(0)
    y, z = np.meshgrid(np.arange(0.0, 1.4, 0.03), np.arange(0.0, 1.7, 0.03))
    front = np.c_[rng.normal(0.0, 0.004, y.size), y.ravel(), z.ravel()]  # two doors side by side, noisy
    side = np.c_[rng.uniform(-0.6, 0.0, 400), np.full(400, -0.02), rng.uniform(0.0, 1.7, 400)]  # the carcass side
    points = np.vstack([front, side])
    left = (points[:, 0] > -0.02) & (points[:, 1] < 0.69)
    top, bottom = left & (points[:, 2] > 1.15), left & (points[:, 2] < 0.55)
    right = (points[:, 0] > -0.02) & (points[:, 1] > 0.71)  # the moved door
    moving = right.astype(np.int64)
    proposals = PartProposals(np.stack([top, bottom, right]), [JointType.REVOLUTE] * 3, np.array([0.4, 0.3, 0.9]))
    joined = join_front_fragments(proposals, points, moving)
    assert len(joined.scores) == 2 and joined.scores[0] == pytest.approx(0.4)
    assert M.mask_iou(joined.masks[0], left) > 0.9 and not (joined.masks[0] & ~left).any()
    # Two fronts that abut, one each side of the line z = 0.85: no unclaimed point between them.
    upper, lower = left & (points[:, 2] >= 0.85), left & (points[:, 2] < 0.85)
    abutting = PartProposals(np.stack([upper, lower]), [JointType.PRISMATIC] * 2, np.array([0.5, 0.5]))
    assert len(join_front_fragments(abutting, points, np.zeros(len(points), np.int64)).scores) == 2
    alone = PartProposals(np.stack([top]), [JointType.REVOLUTE], np.array([0.4]))
    assert join_front_fragments(alone, points, np.zeros(len(points), np.int64)) is alone
