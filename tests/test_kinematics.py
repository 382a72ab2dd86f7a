"""Kinematic induction recovers known joints from exact and noisy motion."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from siam.errors import EstimationError
from siam.evaluate import metrics as M
from siam.geometry import apply, joint_transform
from siam.kinematics.solver import KinematicsConfig, estimate_joint, refine_joint, rigid_fit, screw_from_motion
from siam.registration import pin_to_grasp
from siam.types import JointEstimate, JointType, SolverStatus, unit


def _slab(rng, n=300):
    """Points on a 0.4 x 0.3 door-like slab, 0.1-0.5 m from the origin along x."""
    return np.column_stack([rng.uniform(0.1, 0.5, n), rng.uniform(-0.15, 0.15, n), rng.uniform(-0.01, 0.01, n)])


def _frame(axis):
    """A rotation taking +z to ``axis``."""
    z = unit(axis)
    x = unit(np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0]))
    return np.column_stack([x, np.cross(z, x), z])


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), angle=st.floats(0.2, 0.9))
def test_revolute_axis_recovered(seed, angle):
    rng = np.random.default_rng(seed)
    axis = unit(rng.normal(size=3))
    origin = rng.uniform(-0.5, 0.5, 3)
    # A slab hinged on the axis: points beside the axis, not on it.
    R = _frame(axis)
    pts = origin + _slab(rng)[:, [0, 2, 1]] @ R.T
    T = joint_transform(JointType.REVOLUTE, axis, origin, angle)
    est = estimate_joint(pts, apply(T, pts) - pts)
    assert est.type is JointType.REVOLUTE
    assert est.status is not SolverStatus.FAILED
    assert M.axis_angle_error_deg(est.axis, axis) < 0.1
    assert M.line_distance(est.origin, est.axis, origin, axis) < 1e-3
    assert M.joint_state_error(JointType.REVOLUTE, est.axis, est.delta, axis, angle) < 0.1
    assert est.delta >= 0 and est.residual < 1e-4


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), dist=st.floats(0.03, 0.2))
def test_prismatic_axis_recovered(seed, dist):
    rng = np.random.default_rng(seed)
    axis = unit(rng.normal(size=3))
    pts = _slab(rng)
    est = estimate_joint(pts, np.tile(axis * dist, (len(pts), 1)))
    assert est.type is JointType.PRISMATIC and est.origin is None
    assert M.axis_angle_error_deg(est.axis, axis) < 0.05
    assert abs(est.delta - dist) < 1e-4


def test_order_and_sign_invariance():
    rng = np.random.default_rng(1)
    axis, origin = unit(np.array([0.1, 0.2, 1.0])), np.array([0.3, -0.1, 0.2])
    pts = origin + _slab(rng)
    T = joint_transform(JointType.REVOLUTE, axis, origin, -0.5)  # negative angle: axis comes back flipped
    flow = apply(T, pts) - pts
    a = estimate_joint(pts, flow)
    perm = rng.permutation(len(pts))
    b = estimate_joint(pts[perm], flow[perm])
    assert np.dot(a.axis, -axis) > 0.9999 and a.delta == pytest.approx(0.5, abs=1e-3)
    assert M.axis_angle_error_deg(a.axis, b.axis) < 0.05


def test_noisy_flow_within_target():
    rng = np.random.default_rng(2)
    axis, origin = np.array([0.0, 0.0, 1.0]), np.array([0.5, 0.2, 0.0])
    pts = origin + np.column_stack([rng.uniform(0.05, 0.45, 500), np.zeros(500), rng.uniform(0.0, 0.6, 500)])
    T = joint_transform(JointType.REVOLUTE, axis, origin, 0.5)
    flow = apply(T, pts) - pts + rng.normal(0, 0.002, (500, 3))
    est = estimate_joint(pts, flow)
    assert M.axis_angle_error_deg(est.axis, axis) < 1.5
    assert M.line_distance(est.origin, est.axis, origin, axis) < 0.015


@pytest.mark.parametrize("switch", ["use_ev", "use_ec", "use_ek_revolute", "rigid_init"])
def test_each_energy_can_be_switched_off(switch):
    rng = np.random.default_rng(3)
    axis, origin = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    pts = _slab(rng)[:, [0, 2, 1]]
    T = joint_transform(JointType.REVOLUTE, axis, origin, 0.6)
    est = estimate_joint(pts, apply(T, pts) - pts, KinematicsConfig(**{switch: False}))
    assert est.type is JointType.REVOLUTE
    assert np.isfinite(est.residual)


def test_screw_reads_translation_as_prismatic():
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.0]
    s = screw_from_motion(T, np.zeros(3), 4.0)
    assert s.type is JointType.PRISMATIC and s.delta == pytest.approx(0.1)
    pts = np.random.default_rng(0).normal(size=(50, 3))
    assert np.allclose(rigid_fit(pts, np.tile([0.1, 0, 0], (50, 1))), T)


def _turn_about(point, angle_deg):
    """A rotation by ``angle_deg`` about the vertical line through ``point``."""
    return joint_transform(JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]), np.asarray(point, float), np.radians(angle_deg))


def test_a_drawer_metres_away_travels_what_its_points_travel():
    """A drawer 2.4 m from the world origin, pulled 0.19 m sideways (-y), its fit turning 1 degree
    about the drawer itself: the translation of that transform is 42 mm longer along the pull than
    the drawer's travel; the joint reads the travel."""
    rng = np.random.default_rng(5)
    centre, axis = np.array([2.4, 0.0, 0.6]), np.array([0.0, -1.0, 0.0])
    box = centre + rng.uniform(-0.2, 0.2, (2000, 3)) * [1.0, 0.1, 0.4]  # a 0.4 x 0.04 x 0.16 m front
    box[:, 1] = np.where(rng.random(2000) < 0.5, box[:, 1].min(), box[:, 1])  # a dense front face
    T = _turn_about(centre, 1.0)
    T[:3, 3] += 0.19 * axis
    assert T[:3, 3] @ axis > 0.23  # the translation alone says 23 cm
    s = screw_from_motion(T, box.mean(axis=0), 4.0)
    assert s.type is JointType.PRISMATIC and s.delta == pytest.approx(0.19, abs=0.002)
    assert M.axis_angle_error_deg(s.axis, axis) < 1.0
    joint = JointEstimate(JointType.PRISMATIC, axis, None, 0.18, 0.0, SolverStatus.CONVERGED)  # the flow's, 1 cm short
    refined, info = refine_joint(joint, box, apply(T, box), KinematicsConfig())
    assert info["kept"] and refined.delta == pytest.approx(0.19, abs=0.003)


