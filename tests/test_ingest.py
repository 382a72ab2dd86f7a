"""siam import: a simulated capture written as real ROS 1 / ROS 2 bags and as the plain folder
layout comes back as the same capture, and models to the same joint; broken recordings are
refused with the topic or frame named, nothing written and the input untouched."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from siam.capture import read_capture
from siam.cli import main
from siam.geometry import axis_angle_error_deg
from siam.ingest.bagwrite import TOPICS, bag_messages, write_bag, write_messages
from siam.ingest.folder import write_folder
from siam.ingest.phases import NS
from siam.ingest.tf import quat_to_matrix
from siam.registration import grasp_interval

HOLD_S, RATE_HZ = 1.0, 30.0
# (ros, storage, depth encoding, colour encoding, wrench topic): every reader path once
BAGS = {
    "ros2-sqlite3-16UC1": (2, "sqlite3", "16UC1", "rgb8", None),
    "ros2-mcap-32FC1": (2, "mcap", "32FC1", "bgr8", "/force_torque"),
    "ros1-32FC1": (1, "sqlite3", "32FC1", "rgb8", None),
}


def _digest(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def original(small_capture):
    return read_capture(small_capture.capture_dir)


def _bag_path(root: Path, name: str, ros: int) -> Path:
    return root / (f"{name}.bag" if ros == 1 else name)


@pytest.fixture(scope="module")
def imported(original, tmp_path_factory):
    """Each bag variant written from the capture and imported back with ``siam import rosbag``."""
    root = tmp_path_factory.mktemp("bags")
    out = {}
    for name, (ros, storage, depth, color, wrench) in BAGS.items():
        bag = write_bag(original, _bag_path(root, name, ros), ros=ros, storage=storage, depth_encoding=depth,
                        hold_s=HOLD_S, rate_hz=RATE_HZ, color_encoding=color, wrench_topic=wrench)
        before = _digest(bag)
        args = ["import", "rosbag", str(bag), "--out", str(root / f"{name}-capture")]
        if wrench:
            args += ["--wrench-topic", wrench]
        assert main(args) == 0
        out[name] = (bag, root / f"{name}-capture", before)
    return out


def _frames(c):
    return [c.pre, *c.views, c.post]


def _tcp_from_camera(original, T_world_cam: np.ndarray) -> np.ndarray:
    """Where the bag's tf puts the gripper at an image stamp: the camera pose carried through the
    constant mount (write_bag takes it from the pre frame and its nearest trajectory row)."""
    tr = original.trajectory
    i = int(np.argmin(np.abs(tr.t - original.pre.t)))
    T_world_tcp = np.eye(4)
    T_world_tcp[:3, :3] = quat_to_matrix(tr.quaternions[i][[1, 2, 3, 0]])
    T_world_tcp[:3, 3] = tr.positions[i]
    T_tcp_cam = np.linalg.inv(T_world_tcp) @ original.pre.T_world_cam
    return T_world_cam @ np.linalg.inv(T_tcp_cam)


def _assert_same_trajectory(original, got, post_shift: float, image_times: list[float]) -> None:
    """The trajectory rows come back at the CSV's precision (6 decimals); rows at an image stamp
    carry the camera's sample (the bag's documented rule); rows after the original post are the
    post hold, where the arm stands still."""
    a, b = original.trajectory, got.trajectory
    n = len(a.t)
    assert np.array_equal(b.t[:n], a.t) and len(b.t) == n + round(post_shift * RATE_HZ)
    at_image = np.isin(np.round(a.t * NS), np.round(np.array(image_times) * NS))
    R_a, R_b = quat_to_matrix(a.quaternions[:, [1, 2, 3, 0]]), quat_to_matrix(b.quaternions[:n, [1, 2, 3, 0]])
    assert np.abs(b.positions[:n][~at_image] - a.positions[~at_image]).max() < 1e-6
    assert np.abs(R_b - R_a)[~at_image].max() < 5e-6  # quaternions with 6 decimals, both ways
    for i in np.nonzero(at_image)[0]:
        frame = next(f for f in _frames(original) if abs(f.t - a.t[i]) < 1e-9)
        assert np.abs(b.positions[i] - _tcp_from_camera(original, frame.T_world_cam)[:3, 3]).max() < 1e-6
    assert np.array_equal(b.gripper[:n], a.gripper)
    assert np.allclose(b.positions[n:], b.positions[n - 1], atol=1e-6) and np.all(b.gripper[n:] == a.gripper[-1])


def _assert_same_capture(original, got, post_shift: float) -> None:
    """Same images (exactly), camera poses (1e-9), intrinsics and times; post is the hold's last image."""
    assert got.pre.K == original.pre.K and len(got.views) == len(original.views)
    for a, b in zip(_frames(original), _frames(got)):
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
        assert np.abs(a.T_world_cam - b.T_world_cam).max() < 1e-9
    assert [v.t for v in got.views] == pytest.approx([v.t for v in original.views], abs=1e-9)
    assert got.pre.t == 0.0 and got.post.t == pytest.approx(original.post.t + post_shift, abs=1e-9)


