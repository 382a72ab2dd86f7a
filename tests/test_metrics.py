"""Metrics on analytic cases whose answers are worked out by hand."""

import numpy as np
import pytest

from siam.errors import ContractError
from siam.evaluate.metrics import (
    average_precision,
    axis_angle_error_deg,
    chamfer_distance_mm,
    chamfer_l2_unit_x1000,
    flow_metrics,
    joint_state_error,
    line_distance,
    mask_iou,
    surface_chamfer_mm,
)
from siam.types import JointType

REV, PRI = JointType.REVOLUTE, JointType.PRISMATIC
X, Y, Z = np.eye(3)
ORIGIN = np.zeros(3)


def mask(n: int, *ranges: tuple[int, int]) -> np.ndarray:
    """A bool mask of length ``n``, true on the half-open index ranges."""
    m = np.zeros(n, dtype=bool)
    for start, stop in ranges:
        m[start:stop] = True
    return m


# --- lines and axes ---------------------------------------------------------------------------


def test_parallel_lines_distance_is_the_offset():
    # Opposite, non-unit direction: still parallel.
    assert line_distance(ORIGIN, X, np.array([5.0, 2.0, 0.0]), -2.0 * X) == pytest.approx(2.0, abs=1e-12)


def test_intersecting_lines_have_zero_distance():
    assert line_distance(ORIGIN, X, np.array([3.0, 0.0, 0.0]), Y) == pytest.approx(0.0, abs=1e-12)


def test_skew_lines_distance():
    # The x-axis and a line along y at z = 1, wherever the points sit along the lines.
    assert line_distance(ORIGIN, X, np.array([0.0, 0.0, 1.0]), Y) == pytest.approx(1.0, abs=1e-12)
    assert line_distance(np.array([-4.0, 0, 0]), 3 * X, np.array([5.0, 7.0, 1.0]), Y) == pytest.approx(1.0, abs=1e-12)


def test_random_skew_lines_recover_the_known_distance():
    rng = np.random.default_rng(0)
    for _ in range(20):
        frame, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        e1, e2, normal = frame.T
        centre, gap, angle = rng.normal(size=3), rng.uniform(0.01, 2.0), rng.uniform(0.1, np.pi - 0.1)
        d2 = np.cos(angle) * e1 + np.sin(angle) * e2
        p1 = centre + rng.normal() * e1
        p2 = centre + gap * normal + rng.normal() * d2
        assert line_distance(p1, e1, p2, d2) == pytest.approx(gap, abs=1e-9)
        assert line_distance(p2, d2, p1, e1) == pytest.approx(gap, abs=1e-9)


def test_flipped_axis_has_zero_angle_error():
    assert axis_angle_error_deg(Z, -3.0 * Z) == 0.0


def test_axis_angle_error_values():
    assert axis_angle_error_deg(X, Y) == pytest.approx(90.0)
    assert axis_angle_error_deg(X, X + Y) == pytest.approx(45.0)
    assert axis_angle_error_deg(X, -X + Y) == pytest.approx(45.0)


def test_almost_parallel_axes_give_zero_not_nan():
    a = np.array([1.0, 1.0, 1.0])
    u = a / np.linalg.norm(a)
    assert u @ u > 1.0, "the case must exercise a cosine above 1 from rounding"
    assert axis_angle_error_deg(a, a) == 0.0
    assert axis_angle_error_deg(a, -a) == 0.0


def test_zero_axis_is_rejected():
    with pytest.raises(ContractError, match="non-zero"):
        axis_angle_error_deg(ORIGIN, X)


# --- joint state ------------------------------------------------------------------------------


def test_revolute_state_error_in_degrees_after_sign_alignment():
    # -0.3 rad about -z is +0.3 rad about z.
    assert joint_state_error(REV, -Z, -0.3, Z, 0.25) == pytest.approx(np.degrees(0.05))
    assert joint_state_error(REV, Z, 0.3, Z, 0.25) == pytest.approx(np.degrees(0.05))


def test_prismatic_state_error_in_metres_after_sign_alignment():
    assert joint_state_error(PRI, -2.0 * X, -0.12, X, 0.1) == pytest.approx(0.02)
    assert joint_state_error(PRI, X, -0.12, X, 0.1) == pytest.approx(0.22)