def test_a_refinement_that_still_misses_the_post_cloud_is_not_kept():
    """An oven door turned down out of the camera's view leaves the post cloud without its face:
    ICP then fits whatever is near, 28 mm off, and a better-than-before fit of nothing is no
    refinement. Here the post cloud is the lid seen with 8 mm of noise: its fit misses by about
    6 mm, kept at the default limit (15 mm), not at a 3 mm one."""
    rng = np.random.default_rng(2)
    axis, angle = np.array([0.0, -1.0, 0.0]), 0.6
    lid = np.column_stack([rng.uniform(0.0, 0.3, 2000), rng.uniform(-0.2, 0.2, 2000), np.zeros(2000)])
    post = apply(joint_transform(JointType.REVOLUTE, axis, np.zeros(3), angle), lid) + rng.normal(0.0, 0.008, (2000, 3))
    start = JointEstimate(JointType.REVOLUTE, axis, np.zeros(3), angle - 0.05, 0.0, SolverStatus.CONVERGED)
    refined, info = refine_joint(start, lid, post, KinematicsConfig())
    assert info["kept"] and 0.003 < info["residual_after_m"] < 0.015
    assert abs(refined.delta - angle) < abs(start.delta - angle)
    kept_as_is, strict = refine_joint(start, lid, post, KinematicsConfig(refine_max_residual_m=0.003))
    assert not strict["kept"] and kept_as_is is start