def _assert_phases(original, got, doc: dict, how: str, post_shift: float) -> None:
    first, last = grasp_interval(original.trajectory)
    tr = original.trajectory
    ph = doc["import"]["phases"]
    assert {v["how"] for v in ph.values()} == {how}
    assert ph["pre"]["t"] == 0.0 and ph["post"]["t"] == pytest.approx(original.post.t + post_shift, abs=1e-9)
    assert ph["grasp"]["t"] == pytest.approx(tr.t[first], abs=1e-9)
    assert ph["release"]["t"] == pytest.approx(tr.t[last + 1], abs=1e-9)
    assert grasp_interval(got.trajectory) == (first, last)
    assert np.abs(got.grasp.point - tr.positions[first]).max() < 1e-6 and got.grasp.source.value == "user"
    assert axis_angle_error_deg(got.grasp.approach, original.grasp.approach) < 10  # the oracle's plan vs the path
    assert np.dot(got.grasp.pull, original.grasp.pull) > 0.9


@pytest.mark.parametrize("name", list(BAGS))
def test_bag_round_trip(name, original, imported):
    bag, out, before = imported[name]
    got = read_capture(out)
    _assert_same_capture(original, got, HOLD_S)
    _assert_same_trajectory(original, got, HOLD_S, [f.t for f in _frames(original)])
    doc = json.loads((out / "config.json").read_text())
    _assert_phases(original, got, doc, "detected", HOLD_S)
    assert _digest(bag) == before  # the import read the bag and changed nothing
    rec = doc["import"]
    assert rec["ros"] == BAGS[name][0] and rec["frames"]["camera"] == "camera_color_optical_frame"
    assert rec["encodings"]["depth"] == [BAGS[name][2]] and rec["encodings"]["color"] == [BAGS[name][3]]
    assert sum(f["size_bytes"] for f in rec["source"]) == sum(p.stat().st_size for p in
                                                               ([bag] if bag.is_file() else bag.iterdir()))
    assert len(rec["images"]["views"]) == len(original.views) and not (out / "gt").exists()
    if BAGS[name][4]:
        assert np.allclose(got.trajectory.force[:len(original.trajectory.t)], original.trajectory.force, atol=1e-12)
    else:
        assert rec["force"] == "not recorded (0)" and not got.trajectory.force.any()


def test_given_phase_times(original, imported, tmp_path):
    """--pre-t .. --post-t (seconds from the bag's start) pick the original pre and post images."""
    bag = imported["ros2-sqlite3-16UC1"][0]
    first, last = grasp_interval(original.trajectory)
    t = original.trajectory.t
    times = {"--pre-t": original.pre.t, "--grasp-t": t[first], "--release-t": t[last + 1], "--post-t": original.post.t}
    args = [a for k, v in times.items() for a in (k, repr(float(HOLD_S + v)))]
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "c"), *args]) == 0
    got = read_capture(tmp_path / "c")
    _assert_same_capture(original, got, 0.0)
    doc = json.loads((tmp_path / "c" / "config.json").read_text())
    _assert_phases(original, got, doc, "given", 0.0)
    assert np.array_equal(got.trajectory.t, original.trajectory.t)


