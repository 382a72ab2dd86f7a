"""Write a capture as a real ROS 1 or ROS 2 bag: what an xArm with a wrist RealSense would record.

Topics (the RealSense ROS wrapper's and the xArm ROS packages' names, as ``siam import rosbag``
expects by default): ``/camera/color/image_raw`` (rgb8 or bgr8), ``/camera/aligned_depth_to_color/
image_raw`` (16UC1 mm, or 32FC1 m with NaN for invalid), ``/camera/color/camera_info``,
``/joint_states`` (the gripper's ``drive_joint``, 0.0 open .. 0.85 closed), ``/tf`` and
``/tf_static``. The tf tree::

    link_base -> link_eef (/tf)     link_eef -> link_tcp (/tf_static: the gripper, 0.172 m along z)
    link_eef -> camera_link -> camera_color_optical_frame (/tf_static: the hand-eye mount)

The mount is constant: taken from the pre frame's camera pose and the trajectory row nearest to
it. ``link_base -> link_eef`` is sampled at every trajectory stamp (from the trajectory) and at
every image stamp (from the camera pose), so both come back exactly at their stamps; where a
trajectory stamp coincides with an image stamp, the camera's sample is written (a tf edge holds
one sample per stamp). The pre frame is repeated (same image, same pose) at ``rate_hz`` for
``hold_s`` before it, and the post frame for ``hold_s`` after it, as a robot holds still while it
looks; the gripper state is published at those stamps too. Header stamps are the bag's log times.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import tyro
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from siam.capture import read_capture
from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.ingest.phases import NS
from siam.ingest.tf import matrix_to_quat, quat_to_matrix, ros_typestore
from siam.types import Capture, RGBDFrame

BASE, EEF, TCP, CAMERA_LINK, OPTICAL = "link_base", "link_eef", "link_tcp", "camera_link", "camera_color_optical_frame"
GRIPPER_JOINT, GRIPPER_OPEN, GRIPPER_CLOSED = "drive_joint", 0.0, 0.85
TOPICS = {"color": "/camera/color/image_raw", "depth": "/camera/aligned_depth_to_color/image_raw",
          "info": "/camera/color/camera_info", "joints": "/joint_states"}
T_EEF_TCP = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.172], [0, 0, 0, 1]], dtype=np.float64)
# camera_link (x forward, y left, z up) -> the optical frame (x right, y down, z forward)
T_LINK_OPTICAL = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)
START_NS = 1_700_000_000 * NS


@dataclass
class Message:
    """One message of a bag before serialisation (tests may change or drop some)."""

    topic: str
    msgtype: str
    log_ns: int
    msg: object


class _Builder:
    """Message objects of one ROS version's typestore."""

    def __init__(self, ros: int) -> None:
        self.ros = ros
        self.store = ros_typestore(ros)
        self.T = self.store.types

    def header(self, stamp: int, frame_id: str):
        t = self.T["builtin_interfaces/msg/Time"](sec=stamp // NS, nanosec=stamp % NS)
        extra = {"seq": 0} if self.ros == 1 else {}
        return self.T["std_msgs/msg/Header"](**extra, stamp=t, frame_id=frame_id)

    def transform(self, stamp: int, parent: str, child: str, T: np.ndarray):
        q = matrix_to_quat(T[:3, :3])
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp, parent), child_frame_id=child,
            transform=self.T["geometry_msgs/msg/Transform"](
                translation=self.T["geometry_msgs/msg/Vector3"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
                rotation=self.T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))

    def tf(self, transforms: list):
        return self.T["tf2_msgs/msg/TFMessage"](transforms=transforms)

    def image(self, stamp: int, pixels: np.ndarray, encoding: str):
        h, w = pixels.shape[:2]
        data = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
        return self.T["sensor_msgs/msg/Image"](header=self.header(stamp, OPTICAL), height=h, width=w, encoding=encoding,
                                               is_bigendian=0, step=len(data) // h, data=data)

    def camera_info(self, stamp: int, frame: RGBDFrame):
        K = frame.K
        P = np.hstack([K.matrix, np.zeros((3, 1))]).reshape(-1)
        names = ("D", "K", "R", "P") if self.ros == 1 else ("d", "k", "r", "p")
        arrays = dict(zip(names, (np.zeros(5), K.matrix.reshape(-1), np.eye(3).reshape(-1), P)))
        roi = self.T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return self.T["sensor_msgs/msg/CameraInfo"](header=self.header(stamp, OPTICAL), height=K.height, width=K.width,
                                                    distortion_model="plumb_bob", **arrays, binning_x=0, binning_y=0,
                                                    roi=roi)

    def joint_state(self, stamp: int, position: float):
        return self.T["sensor_msgs/msg/JointState"](header=self.header(stamp, ""), name=[GRIPPER_JOINT],
                                                    position=np.array([position]), velocity=np.zeros(0),
                                                    effort=np.zeros(0))

    def wrench(self, stamp: int, force: float):
        v = self.T["geometry_msgs/msg/Vector3"]
        return self.T["geometry_msgs/msg/WrenchStamped"](
            header=self.header(stamp, TCP), wrench=self.T["geometry_msgs/msg/Wrench"](force=v(x=force, y=0.0, z=0.0),
                                                                                      torque=v(x=0.0, y=0.0, z=0.0)))


def _pose(position: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(np.asarray(q_wxyz, float)[[1, 2, 3, 0]])
    T[:3, 3] = position
    return T


def _held_frames(capture: Capture, hold_s: float, rate_hz: float) -> list[RGBDFrame]:
    """Every image of the bag in time order: pre repeated before it, views, post repeated after it."""
    n = int(round(hold_s * rate_hz))
    before = [RGBDFrame(capture.pre.rgb, capture.pre.depth, capture.pre.T_world_cam, capture.pre.K,
                        capture.pre.t - k / rate_hz) for k in range(n, 0, -1)]
    after = [RGBDFrame(capture.post.rgb, capture.post.depth, capture.post.T_world_cam, capture.post.K,
                       capture.post.t + k / rate_hz) for k in range(1, n + 1)]
    frames = before + [capture.pre, *capture.views, capture.post] + after
    if any(b.t <= a.t for a, b in zip(frames, frames[1:])):
        raise InvalidInputError("write_bag: expected the capture's frames in time order (pre, views, post)")
    return frames


def _depth_pixels(depth: np.ndarray, encoding: str) -> np.ndarray:
    if encoding == "16UC1":
        return np.round(depth / 0.001).astype("<u2")
    return np.where(depth > 0, depth, np.nan).astype("<f4")  # the RealSense driver's 32FC1 marks no reading NaN


def _mount(capture: Capture) -> np.ndarray:
    """``T_eef_cam``: the camera in the flange frame, from the pre frame and the nearest trajectory row."""
    tr = capture.trajectory
    i = int(np.argmin(np.abs(tr.t - capture.pre.t)))
    T_world_tcp = _pose(tr.positions[i], tr.quaternions[i])
    return T_EEF_TCP @ np.linalg.inv(T_world_tcp) @ capture.pre.T_world_cam


def bag_messages(capture: Capture, ros: Literal[1, 2] = 2, depth_encoding: Literal["16UC1", "32FC1"] = "16UC1",
                 hold_s: float = 1.0, rate_hz: float = 30.0, color_encoding: Literal["rgb8", "bgr8"] = "rgb8",
                 wrench_topic: str | None = None, start_ns: int = START_NS) -> list[Message]:
    """The messages of the bag :func:`write_bag` writes, in log-time order (see the module docstring)."""
    if capture.trajectory is None:
        raise InvalidInputError("write_bag: the capture has no end-effector trajectory to publish")
    b, tr = _Builder(ros), capture.trajectory
    frames = _held_frames(capture, hold_s, rate_hz)
    t0 = start_ns + int(round(hold_s * NS))

    def stamp(t: float) -> int:
        return t0 + int(round(t * NS))

    T_eef_cam = _mount(capture)
    msgs = [Message("/tf_static", "tf2_msgs/msg/TFMessage", start_ns, b.tf([
        b.transform(start_ns, EEF, TCP, T_EEF_TCP), b.transform(start_ns, EEF, CAMERA_LINK, T_eef_cam @ np.linalg.inv(
            T_LINK_OPTICAL)), b.transform(start_ns, CAMERA_LINK, OPTICAL, T_LINK_OPTICAL)]))]
    flange = {stamp(t): _pose(p, q) @ np.linalg.inv(T_EEF_TCP) for t, p, q in zip(tr.t, tr.positions, tr.quaternions)}
    flange |= {stamp(f.t): f.T_world_cam @ np.linalg.inv(T_eef_cam) for f in frames}  # the camera's sample wins
    msgs += [Message("/tf", "tf2_msgs/msg/TFMessage", s, b.tf([b.transform(s, BASE, EEF, T)]))
             for s, T in sorted(flange.items())]
    for f in frames:
        s = stamp(f.t)
        rgb = f.rgb if color_encoding == "rgb8" else f.rgb[..., ::-1]
        msgs += [Message(TOPICS["color"], "sensor_msgs/msg/Image", s, b.image(s, rgb, color_encoding)),
                 Message(TOPICS["depth"], "sensor_msgs/msg/Image", s,
                         b.image(s, _depth_pixels(f.depth, depth_encoding), depth_encoding)),
                 Message(TOPICS["info"], "sensor_msgs/msg/CameraInfo", s, b.camera_info(s, f))]
    held = [(f.t, tr.gripper[0] if f.t < capture.pre.t else tr.gripper[-1], 0.0) for f in frames
            if f.t < capture.pre.t or f.t > capture.post.t]
    for t, g, force in sorted([*zip(tr.t, tr.gripper, tr.force), *held]):
        s = stamp(t)
        msgs.append(Message(TOPICS["joints"], "sensor_msgs/msg/JointState", s,
                            b.joint_state(s, GRIPPER_OPEN + g * (GRIPPER_CLOSED - GRIPPER_OPEN))))
        if wrench_topic is not None:
            msgs.append(Message(wrench_topic, "geometry_msgs/msg/WrenchStamped", s, b.wrench(s, float(force))))
    return sorted(msgs, key=lambda m: m.log_ns)


def write_messages(messages: list[Message], path: Path, ros: Literal[1, 2] = 2,
                   storage: Literal["sqlite3", "mcap"] = "sqlite3") -> Path:
    """Serialise ``messages`` into a new bag at ``path`` (a .bag file for ROS 1, a bag folder for ROS 2).

    Raises:
        InvalidInputError: ``path`` exists already (a bag is never overwritten).
    """
    path = Path(path)
    if path.exists():
        raise InvalidInputError(f"{path}: exists already; write_bag writes a new bag only")
    store = ros_typestore(ros)
    if ros == 1:
        writer = Writer1(path)
        serialize = store.serialize_ros1
    else:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
        serialize = store.serialize_cdr
    with writer:
        conns = {}
        for m in messages:
            if m.topic not in conns:
                extra = {"latching": 1} if ros == 1 and m.topic == "/tf_static" else {}
                conns[m.topic] = writer.add_connection(m.topic, m.msgtype, typestore=store, **extra)
            writer.write(conns[m.topic], m.log_ns, serialize(m.msg, m.msgtype))
    return path


def write_bag(capture: Capture, path: Path, ros: Literal[1, 2] = 2, storage: Literal["sqlite3", "mcap"] = "sqlite3",
              depth_encoding: Literal["16UC1", "32FC1"] = "16UC1", hold_s: float = 1.0, rate_hz: float = 30.0,
              color_encoding: Literal["rgb8", "bgr8"] = "rgb8", wrench_topic: str | None = None) -> Path:
    """Write ``capture`` as a new ROS ``ros`` bag at ``path`` (see the module docstring for its
    topics, frames and timing); ``storage`` applies to ROS 2. Returns ``path``."""
    messages = bag_messages(capture, ros, depth_encoding, hold_s, rate_hz, color_encoding, wrench_topic)
    return write_messages(messages, path, ros, storage)


@dataclass(frozen=True)
class ExportBagConfig:
    """Write a capture folder as a ROS bag, as an xArm with a wrist RealSense records one (docs/import.md)."""

    capture: tyro.conf.Positional[Path]
    """Capture folder to read (only read)."""
    out: Path
    """The bag to create: a ROS 2 bag folder, or a ROS 1 .bag file; an existing path is never replaced."""
    ros: Literal[1, 2] = 2
    """ROS version of the bag."""
    storage: Literal["sqlite3", "mcap"] = "sqlite3"
    """ROS 2 storage format."""
    depth_encoding: Literal["16UC1", "32FC1"] = "16UC1"
    """Depth images in millimetres (16UC1) or metres with NaN for no reading (32FC1)."""
    hold_s: float = 1.0
    """Seconds the pre frame is repeated before it, and the post frame after it."""
    rate_hz: float = 30.0
    """Image rate of those repetitions."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"rate_hz"})

    def __post_init__(self) -> None:
        is_bag_file = Path(self.out).suffix == ".bag"
        extra = [] if is_bag_file == (self.ros == 1) else [
            f"--out: a ROS 1 bag is a .bag file and a ROS 2 bag a folder without that suffix; got {self.out} "
            f"with --ros {self.ros}"]
        check_config(self, extra)


def export_bag(cfg: ExportBagConfig) -> Path:
    """``siam export-bag``: the capture written as a new bag at ``cfg.out``, all or nothing (built
    in a temporary folder beside it, then renamed into place).

    Raises:
        InvalidInputError: ``--out`` exists, or the capture is invalid or has no trajectory.
    """
    out = Path(cfg.out)
    if out.exists():
        raise InvalidInputError(f"--out {out}: exists already; export-bag writes a new bag and never replaces one")
    capture = read_capture(cfg.capture)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        write_bag(capture, tmp / out.name, cfg.ros, cfg.storage, cfg.depth_encoding, cfg.hold_s, cfg.rate_hz)
        if out.exists():
            raise InvalidInputError(f"--out {out}: appeared while the bag was written; it is left as it is")
        (tmp / out.name).rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