def test_joint_state_error_rejects_unknown_type():
    with pytest.raises(ContractError, match="JointType"):
        joint_state_error("hinge", Z, 0.1, Z, 0.1)


# --- masks and AP -----------------------------------------------------------------------------


def test_mask_iou():
    assert mask_iou(mask(10, (0, 4)), mask(10, (2, 6))) == pytest.approx(2 / 6)
    assert mask_iou(mask(10), mask(10)) == 0.0
    with pytest.raises(ContractError, match="one shape"):
        mask_iou(mask(10), mask(11))


def test_perfect_predictions_give_ap_one():
    gts = [[(mask(20, (0, 5)), REV), (mask(20, (5, 12)), PRI)], [(mask(8, (0, 3)), REV)]]
    preds = [[(m, c, 0.9) for m, c in objects] for objects in gts]
    result = average_precision(preds, gts)
    assert result == {"per_class": {REV: 1.0, PRI: 1.0}, "mean": 1.0}


def test_empty_predictions_give_ap_zero():
    gts = [[(mask(20, (0, 5)), REV)]]
    assert average_precision([[]], gts) == {"per_class": {REV: 0.0}, "mean": 0.0}


def test_class_without_ground_truth_is_nan_and_left_out_of_the_mean():
    gt = mask(20, (0, 5))
    result = average_precision([[(gt, REV, 0.9), (mask(20, (10, 15)), PRI, 0.8)]], [[(gt, REV)]])
    assert result["per_class"][REV] == 1.0
    assert np.isnan(result["per_class"][PRI])
    assert result["mean"] == 1.0


def test_requested_class_without_ground_truth_or_predictions_is_nan():
    result = average_precision([[]], [[]], classes=[REV, PRI])
    assert list(result["per_class"]) == [REV, PRI]
    assert all(np.isnan(ap) for ap in result["per_class"].values())
    assert np.isnan(result["mean"])


def test_false_positive_ranked_first_halves_ap():
    # Ranked FP then TP over one GT: recall [0, 1], precision [0, 1/2]. The envelope is 1/2 on
    # (0, 1], so AP = 1 * 1/2.
    gt = mask(20, (0, 10))
    preds = [[(mask(20, (10, 20)), REV, 0.9), (gt, REV, 0.8)]]
    assert average_precision(preds, [[(gt, REV)]])["per_class"][REV] == 0.5


def test_equal_scores_keep_input_order():
    gt = mask(20, (0, 10))
    fp, tp = (mask(20, (10, 20)), REV, 0.7), (gt, REV, 0.7)
    assert average_precision([[fp, tp]], [[(gt, REV)]])["mean"] == 0.5
    assert average_precision([[tp, fp]], [[(gt, REV)]])["mean"] == 1.0


def test_iou_threshold_is_inclusive_and_just_below_is_a_miss():
    gt = mask(200, (0, 100))
    below = average_precision([[(mask(200, (0, 49)), REV, 0.9)]], [[(gt, REV)]])  # IoU 0.49
    at = average_precision([[(mask(200, (0, 50)), REV, 0.9)]], [[(gt, REV)]])  # IoU 0.50
    assert below["mean"] == 0.0
    assert at["mean"] == 1.0


def test_duplicate_prediction_of_one_ground_truth_is_a_false_positive():
    # Ranked TP(A), duplicate of A, TP(B) over two GTs: recall [1/2, 1/2, 1], precision
    # [1, 1/2, 2/3]. Envelope: 1 on (0, 1/2], 2/3 on (1/2, 1], so AP = 1/2 + 1/3 = 5/6.
    a, b = mask(30, (0, 10)), mask(30, (10, 20))
    preds = [[(a, REV, 0.9), (a.copy(), REV, 0.8), (b, REV, 0.7)]]
    assert average_precision(preds, [[(a, REV), (b, REV)]])["mean"] == pytest.approx(5 / 6, abs=1e-12)