def _joints(model_dir: Path) -> list[dict]:
    doc = json.loads((model_dir / "model.json").read_text())
    return [p["joint"] for p in doc["parts"] if p["moving"] and p["joint"]]


def test_imported_capture_models_to_the_same_joint(small_capture, imported, tmp_path):
    """siam model on the original and on the imported capture: the same joint type and axis."""
    m0, m1 = tmp_path / "original", tmp_path / "imported"
    common = ["--no-figures", "--no-shape"]
    assert main(["model", str(small_capture.capture_dir), "--out", str(m0), *common]) == 0
    assert main(["model", str(imported["ros2-mcap-32FC1"][1]), "--out", str(m1), *common]) == 0
    (a,), (b,) = _joints(m0), _joints(m1)
    assert a["type"] == b["type"] == "prismatic"
    assert axis_angle_error_deg(np.array(a["axis"]), np.array(b["axis"])) < 0.5
    assert b["delta"] == pytest.approx(a["delta"], abs=0.005)


@pytest.mark.parametrize("depth,poses", [("npy", "json"), ("png", "tum"), ("png", "npy")])
def test_folder_round_trip_with_phases_file(depth, poses, original, tmp_path):
    src = write_folder(original, tmp_path / "folder", depth_format=depth, poses_format=poses, phases=True)
    before = _digest(src)
    assert main(["import", "folder", str(src), "--out", str(tmp_path / "c")]) == 0
    got = read_capture(tmp_path / "c")
    _assert_same_capture(original, got, 0.0)
    doc = json.loads((tmp_path / "c" / "config.json").read_text())
    _assert_phases(original, got, doc, "given", 0.0)
    a, b = original.trajectory, got.trajectory
    assert np.array_equal(a.t, b.t) and np.abs(a.positions - b.positions).max() < 1e-6
    assert np.array_equal(a.gripper, b.gripper) and np.array_equal(a.force, b.force)
    assert _digest(src) == before


def test_folder_phases_detected(original, tmp_path):
    """Without phases.json the phases are found: the folder has camera poses only at its images,
    so the sparse views around post read as moving and the first images of the post hold join the
    views (every view is still an original frame)."""
    src = write_folder(original, tmp_path / "folder")
    assert main(["import", "folder", str(src), "--out", str(tmp_path / "c")]) == 0
    got = read_capture(tmp_path / "c")
    doc = json.loads((tmp_path / "c" / "config.json").read_text())
    _assert_phases(original, got, doc, "detected", HOLD_S)
    assert np.array_equal(got.pre.rgb, original.pre.rgb) and np.array_equal(got.post.rgb, original.post.rgb)
    for v in got.views:
        assert any(np.array_equal(v.rgb, f.rgb) and np.abs(v.T_world_cam - f.T_world_cam).max() < 1e-9
                   for f in _frames(original))
    assert {round(v.t, 6) for v in original.views} <= {round(v.t, 6) for v in got.views}


# --- bad inputs: exit 2, the problem named, nothing written, the input unchanged ----------------


def _drop(topic: str):
    return lambda msgs: [m for m in msgs if m.topic != topic]


def _crop_depth(msgs):
    for m in msgs:
        if m.topic == TOPICS["depth"]:
            m.msg = replace(m.msg, height=100, data=m.msg.data[: 100 * m.msg.step].copy())
    return msgs


def _never_close(msgs):
    for m in msgs:
        if m.topic == TOPICS["joints"]:
            m.msg = replace(m.msg, position=np.zeros(1))
    return msgs