def test_bad_inputs_raise():
    with pytest.raises(EstimationError, match="at least 6"):
        estimate_joint(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(EstimationError, match="did not move"):
        estimate_joint(np.random.default_rng(0).normal(size=(50, 3)), np.zeros((50, 3)))


def test_pin_to_grasp_moves_only_a_missing_motion():
    T = joint_transform(JointType.REVOLUTE, np.array([0.0, 1.0, 0.0]), np.zeros(3), 0.5)
    start = np.array([0.3, 0.0, 0.0])
    end = apply(T, start[None])[0]
    assert pin_to_grasp(T, (start, end + [0.003, 0.0, 0.0]), 0.005) is T  # within tolerance
    assert pin_to_grasp(T, None, 0.005) is T
    off = np.array([0.0, 0.0, 0.012])
    pinned = pin_to_grasp(T, (start, end + off), 0.005)
    assert np.allclose(pinned[:3, :3], T[:3, :3]) and np.allclose(apply(pinned, start[None])[0], end + off)
    assert pin_to_grasp(T, (start, end + 3 * off), 0.005, 0.025) is T  # 36 mm: the grasp slipped


def test_refine_pins_a_lid_whose_views_share_no_surface():
    """A lid seen from above before it opens and from below after: ICP lays the top face onto the
    underside, a thickness off; the grasped point's path puts the hinge back."""
    rng = np.random.default_rng(3)
    thickness, angle = 0.012, 0.6
    axis, origin = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 0.0])  # hinge along the back edge
    top = np.column_stack([rng.uniform(0.0, 0.3, 3000), rng.uniform(-0.2, 0.2, 3000), np.full(3000, thickness)])
    underside = top - [0.0, 0.0, thickness]
    T_true = joint_transform(JointType.REVOLUTE, axis, origin, angle)
    post = apply(T_true, underside)
    handle = np.array([0.32, 0.0, thickness / 2])
    truth = JointEstimate(JointType.REVOLUTE, axis, origin, angle, 0.0, SolverStatus.CONVERGED)
    cfg = KinematicsConfig()
    unpinned, _ = refine_joint(truth, top, post, cfg)
    assert M.line_distance(unpinned.origin, unpinned.axis, origin, axis) > 0.01  # slid onto the underside
    anchor = (handle, apply(T_true, handle[None])[0] + rng.normal(0.0, 0.001, 3))
    pinned, info = refine_joint(truth, top, post, cfg, anchor=anchor, pin=0.005)
    assert info["pinned_to_grasp"]
    # 1 mm of grasp noise per axis, over 2 sin(angle / 2) = 0.59: a few millimetres at most.
    assert M.line_distance(pinned.origin, pinned.axis, origin, axis) < 0.006
    assert abs(pinned.delta - angle) < np.radians(0.5)


def test_proposals_moving_by_one_joint_become_one_proposal():
    from siam.kinematics.parts import merge_groups, part_labels
    from siam.types import PartProposals

    n = 30
    masks = np.zeros((4, n), bool)
    masks[0, :5], masks[1, 5:15], masks[2, 15:20], masks[3, 20:] = True, True, True, True
    door = JointEstimate(JointType.REVOLUTE, np.array([0, 0, 1.0]), np.zeros(3), 0.5, 0.0, SolverStatus.CONVERGED)
    drawer = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0, 0]), None, 0.1, 0.0, SolverStatus.CONVERGED)
    joints = {1: door, 2: drawer, 3: door}  # a door split in two (1 and 3), a drawer; 0 did not move
    proposals = PartProposals(masks, [JointType.PRISMATIC, JointType.REVOLUTE, JointType.PRISMATIC,
                                      JointType.REVOLUTE], np.array([0.9, 0.6, 0.8, 0.7]))
    _, _, groups = part_labels(masks, joints)
    moving = np.array([False, True, True, True])
    merged, semantic, moved, new_joints, new, merged_from = merge_groups(proposals, list(proposals.semantic), moving,
                                                                         joints, groups)
    assert len(merged.scores) == 3 and new == {0: 0, 1: 1, 2: 2}
    np.testing.assert_array_equal(merged.masks[1], masks[1] | masks[3])
    assert merged.scores[1] == 0.7 and merged_from == {1: [1, 3]} and moved.tolist() == [False, True, True]
    assert new_joints == {1: door, 2: drawer}