def test_ap_pools_predictions_over_objects():
    # Object 1's top prediction copies object 0's GT mask, but may only match object 1's GT:
    # ranked FP (obj 1), TP (obj 0), TP (obj 1); recall [0, 1/2, 1], precision [0, 1/2, 2/3];
    # envelope 2/3 on (0, 1], AP = 2/3 (the mean of per-object APs would be 3/4).
    gt0, gt1 = mask(20, (0, 10)), mask(20, (10, 20))
    preds = [[(gt0, REV, 0.6)], [(gt0.copy(), REV, 0.9), (gt1, REV, 0.3)]]
    gts = [[(gt0, REV)], [(gt1, REV)]]
    assert average_precision(preds, gts)["mean"] == pytest.approx(2 / 3, abs=1e-12)


def test_ap_rejects_mismatched_object_counts():
    with pytest.raises(ContractError, match=r"expected one ground-truth list per object \(2\), got 1"):
        average_precision([[], []], [[]])


def test_ap_rejects_mask_shapes_that_differ_within_an_object():
    gts = [[(mask(10), REV)], [(mask(10), REV)]]
    preds = [[], [(mask(12), REV, 0.5)]]
    with pytest.raises(ContractError, match=r"object 1, prediction 0: expected .*\(10,\), got \(12,\)"):
        average_precision(preds, gts)


def test_ap_rejects_non_bool_masks():
    with pytest.raises(ContractError, match="object 0, ground truth 0: expected a 1-D bool mask"):
        average_precision([[]], [[(np.zeros(10), REV)]])


# --- scene flow -------------------------------------------------------------------------------

# Errors 0.04, 0.09, 0.2, 0, 0.07 m; relative errors 0.4, 0.045, inf (true flow 0), 0, 0.14.
FLOW_TRUE = np.array([[0.1, 0, 0], [2.0, 0, 0], [0, 0, 0], [0, 0.2, 0], [0, 0, 0.5]])
FLOW_PRED = np.array([[0.1, 0, 0.04], [2.09, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, 0, 0.57]])


def test_flow_metrics_hand_made_case():
    result = flow_metrics(FLOW_PRED, FLOW_TRUE)
    assert result["n"] == 5
    assert result["epe3d_m"] == pytest.approx(0.40 / 5)
    assert result["acc_0.05"] == pytest.approx(3 / 5)  # points 0 and 3 absolutely, 1 relatively
    assert result["acc_0.1"] == pytest.approx(4 / 5)  # all but point 2


def test_flow_metrics_on_a_mask():
    result = flow_metrics(FLOW_PRED, FLOW_TRUE, mask=np.array([False, True, True, False, False]))
    assert result == pytest.approx({"epe3d_m": 0.145, "acc_0.05": 0.5, "acc_0.1": 0.5, "n": 2})


def test_flow_metrics_empty_mask():
    result = flow_metrics(FLOW_PRED, FLOW_TRUE, mask=np.zeros(5, dtype=bool))
    assert result["n"] == 0
    assert all(np.isnan(result[key]) for key in ("epe3d_m", "acc_0.05", "acc_0.1"))


def test_flow_metrics_rejects_mismatched_shapes():
    with pytest.raises(ContractError, match="one N x 3 shape"):
        flow_metrics(FLOW_PRED, FLOW_TRUE[:4])


# --- Chamfer ----------------------------------------------------------------------------------


def test_chamfer_of_identical_sets_is_zero():
    points = np.random.default_rng(1).uniform(-0.5, 0.5, size=(200, 3))
    assert chamfer_distance_mm(points, points[::-1]) == 0.0
    assert chamfer_l2_unit_x1000(points, points[::-1], diagonal=np.sqrt(3)) == 0.0


def test_chamfer_of_two_points_3mm_apart():
    a, b = np.array([[0.1, 0.2, 0.3]]), np.array([[0.1, 0.2, 0.303]])
    assert chamfer_distance_mm(a, b) == pytest.approx(3.0)
    # Scaled by 1 / 0.1: 0.03 apart, squared 9e-4 each way, summed 1.8e-3, times 1000.
    assert chamfer_l2_unit_x1000(a, b, diagonal=0.1) == pytest.approx(1.8)


def test_chamfer_directions_are_averaged_or_summed():
    a, b = np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.array([[0.0, 0, 0]])
    # a -> b: mean(0, 1 m) = 0.5 m; b -> a: 0. Averaged: 0.25 m.
    assert chamfer_distance_mm(a, b) == pytest.approx(250.0)
    # Diagonal 2: a -> b mean(0, 0.5²) = 0.125; b -> a 0. Summed, times 1000.
    assert chamfer_l2_unit_x1000(a, b, diagonal=2.0) == pytest.approx(125.0)