def _swap_stamps(topic: str, i: int):
    def change(msgs):
        mine = [m for m in msgs if m.topic == topic]
        a, b = mine[i].msg, mine[i + 1].msg
        if topic == "/tf":
            ta, tb = a.transforms[0], b.transforms[0]
            a.transforms[0], b.transforms[0] = replace(ta, header=tb.header), replace(tb, header=ta.header)
        else:
            mine[i].msg, mine[i + 1].msg = replace(a, header=b.header), replace(b, header=a.header)
        return msgs
    return change


def _encoding(enc: str):
    def change(msgs):
        for m in msgs:
            if m.topic == TOPICS["color"]:
                m.msg = replace(m.msg, encoding=enc)
        return msgs
    return change


BROKEN = {
    "missing topic": (_drop(TOPICS["joints"]), ["topic /joint_states", "is not in the bag", "/camera/color/image_raw ("]),
    "no tf path": (_drop("/tf_static"), ["no tf path", "'camera_color_optical_frame'", "'link_base'", "link_eef"]),
    "image sizes": (_crop_depth, [TOPICS["depth"], "160x100", "160x120", TOPICS["info"]]),
    "gripper never closes": (_never_close, ["/joint_states drive_joint", "never closes"]),
    "unsorted images": (_swap_stamps(TOPICS["color"], 5), [TOPICS["color"], "stamps out of order", "message 6"]),
    "unsorted tf": (_swap_stamps("/tf", 40), ["/tf", "stamps out of order", "'link_base' -> 'link_eef'"]),
    "encoding": (_encoding("mono8"), [TOPICS["color"], "unsupported encoding 'mono8'", "rgb8"]),
}


def _refused(args: list[str], source: Path, out: Path, capsys, needles: list[str]) -> str:
    before = _digest(source)
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not out.exists() and not any(p.name.startswith(f".{out.name}.") for p in out.parent.iterdir())
    assert _digest(source) == before
    return err


@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_bag_is_refused(case, original, tmp_path, capsys):
    change, needles = BROKEN[case]
    bag = write_messages(change(bag_messages(original, hold_s=0.5)), tmp_path / "bag")
    _refused(["import", "rosbag", str(bag)], bag, tmp_path / "capture", capsys, needles)


def test_not_a_bag_is_refused(tmp_path, capsys):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all\n" * 10)
    _refused(["import", "rosbag", str(junk)], junk, tmp_path / "c", capsys, [str(junk), "not a readable bag"])
    folder = tmp_path / "folder"
    folder.mkdir()
    (folder / "data.db3").write_bytes(b"SQLite format 3\0" + b"\0" * 100)
    _refused(["import", "rosbag", str(folder)], folder, tmp_path / "c", capsys, ["metadata.yaml", "not a bag"])
    _refused(["import", "rosbag", str(folder / "data.db3")], folder, tmp_path / "c", capsys, ["not a readable bag"])
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    _refused(["import", "rosbag", str(text)], text, tmp_path / "c", capsys, ["not a bag", ".txt"])


def test_wrong_message_type_and_missing_joint(imported, tmp_path, capsys):
    bag = imported["ros1-32FC1"][0]
    _refused(["import", "rosbag", str(bag), "--joint-topic", "/tf"], bag, tmp_path / "c", capsys,
             ["topic /tf: expected sensor_msgs/msg/JointState, got tf2_msgs/msg/TFMessage"])
    _refused(["import", "rosbag", str(bag), "--gripper-joint", "finger_joint"], bag, tmp_path / "c", capsys,
             ["'finger_joint'", "drive_joint"])
    _refused(["import", "rosbag", str(bag), "--gripper-frame", "tool0"], bag, tmp_path / "c", capsys,
             ["'tool0'", "--gripper-frame", "'link_base'"])