def _front_grid(y0, y1, z0, z1, x=0.0, step=0.03, rng=None):
    y, z = np.meshgrid(np.arange(y0 + step / 2, y1, step), np.arange(z0 + step / 2, z1, step))
    noise = 0.0 if rng is None else rng.normal(0.0, 0.003, y.size)
    return np.c_[x + noise, y.ravel(), z.ravel()]


def test_a_still_proposal_two_fronts_long_beside_the_moved_drawer_is_two_drawers():
    """Four flush drawer fronts in a row (0.4 x 0.3 m each); the robot pulled the second; the
    network took the third and fourth as one revolute proposal. It holds two fronts like the
    moved one: two prismatic proposals, scored as the moved one; the first drawer, which the
    network left to no proposal, is one too. A door of another size stays as it was, and a moved
    lid (a face looking up) is no front in a row."""
    from siam.kinematics.parts import sibling_fronts
    from siam.types import PartProposals

    rng = np.random.default_rng(0)
    fronts = [_front_grid(0.4 * i, 0.4 * i + 0.39, 0.4, 0.7, rng=rng) for i in range(4)]
    door = _front_grid(1.7, 2.1, 0.0, 0.9, rng=rng)
    points = np.vstack([*fronts, door])
    owner = np.concatenate([np.full(len(f), i) for i, f in enumerate(fronts)] + [np.full(len(door), 4)])
    moved, pair, door_mask = owner == 1, (owner == 2) | (owner == 3), owner == 4
    proposals = PartProposals(np.stack([moved, pair, door_mask]), [JointType.PRISMATIC, JointType.REVOLUTE,
                                                                    JointType.REVOLUTE], np.array([0.9, 0.4, 0.5]))
    slide = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0.0, 0.0]), None, 0.1, 0.0, SolverStatus.CONVERGED)
    out, net, moving = sibling_fronts(proposals, list(proposals.semantic), np.array([True, False, False]), {0: slide},
                                      points)
    assert len(out.scores) == 5 and list(moving) == [True, False, False, False, False]
    np.testing.assert_array_equal(out.masks[2], door_mask)
    np.testing.assert_array_equal(out.masks[4], owner == 0)  # the first drawer, in no proposal
    assert out.semantic[4] is JointType.PRISMATIC and net[4] is JointType.PRISMATIC
    assert out.semantic[2] is JointType.REVOLUTE and net[1] is JointType.REVOLUTE
    for drawer in (owner == 2, owner == 3):  # the pieces in either order along the row
        assert max(M.mask_iou(out.masks[k], drawer) for k in (1, 3)) > 0.9
    assert out.semantic[1] is JointType.PRISMATIC and out.semantic[3] is JointType.PRISMATIC
    assert list(out.scores) == [0.9, 0.9, 0.5, 0.9, 0.9]  # the moved drawer's twins score as it did
    # A lid: the moved part's face looks up; nothing is split or retyped.
    lid = np.c_[np.zeros(50) + 0.5, np.linspace(0, 0.4, 50), np.full(50, 0.8)] + rng.normal(0, 0.001, (50, 3))
    lid[:, 0] += np.tile(np.linspace(0, 0.3, 10), 5)
    points_lid = np.vstack([points, lid])
    with_lid = PartProposals(np.stack([np.r_[np.zeros(len(points), bool), np.ones(50, bool)],
                                       np.r_[pair, np.zeros(50, bool)]]), [JointType.REVOLUTE] * 2, np.array([0.9, 0.4]))
    hinge = JointEstimate(JointType.REVOLUTE, np.array([0.0, 1.0, 0.0]), np.array([0.5, 0.0, 0.8]), 0.3, 0.0,
                          SolverStatus.CONVERGED)
    same, _, _ = sibling_fronts(with_lid, list(with_lid.semantic), np.array([True, False]), {0: hinge}, points_lid)
    assert same is with_lid