def test_surface_chamfer_has_no_sampling_floor():
    import trimesh

    # Two sample sets of the very same 0.8 m cube: sample to sample they are centimetres apart,
    # sample to surface they are not apart at all.
    cube = trimesh.creation.box(extents=(0.8, 0.8, 0.8))
    a = trimesh.sample.sample_surface(cube, 10_000, seed=1)[0]
    b = trimesh.sample.sample_surface(cube, 10_000, seed=2)[0]
    mesh = (cube.vertices, cube.faces)
    assert chamfer_distance_mm(a, b) > 4.0
    assert surface_chamfer_mm(a, mesh, b, mesh) < 1e-3


def test_surface_chamfer_of_a_cube_grown_by_5mm():
    import trimesh

    small, big = trimesh.creation.box(extents=(0.4, 0.4, 0.4)), trimesh.creation.box(extents=(0.41, 0.41, 0.41))
    a = trimesh.sample.sample_surface(small, 5000, seed=1)[0]
    b = trimesh.sample.sample_surface(big, 5000, seed=2)[0]
    # Every face is 5 mm from its twin; near the edges and corners of the big cube a little more.
    d = surface_chamfer_mm(a, (small.vertices, small.faces), b, (big.vertices, big.faces))
    assert 5.0 <= d < 5.3


def test_chamfer_rejects_bad_input():
    with pytest.raises(ContractError, match="diagonal"):
        chamfer_l2_unit_x1000(np.zeros((1, 3)), np.zeros((1, 3)), diagonal=0.0)
    with pytest.raises(ContractError, match="points_b"):
        chamfer_distance_mm(np.zeros((1, 3)), np.zeros((0, 3)))


# --- the surface the frames saw ------------------------------------------------------------------


def _box_world(view_states):
    """A 1 m cube (base, part 0) with a 0.6 m drawer front (part 1) on its +x face sliding along
    +x, seen by one camera 3 m out on +x looking back; depth and labels ray-cast exactly."""
    import trimesh

    from siam.raycast import camera_rays, mesh_scene
    from siam.types import CameraIntrinsics, GroundTruth, GTJoint, GTPart, JointType, RGBDFrame

    base = trimesh.creation.box((1.0, 1.0, 1.0))
    front = trimesh.creation.box((0.05, 0.6, 0.6))
    front.apply_translation([0.525, 0.0, 0.0])
    joint = GTJoint("slide", 1, JointType.PRISMATIC, np.array([1.0, 0, 0]), np.zeros(3), 0.0, 0.5, 0.0, 0.2)
    gt = GroundTruth([GTPart(0, "base", ["base"]), GTPart(1, "front", ["front"])], [joint], 1, np.eye(4),
                     {0: base, 1: front}, view_states)
    K = CameraIntrinsics.realsense_like(160, 120)
    eye = np.array([3.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0, -1], [1, 0, 0], [0, -1, 0]])  # camera x = +y, y = -z (down), z = -x
    T[:3, 3] = eye

    def frame(state):
        moved = front.copy()
        moved.apply_translation([state, 0, 0])
        u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
        origins, dirs = camera_rays(K, T, u, v)
        import open3d.core as o3c

        hit = mesh_scene([base, moved]).cast_rays(o3c.Tensor(np.hstack([origins, dirs]).astype(np.float32)))
        t, gid = hit["t_hit"].numpy(), hit["geometry_ids"].numpy().astype(np.int64)
        ok = np.isfinite(t)
        depth = np.where(ok, t, 0).reshape(K.height, K.width).astype(np.float32)
        labels = np.where(ok, gid, -1).reshape(K.height, K.width).astype(np.int32)
        return RGBDFrame(np.zeros((K.height, K.width, 3), np.uint8), depth, T, K, 0.0, labels)

    return gt, frame(0.0), frame(0.2), [frame(0.1)]


