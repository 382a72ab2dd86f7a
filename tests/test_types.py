import numpy as np
import pytest

from siam.errors import ContractError
from siam.types import (
    CameraIntrinsics,
    DepthCut,
    GraspProposal,
    GraspSource,
    GTJoint,
    JointEstimate,
    JointType,
    PointCloud,
    RGBDFrame,
    SceneFlow,
    SolverStatus,
)

K = CameraIntrinsics(8, 6, 5.0, 5.0, 3.5, 2.5)


def frame(**kw):
    args = dict(rgb=np.zeros((6, 8, 3), np.uint8), depth=np.ones((6, 8), np.float32), T_world_cam=np.eye(4), K=K, t=0.0)
    args.update(kw)
    return RGBDFrame(**args)


def test_valid_frame_builds():
    f = frame(labels=np.full((6, 8), -1, np.int32))
    assert f.depth.dtype == np.float32


@pytest.mark.parametrize("kw, words", [
    (dict(depth=np.ones((6, 7), np.float32)), ["depth", "6x8", "(6, 7)"]),
    (dict(depth=np.ones((6, 8), np.float64)), ["depth", "float32", "float64"]),
    (dict(depth=np.full((6, 8), np.nan, np.float32)), ["depth", "finite"]),
    (dict(depth=-np.ones((6, 8), np.float32)), ["depth", ">= 0"]),
    (dict(T_world_cam=np.diag([1.0, 1.0, -1.0, 1.0])), ["T_world_cam", "rotation"]),
    (dict(labels=np.full((6, 8), -2, np.int32)), ["labels", ">= -1"]),
])
def test_frame_errors_name_field_expected_and_got(kw, words):
    with pytest.raises(ContractError) as exc:
        frame(**kw)
    for w in words:
        assert w in str(exc.value)


def test_all_problems_are_reported_at_once():
    with pytest.raises(ContractError) as exc:
        frame(rgb=np.zeros((2, 2, 3), np.uint8), depth=np.ones((1, 1), np.float32))
    assert "2 problems" in str(exc.value) and "rgb" in str(exc.value) and "depth" in str(exc.value)


def test_intrinsics_validation():
    with pytest.raises(ContractError, match="fx"):
        CameraIntrinsics(640, 480, -1.0, 500.0, 320.0, 240.0)
    K = CameraIntrinsics.realsense_like()
    assert K.matrix[0, 0] == K.fx and K.matrix[1, 2] == K.cy


def test_unit_vectors_are_enforced():
    with pytest.raises(ContractError, match="approach: expected a unit vector, got norm 2"):
        GraspProposal(point=np.zeros(3), approach=np.array([2.0, 0, 0]), pull=np.array([1.0, 0, 0]), source=GraspSource.ORACLE)
    with pytest.raises(ContractError, match="origin: expected a point on the axis"):
        JointEstimate(JointType.REVOLUTE, np.array([0, 0, 1.0]), None, 0.1, 0.0, SolverStatus.CONVERGED)
    JointEstimate(JointType.PRISMATIC, np.array([0, 0, 1.0]), None, 0.1, 0.0, SolverStatus.CONVERGED)


def test_gt_joint_limits_and_point_shapes():
    with pytest.raises(ContractError, match="lower <= upper"):
        GTJoint("j", 1, JointType.REVOLUTE, np.array([0, 0, 1.0]), np.zeros(3), 1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ContractError, match="flow: expected shape Nx3|flow: expected shape 4x3"):
        SceneFlow(points=np.zeros((4, 3)), flow=np.zeros((3, 3)))
    with pytest.raises(ContractError, match="labels"):
        PointCloud(points=np.zeros((4, 3)), labels=np.zeros(4))


def test_depth_cut_names_what_is_wrong():
    assert DepthCut(0.15, 2.0, 0.0, 0.012).max_depth == 2.0
    with pytest.raises(ContractError, match="min_depth, max_depth"):
        DepthCut(2.0, 0.15, 0.0, 0.012)
    with pytest.raises(ContractError, match="finite"):
        DepthCut(0.15, float("nan"), 0.0, 0.012)
