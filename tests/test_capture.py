import json
import shutil

import numpy as np
import pytest

from siam.capture import read_capture, validate_capture, write_capture
from siam.errors import CaptureFormatError, ContractError, InvalidInputError
from siam.outputs import write_atomically
from siam.types import CameraIntrinsics, Capture, CaptureMeta, EETrajectory, GraspProposal, GraspSource, RGBDFrame

K = CameraIntrinsics(32, 24, 30.0, 30.0, 15.5, 11.5)


def synthetic_capture(seed=0, n_views=2) -> Capture:
    rng = np.random.default_rng(seed)

    def frame(t):
        depth = rng.uniform(0.3, 2.0, (24, 32)).astype(np.float32)
        depth[0, :4] = 0.0
        T = np.eye(4)
        T[:3, 3] = [0.1, 0.2, 0.5]
        return RGBDFrame(rgb=rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), depth=depth, T_world_cam=T, K=K, t=t,
                         labels=rng.integers(-1, 3, (24, 32)).astype(np.int32))

    n = 5
    traj = EETrajectory(t=np.linspace(0, 1, n), positions=rng.normal(size=(n, 3)),
                        quaternions=np.tile([1.0, 0, 0, 0], (n, 1)), gripper=np.linspace(0, 1, n), force=np.zeros(n))
    grasp = GraspProposal(point=np.array([0.5, 0.0, 0.3]), approach=np.array([1.0, 0, 0]), pull=np.array([-1.0, 0, 0]),
                          source=GraspSource.ORACLE, part="door")
    meta = CaptureMeta(robot="xarm6", object_name="test", grasp_source=GraspSource.ORACLE, moved=True,
                       moved_reason="test", seed=seed)
    return Capture(pre=frame(0.0), post=frame(2.0), views=[frame(0.5 + i) for i in range(n_views)],
                   trajectory=traj, grasp=grasp, meta=meta)


def write(capture, path):
    return write_atomically(path, lambda f: write_capture(capture, f), "capture")


def test_round_trip(tmp_path):
    cap = synthetic_capture()
    write(cap, tmp_path / "cap")
    back = read_capture(tmp_path / "cap")
    assert back.pre.K == cap.pre.K
    for a, b in [(cap.pre, back.pre), (cap.post, back.post), *zip(cap.views, back.views)]:
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_allclose(a.depth, b.depth, atol=0.0005 + 1e-6)  # millimetre PNG
        assert np.all((a.depth == 0) == (b.depth == 0))
        np.testing.assert_allclose(a.T_world_cam, b.T_world_cam)
        assert a.t == b.t
    np.testing.assert_allclose(back.trajectory.positions, cap.trajectory.positions, atol=1e-6)
    np.testing.assert_allclose(back.grasp.point, cap.grasp.point)
    assert back.grasp.source is GraspSource.ORACLE and back.meta.moved and back.meta.robot == "xarm6"
    assert validate_capture(tmp_path / "cap") == []


def test_looks_round_the_object_round_trip_and_a_capture_without_them_reads(tmp_path):
    """frames.looks: frames from other poses before the pre frame (negative t) come back as
    written; a capture.json written before looks existed (no frames.looks) reads with none."""
    from dataclasses import replace

    cap = synthetic_capture()
    looks = [replace(cap.views[0], t=-3.0), replace(cap.views[1], t=-1.5)]
    write(replace(cap, looks=looks), tmp_path / "cap")
    assert (tmp_path / "cap" / "looks" / "001_depth.png").is_file()
    back = read_capture(tmp_path / "cap")
    assert [f.t for f in back.looks] == [-3.0, -1.5]
    for a, b in zip(looks, back.looks):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_allclose(a.depth, b.depth, atol=0.0005 + 1e-6)
    write(cap, tmp_path / "old")
    doc = json.loads((tmp_path / "old" / "capture.json").read_text())
    assert doc["frames"].pop("looks") == [] and not (tmp_path / "old" / "looks").exists()
    (tmp_path / "old" / "capture.json").write_text(json.dumps(doc))
    assert read_capture(tmp_path / "old").looks == []
    with pytest.raises(ContractError, match="looks\\[0\\].t: expected at most pre's"):
        replace(cap, looks=[replace(cap.views[0], t=1.0)])


def test_missing_file_is_named(tmp_path):
    write(synthetic_capture(), tmp_path / "cap")
    (tmp_path / "cap" / "views" / "001_depth.png").unlink()
    with pytest.raises(CaptureFormatError, match="views\\[1\\].depth: file .*001_depth.png is missing"):
        read_capture(tmp_path / "cap")
    problems = validate_capture(tmp_path / "cap")
    assert len(problems) == 1 and "001_depth.png" in problems[0]


def test_inconsistent_intrinsics_and_fields_all_listed(tmp_path):
    write(synthetic_capture(), tmp_path / "cap")
    doc = json.loads((tmp_path / "cap" / "capture.json").read_text())
    doc["intrinsics"]["width"] = 64
    del doc["moved"]
    (tmp_path / "cap" / "capture.json").write_text(json.dumps(doc))
    with pytest.raises(CaptureFormatError) as exc:
        read_capture(tmp_path / "cap")
    msg = str(exc.value)
    assert "frames.pre.rgb: expected 24x64x3 (from intrinsics), got (24, 32, 3)" in msg
    assert "capture.moved: field is missing" in msg


def test_bad_json_and_missing_folder(tmp_path):
    with pytest.raises(CaptureFormatError, match="does not exist"):
        read_capture(tmp_path / "nope")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "capture.json").write_text("{not json")
    with pytest.raises(CaptureFormatError, match="not valid JSON"):
        read_capture(tmp_path / "bad")


def test_pre_and_post_must_share_the_camera_pose(tmp_path):
    write(synthetic_capture(), tmp_path / "cap")
    doc = json.loads((tmp_path / "cap" / "capture.json").read_text())
    doc["frames"]["post"]["T_world_cam"][0][3] += 0.2
    (tmp_path / "cap" / "capture.json").write_text(json.dumps(doc))
    with pytest.raises(CaptureFormatError, match="post.T_world_cam: expected the pre camera pose"):
        read_capture(tmp_path / "cap")


def test_atomic_write_leaves_nothing_on_failure_and_keeps_existing(tmp_path):
    def failing(folder):
        (folder / "half.txt").write_text("x")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        write_atomically(tmp_path / "out", failing, "capture")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []
    write(synthetic_capture(), tmp_path / "out")
    before = (tmp_path / "out" / "capture.json").read_text()
    with pytest.raises(InvalidInputError, match="--overwrite"):
        write(synthetic_capture(1), tmp_path / "out")
    with pytest.raises(RuntimeError):
        write_atomically(tmp_path / "out", failing, "capture", overwrite=True)
    assert (tmp_path / "out" / "capture.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    shutil.rmtree(tmp_path / "out")