def test_the_visible_surface_is_what_faces_the_camera():
    from siam.evaluate import visibility as V

    gt, pre, post, views = _box_world([{1: 0.1}])
    samples = V.sample_surface(gt.meshes, 20000, seed=0)
    known, left = V.frames_with_states(gt, pre, post, views)
    assert len(known) == 3 and left == 0
    seen = V.seen_mask(samples, gt, known)
    # The drawer front's outer face is seen, its back (against the cube) never.
    front = samples.part == 1
    outer = front & (samples.points[:, 0] > 0.549)
    back = front & (samples.points[:, 0] < 0.501)
    assert seen[outer].mean() > 0.95 and not seen[back].any()
    # Of the cube: the +x face around the front, nothing of the other five faces.
    cube = samples.part == 0
    assert not seen[cube & (samples.points[:, 0] < 0.49)].any()
    assert 0.5 < seen[cube & (samples.points[:, 0] > 0.499)].mean() < 0.7  # 1 - 0.36 of the face
    # A model that is the truth exactly: zero both ways; a model 5 mm off on the seen side only.
    split = V.split_chamfer(samples.points, samples.points, seen, diagonal=np.sqrt(3))
    assert split["visible"] == (0.0, 0.0) and split["hidden"] == (0.0, 0.0)
    off = samples.points + np.where(seen[:, None], [0.005, 0, 0], 0.0)
    split = V.split_chamfer(off, samples.points, seen, diagonal=np.sqrt(3))
    assert split["visible"][0] == pytest.approx(5.0, abs=0.5) and split["hidden"][0] < 0.6


def test_views_without_joint_states_are_left_out():
    from siam.evaluate import visibility as V

    gt, pre, post, views = _box_world(None)
    known, left = V.frames_with_states(gt, pre, post, views)
    assert len(known) == 2 and left == 1


# --- the parts the interaction moved -------------------------------------------------------------


def _double_door_eval(right_turn: float, proposals: list[np.ndarray]):
    """A double door (parts 1 and 2 on a base 0) whose left leaf the robot pulled 0.5 rad and whose
    right leaf turned ``right_turn`` with it; ``proposals``: masks over the 300 points, each
    a moving revolute proposal with the leaf's true joint."""
    from siam.evaluate.report import evaluate_object
    from siam.types import GroundTruth, GTJoint, GTPart, JointEstimate, PartProposals, SolverStatus

    labels = np.repeat([0, 1, 2], 100)
    joints = [GTJoint("left", 1, JointType.REVOLUTE, np.array([0, 0, -1.0]), np.array([0.4, -0.3, 0]), 0.0, 1.5, 0.0, 0.5),
              GTJoint("right", 2, JointType.REVOLUTE, np.array([0, 0, 1.0]), np.array([0.4, 0.3, 0]), 0.0, 1.5, 0.0,
                      right_turn)]
    gt = GroundTruth([GTPart(0, "base", ["base"]), GTPart(1, "left", ["left"]), GTPart(2, "right", ["right"])], joints, 1,
                     np.eye(4), {})
    masks = np.array(proposals)
    props = PartProposals(masks, [JointType.REVOLUTE] * len(masks), np.ones(len(masks)))
    est = {k: JointEstimate(JointType.REVOLUTE, j.axis, j.origin, j.state_after, 0.0, SolverStatus.CONVERGED)
           for k, j in enumerate(joints[:len(masks)])}
    flow = np.zeros((300, 3))
    return evaluate_object(labels, gt, props, np.ones(len(masks), bool), est, flow, flow, {}).metrics


def test_a_leaf_that_turned_with_the_pulled_one_is_a_moved_part_too():
    """The second leaf of a double door turned with the first (one handle opens both): it counts
    as a moved part, in the moved parts' AP50 and with a joint of its own; a leaf that did not
    move does not."""
    left, right = np.repeat([False, True, False], 100), np.repeat([False, False, True], 100)
    both = _double_door_eval(0.5, [left, right])
    assert both.segmentation.ap50_moved == pytest.approx(1.0)
    assert [j.part for j in both.joints] == ["left", "right"]
    assert all(j.type_correct and j.axis_angle_error_deg < 1e-6 for j in both.joints)
    missed = _double_door_eval(0.5, [left])  # the model found one leaf
    assert missed.segmentation.ap50_moved < 1.0 and missed.joints[1].pred_type is None
    alone = _double_door_eval(0.01, [left])  # the right leaf barely stirred: not moved
    assert alone.segmentation.ap50_moved == pytest.approx(1.0) and len(alone.joints) == 1