def test_a_still_proposal_is_cut_where_the_dense_cloud_sees_through_a_seam():
    """A moved drawer front 0.39 m wide; beside it the network took two flush fronts, one like it
    and one 0.6 m wide, with a 2 cm gap between them, as one revolute proposal: 2.6 fronts long,
    so no whole number of fronts like the moved one. The dense pre cloud sees through the gap:
    cut there, the first front is a drawer like the moved one (and scores as it), the wide one
    keeps the network's type and score. Without the gap in the dense cloud, the proposal stays as
    it was; two panels unlike the moved front are not cut at the gap between them."""
    from siam.kinematics.parts import sibling_fronts
    from siam.types import PartProposals

    rng = np.random.default_rng(1)
    spans = ((0.0, 0.39), (0.41, 0.8), (0.82, 1.42))
    points = np.vstack([_front_grid(*span, 0.4, 0.7, rng=rng) for span in spans])
    owner = np.repeat([0, 1, 2], [len(_front_grid(*span, 0.4, 0.7, rng=rng)) for span in spans])
    proposals = PartProposals(np.stack([owner == 0, owner > 0]), [JointType.PRISMATIC, JointType.REVOLUTE],
                              np.array([0.9, 0.4]))
    slide = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0.0, 0.0]), None, 0.1, 0.0, SolverStatus.CONVERGED)
    seen = np.vstack([_front_grid(*span, 0.4, 0.7, step=0.004, rng=rng) for span in spans])
    out, _, _ = sibling_fronts(proposals, list(proposals.semantic), np.array([True, False]), {0: slide}, points, seen)
    assert len(out.scores) == 3
    for front, kind in ((owner == 1, JointType.PRISMATIC), (owner == 2, JointType.REVOLUTE)):
        k = max((1, 2), key=lambda k: M.mask_iou(out.masks[k], front))
        assert M.mask_iou(out.masks[k], front) > 0.9 and out.semantic[k] is kind
        assert out.scores[k] == (0.9 if kind is JointType.PRISMATIC else 0.4)
    closed = np.vstack([seen, _front_grid(0.8, 0.82, 0.4, 0.7, step=0.004, rng=rng)])
    same, _, _ = sibling_fronts(proposals, list(proposals.semantic), np.array([True, False]), {0: slide}, points,
                                closed)
    assert same is proposals
    # Two panels 0.6 m wide with the gap between them: no front like the moved one, no cut.
    panels = (0.41, 1.01), (1.03, 1.63)
    points_wall = np.vstack([points[owner == 0], *[_front_grid(*span, 0.4, 0.7, rng=rng) for span in panels]])
    wall = np.arange(len(points_wall)) >= (owner == 0).sum()
    seen_wall = np.vstack([_front_grid(*span, 0.4, 0.7, step=0.004, rng=rng) for span in ((0.0, 0.39), *panels)])
    wall_proposals = PartProposals(np.stack([~wall, wall]), list(proposals.semantic), proposals.scores)
    kept, _, _ = sibling_fronts(wall_proposals, list(proposals.semantic), np.array([True, False]), {0: slide},
                                points_wall, seen_wall)
    assert kept is wall_proposals


def test_a_front_like_the_moved_one_is_measured_without_the_carcass_its_proposal_took():
    """The network's proposal of the drawer beside the pulled one took the plinth below it too,
    2.5 cm behind the fronts: 0.42 m tall against the fronts' 0.3 m. Measured on the fronts'
    plane it is a drawer like the pulled one."""
    from siam.kinematics.parts import sibling_fronts
    from siam.types import PartProposals

    rng = np.random.default_rng(2)
    moved_front, beside = _front_grid(0.0, 0.39, 0.4, 0.7, rng=rng), _front_grid(0.41, 0.8, 0.4, 0.7, rng=rng)
    plinth = _front_grid(0.41, 0.8, 0.28, 0.4, x=-0.025, rng=rng)
    points = np.vstack([moved_front, beside, plinth])
    owner = np.repeat([0, 1, 2], [len(moved_front), len(beside), len(plinth)])
    proposals = PartProposals(np.stack([owner == 0, owner > 0]), [JointType.PRISMATIC, JointType.REVOLUTE],
                              np.array([0.9, 0.5]))
    slide = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0.0, 0.0]), None, 0.1, 0.0, SolverStatus.CONVERGED)
    out, _, _ = sibling_fronts(proposals, list(proposals.semantic), np.array([True, False]), {0: slide}, points)
    assert out.semantic == [JointType.PRISMATIC, JointType.PRISMATIC] and list(out.scores) == [0.9, 0.9]
    np.testing.assert_array_equal(out.masks[1], owner > 0)