def test_existing_out_is_refused_unless_overwrite(imported, tmp_path, capsys):
    bag, done, _ = imported["ros2-sqlite3-16UC1"]
    out = tmp_path / "c"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    assert main(["import", "rosbag", str(bag), "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err and (out / "mine.txt").read_text() == "keep"
    assert main(["import", "rosbag", str(bag), "--out", str(out), "--overwrite"]) == 2
    assert (out / "mine.txt").read_text() == "keep"
    assert main(["import", "rosbag", str(bag), "--out", str(done), "--overwrite"]) == 0
    assert main(["import", "rosbag", str(bag), "--out", str(bag)]) == 2  # never into the input


def test_import_needs_a_known_name(capsys):
    assert main(["import"]) == 2
    assert "import: expected one of rosbag, folder, got nothing" in capsys.readouterr().err
    assert main(["import", "zip"]) == 2
    assert "got zip" in capsys.readouterr().err


def _break_folder(name: str, src: Path) -> None:
    if name == "missing trajectory":
        (src / "trajectory.csv").unlink()
    elif name == "depth size":
        from PIL import Image as PILImage
        PILImage.fromarray(np.zeros((100, 160), np.uint16)).save(src / "depth" / "view_000.png")
    elif name == "unsorted images":
        lines = (src / "images.csv").read_text().splitlines()
        lines[3], lines[4] = lines[4], lines[3]
        (src / "images.csv").write_text("\n".join(lines) + "\n")
    elif name == "gripper never closes":
        lines = (src / "trajectory.csv").read_text().splitlines()
        rows = [r.split(",") for r in lines[1:]]
        (src / "trajectory.csv").write_text("\n".join([lines[0]] + [",".join(r[:8] + ["0.0"] + r[9:]) for r in rows]))


    elif name == "short row":
        with open(src / "images.csv", "a") as f:
            f.write("99.0,rgb/post.png\n")
    elif name == "poses count":
        lines = (src / "poses.txt").read_text().splitlines()
        (src / "poses.txt").write_text("\n".join(lines[:-1]) + "\n")
    elif name == "poses time":
        lines = (src / "poses.txt").read_text().splitlines()
        t, *rest = lines[5].split()
        lines[5] = " ".join([repr(float(t) + 0.01), *rest])
        (src / "poses.txt").write_text("\n".join(lines) + "\n")


FOLDER_BROKEN = {
    "short row": ["images.csv", "expected 3 fields t,rgb,depth, got 2"],
    "poses count": ["poses.txt", "expected one pose per row of images.csv"],
    "poses time": ["poses.txt", "pose 5", "is not that of images.csv row 5"],
    "missing trajectory": ["trajectory.csv", "file is missing"],
    "depth size": ["depth/view_000.png", "160x100", "160x120"],
    "unsorted images": ["images.csv", "stamps out of order"],
    "gripper never closes": ["trajectory.csv gripper", "never closes"],
}


@pytest.mark.parametrize("case", list(FOLDER_BROKEN))
def test_broken_folder_is_refused(case, original, tmp_path, capsys):
    src = write_folder(original, tmp_path / "folder", hold_s=0.5)
    _break_folder(case, src)
    _refused(["import", "folder", str(src)], src, tmp_path / "c", capsys, FOLDER_BROKEN[case])


@pytest.mark.parametrize("name", ["rosbag", "folder"])
def test_every_import_flag_has_its_own_help(name):
    from siam.cli import IMPORTERS
    from siam.cli_help import options

    rows = options(IMPORTERS[name])
    assert rows and [r[0] for r in rows if not r[3]] == []
    docs = [r[3] for r in rows]
    assert not {d for d in docs if docs.count(d) > 1}


# --- the tf buffer ------------------------------------------------------------------------------


def _rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([0.0, 0.0, np.sin(a / 2), np.cos(a / 2)])  # x y z w


def test_tf_buffer_interpolates_and_chains():
    from siam.errors import InvalidInputError
    from siam.ingest.tf import TfBuffer

    tf = TfBuffer(tolerance_ns=10)
    tf.add("base", "eef", 0, (0, 0, 0), _rot_z(0), False, "/tf")
    tf.add("base", "eef", 1000, (1, 0, 0), _rot_z(90), False, "/tf")
    tf.add("eef", "cam", 0, (0, 1, 0), _rot_z(0), True, "/tf_static")
    T = tf.lookup("base", "cam", [500])[0]
    c, s = np.cos(np.radians(45)), np.sin(np.radians(45))
    assert np.allclose(T[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-12)  # slerp halfway: 45 degrees
    assert np.allclose(T[:3, 3], [0.5 - s, c, 0], atol=1e-12)  # eef halfway, cam 1 m along its rotated y
    assert np.allclose(tf.lookup("cam", "base", [500])[0], np.linalg.inv(T), atol=1e-12)
    assert np.allclose(tf.lookup("base", "eef", [1005])[0][:3, 3], [1, 0, 0])  # within the tolerance: the last sample
    with pytest.raises(InvalidInputError, match="edge 'base' -> 'eef' has samples from 0 to 1000 ns"):
        tf.lookup("base", "cam", [1011])
    with pytest.raises(InvalidInputError, match="no tf path from frame 'cam' to frame 'world'"):
        tf.lookup("world", "cam", [0])
    with pytest.raises(InvalidInputError, match="frame 'cam' has two parents, 'eef' and 'base'"):
        tf.add("base", "cam", 0, (0, 0, 0), _rot_z(0), True, "/tf_static")
    with pytest.raises(InvalidInputError, match="stamps out of order"):
        tf.add("base", "eef", 999, (0, 0, 0), _rot_z(0), False, "/tf")


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "bgra8"])
def test_colour_encodings_decode_to_rgb(encoding):
    from siam.ingest.bagwrite import _Builder
    from siam.ingest.rosbag import decode_color

    rgb = np.random.default_rng(0).integers(0, 256, (4, 5, 3), dtype=np.uint8)
    order = [0, 1, 2] if encoding.startswith("rgb") else [2, 1, 0]
    pixels = rgb[..., order]
    if encoding.endswith("a8"):
        pixels = np.concatenate([pixels, np.full((4, 5, 1), 7, np.uint8)], axis=2)
    msg = _Builder(2).image(0, pixels, encoding)
    assert np.array_equal(decode_color(msg, "/c"), rgb)


def test_big_endian_and_invalid_depth():
    from siam.ingest.bagwrite import _Builder
    from siam.ingest.rosbag import decode_depth

    mm = np.array([[0, 1, 1500], [65535, 2, 3]], dtype=">u2")
    msg = replace(_Builder(1).image(0, mm, "16UC1"), is_bigendian=1)
    assert np.array_equal(decode_depth(msg, "/d"), mm.astype(np.float32) * np.float32(0.001))
    metres = np.array([[np.nan, -1.0, 0.5], [np.inf, 0.0, 2.0]], dtype="<f4")
    assert np.array_equal(decode_depth(_Builder(2).image(0, metres, "32FC1"), "/d"),
                          np.array([[0, 0, 0.5], [0, 0, 2.0]], np.float32))


def test_export_bag_command(small_capture, original, tmp_path, capsys):
    """siam export-bag writes a new bag (never over an existing path) that imports back."""
    bag = tmp_path / "exported.bag"
    assert main(["export-bag", str(small_capture.capture_dir), "--out", str(bag), "--ros", "1"]) == 0
    before = _digest(bag)
    assert main(["export-bag", str(small_capture.capture_dir), "--out", str(bag), "--ros", "1"]) == 2
    assert "exists already" in capsys.readouterr().err and _digest(bag) == before
    assert main(["export-bag", str(small_capture.capture_dir), "--out", str(tmp_path / "b2"), "--ros", "1"]) == 2
    assert not (tmp_path / "b2").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["exported.bag"]
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "c")]) == 0
    _assert_same_capture(original, read_capture(tmp_path / "c"), HOLD_S)