def test_a_front_like_the_moved_one_takes_the_points_of_its_face_no_proposal_holds():
    """The network's proposal of the drawer beside the pulled one left a block in its middle to no
    proposal; the drawer like the pulled one takes it back, and nothing of a proposal beside it."""
    from siam.kinematics.parts import sibling_fronts
    from siam.types import PartProposals

    rng = np.random.default_rng(3)
    spans = ((0.0, 0.39), (0.41, 0.8), (0.82, 1.21))
    points = np.vstack([_front_grid(*span, 0.4, 0.7, rng=rng) for span in spans])
    owner = np.repeat([0, 1, 2], [len(_front_grid(*span, 0.4, 0.7, rng=rng)) for span in spans])
    hole = (owner == 1) & (points[:, 1] > 0.5) & (points[:, 1] < 0.7) & (points[:, 2] > 0.45)
    masks = np.stack([owner == 0, (owner == 1) & ~hole, owner == 2])
    proposals = PartProposals(masks, [JointType.PRISMATIC, JointType.REVOLUTE, JointType.REVOLUTE],
                              np.array([0.9, 0.5, 0.3]))
    slide = JointEstimate(JointType.PRISMATIC, np.array([1.0, 0.0, 0.0]), None, 0.1, 0.0, SolverStatus.CONVERGED)
    out, _, _ = sibling_fronts(proposals, list(proposals.semantic), np.array([True, False, False]), {0: slide}, points)
    assert hole.sum() > 20
    np.testing.assert_array_equal(out.masks[1], owner == 1)
    np.testing.assert_array_equal(out.masks[2], owner == 2)
    np.testing.assert_array_equal(proposals.masks[1], (owner == 1) & ~hole)  # the input is not changed


def test_a_whole_front_no_proposal_holds_is_found_and_a_strip_of_wall_round_one_is_not():
    """A pulled door 0.4 x 0.8 m; beside it a door like it that the network left to no proposal:
    it becomes a revolute proposal, scored as the moved one. A 6 cm strip of wall round a door's
    outline, unclaimed too, has the outline but not the points of a door: nothing."""
    from siam.kinematics.parts import sibling_fronts
    from siam.types import PartProposals

    rng = np.random.default_rng(4)
    moved_door, other = _front_grid(0.0, 0.4, 0.1, 0.9, rng=rng), _front_grid(0.42, 0.82, 0.1, 0.9, rng=rng)
    ring = _front_grid(1.0, 1.4, 0.1, 0.9, rng=rng)
    ring = ring[(ring[:, 1] < 1.06) | (ring[:, 1] > 1.34) | (ring[:, 2] > 0.84)]
    points = np.vstack([moved_door, other, ring])
    owner = np.repeat([0, 1, 2], [len(moved_door), len(other), len(ring)])
    proposals = PartProposals(np.stack([owner == 0]), [JointType.REVOLUTE], np.array([0.8]))
    hinge = JointEstimate(JointType.REVOLUTE, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.5]), 0.4, 0.0,
                          SolverStatus.CONVERGED)
    out, net, moving = sibling_fronts(proposals, list(proposals.semantic), np.array([True]), {0: hinge}, points)
    assert len(out.scores) == 2 and list(moving) == [True, False]
    np.testing.assert_array_equal(out.masks[1], owner == 1)
    assert out.semantic[1] is JointType.REVOLUTE and net[1] is JointType.REVOLUTE and out.scores[1] == 0.8
