"""``siam import rosbag``: a ROS 1 or ROS 2 recording of one interaction made into a capture folder.

Read with ``rosbags`` (no ROS install): colour and aligned depth ``sensor_msgs/Image``, the colour
``sensor_msgs/CameraInfo``, ``/tf`` and ``/tf_static``, the gripper's ``sensor_msgs/JointState``
and optionally a ``geometry_msgs/WrenchStamped``. Every time is a header stamp. The defaults are
the topics and frames of the RealSense ROS wrapper and the xArm ROS packages; docs/import.md
describes them and how the phases are found.
"""

from __future__ import annotations

import sqlite3
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import tyro
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error

from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.ingest.assemble import (
    GripperPath,
    Image,
    ImportResult,
    build_capture,
    check_sorted,
    describe_source,
    frame_record,
    pair_nearest,
    write_import,
)
from siam.ingest.phases import NS, PhaseConfig, choose_views, find_phases
from siam.ingest.tf import TfBuffer, ros_typestore
from siam.outputs import check_output_folder
from siam.types import CameraIntrinsics

# What a damaged or foreign file raises inside rosbags (the errors of siam's own checks pass through).
READ_ERRORS = (AnyReaderError, Reader1Error, Reader2Error, OSError, sqlite3.DatabaseError, struct.error, UnicodeDecodeError)
COLOR_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}
DEPTH_ENCODINGS = {"16UC1": (np.uint16, 0.001), "32FC1": (np.float32, 1.0)}  # dtype, metres per unit
FLAGS = {"color": "--color-topic", "depth": "--depth-topic", "info": "--info-topic", "joints": "--joint-topic",
         "wrench": "--wrench-topic"}
TYPES = {"color": "sensor_msgs/msg/Image", "depth": "sensor_msgs/msg/Image", "info": "sensor_msgs/msg/CameraInfo",
         "joints": "sensor_msgs/msg/JointState", "wrench": "geometry_msgs/msg/WrenchStamped"}


@dataclass(frozen=True)
class RosbagImportConfig:
    """Import a ROS 1 (.bag) or ROS 2 (folder, .db3, .mcap) recording of one interaction as a capture folder."""

    bag: tyro.conf.Positional[Path]
    """The recording: a ROS 1 .bag file, a ROS 2 bag folder (metadata.yaml), or a .db3 or .mcap file."""
    out: Path
    """Capture folder to create."""
    overwrite: bool = False
    """Replace ``--out`` when it is a capture folder siam wrote."""
    color_topic: str = "/camera/color/image_raw"
    """Colour images (sensor_msgs/Image: rgb8, bgr8, rgba8 or bgra8)."""
    depth_topic: str = "/camera/aligned_depth_to_color/image_raw"
    """Depth registered to the colour images (sensor_msgs/Image: 16UC1 millimetres or 32FC1 metres)."""
    info_topic: str = "/camera/color/camera_info"
    """The colour camera's sensor_msgs/CameraInfo (K gives the intrinsics)."""
    joint_topic: str = "/joint_states"
    """sensor_msgs/JointState with the gripper joint; the trajectory has a row at each of its stamps."""
    wrench_topic: str | None = None
    """Optional geometry_msgs/WrenchStamped: its force magnitude fills the trajectory's force column
    (0 and "not recorded" without it; siam's modelling does not use force)."""
    base_frame: str = "link_base"
    """The robot base frame: the capture's world frame."""
    gripper_frame: str = "link_tcp"
    """The gripper (tool centre point) frame whose path is the trajectory."""
    camera_frame: str | None = None
    """The camera's optical frame (OpenCV: x right, y down, z forward); default: the colour images' frame_id."""
    gripper_joint: str = "drive_joint"
    """The gripper's joint in the JointState messages."""
    gripper_open: float = 0.0
    """Joint position of the open gripper."""
    gripper_closed: float = 0.85
    """Joint position of the closed gripper."""
    views: int = 8
    """At most this many views between pre and post (evenly spaced in time when there are more)."""
    pre_t: float | None = None
    """Pre observation time, seconds from the bag's start (default: detected)."""
    grasp_t: float | None = None
    """Time the gripper closed, seconds from the bag's start (default: detected)."""
    release_t: float | None = None
    """Time the gripper opened, seconds from the bag's start (default: detected)."""
    post_t: float | None = None
    """Post observation time, seconds from the bag's start (default: detected)."""
    pair_tolerance_s: float = 0.02
    """A colour image's depth image is the one with the nearest stamp, at most this far."""
    tf_tolerance_s: float = 0.05
    """A transform may be read this far beyond its edge's first or last sample, never farther."""
    accept_distortion: bool = False
    """Accept a CameraInfo with non-zero distortion (siam models a pinhole camera; the distortion
    is recorded in config.json and otherwise ignored)."""
    robot: str = "robot arm (imported from a ROS bag)"
    """Robot name recorded in capture.json."""
    object_name: str = "unknown"
    """Object name recorded in capture.json."""
    phases: PhaseConfig = field(default_factory=PhaseConfig)
    """How the phases are found when not given."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"views", "pair_tolerance_s"})
    SIGNED: ClassVar[frozenset[str]] = frozenset({"gripper_open", "gripper_closed", "pre_t", "grasp_t", "release_t",
                                                  "post_t"})

    def __post_init__(self) -> None:
        extra = [] if self.gripper_open != self.gripper_closed else [
            f"--gripper-open, --gripper-closed: expected two different positions, got {self.gripper_open} twice"]
        check_config(self, extra)


@dataclass
class _Stream:
    """Header stamps (ns), log times and frame ids of one image topic."""

    stamps: list[int] = field(default_factory=list)
    log_ns: list[int] = field(default_factory=list)
    shape: set = field(default_factory=set)  # (height, width, encoding)
    frame_ids: set = field(default_factory=set)


@dataclass
class _Small:
    """The small topics of a bag, read in one pass."""

    tf: TfBuffer
    info: list = field(default_factory=list)
    joint_ns: list[int] = field(default_factory=list)
    joint_pos: list[float] = field(default_factory=list)
    joint_names: set = field(default_factory=set)
    wrench_ns: list[int] = field(default_factory=list)
    wrench: list[float] = field(default_factory=list)


def stamp_ns(header) -> int:
    return int(header.stamp.sec) * NS + int(header.stamp.nanosec)


def bag_files(bag: Path) -> list[Path]:
    """The files of a recording.

    Raises:
        InvalidInputError: the path is missing or is not a bag.
    """
    if not bag.exists():
        raise InvalidInputError(f"{bag}: bag does not exist")
    if bag.is_dir():
        if not (bag / "metadata.yaml").is_file():
            raise InvalidInputError(f"{bag}: not a bag: a ROS 2 bag folder holds metadata.yaml, this one does not")
        return sorted(p for p in bag.rglob("*") if p.is_file())
    if bag.suffix not in (".bag", ".db3", ".mcap"):
        raise InvalidInputError(f"{bag}: not a bag: expected a ROS 1 .bag file, a ROS 2 bag folder (metadata.yaml) or "
                                f"a .db3 or .mcap file, got a {bag.suffix or 'suffix-less'} file")
    return [bag]


def _connections(reader: AnyReader, cfg: RosbagImportConfig) -> dict[str, list]:
    """The connections of each topic siam reads.

    Raises:
        InvalidInputError: a topic is missing or has another message type (listing the bag's topics).
    """
    by_topic: dict[str, list] = {}
    for c in reader.connections:
        by_topic.setdefault(c.topic, []).append(c)
    listing = ", ".join(f"{t} ({cs[0].msgtype})" for t, cs in sorted(by_topic.items())) or "none"
    wanted = {"color": cfg.color_topic, "depth": cfg.depth_topic, "info": cfg.info_topic, "joints": cfg.joint_topic}
    if cfg.wrench_topic is not None:
        wanted["wrench"] = cfg.wrench_topic
    problems = []
    for key, topic in wanted.items():
        if topic not in by_topic:
            problems.append(f"topic {topic} ({FLAGS[key]}, {TYPES[key]}) is not in the bag")
        elif by_topic[topic][0].msgtype != TYPES[key]:
            problems.append(f"topic {topic}: expected {TYPES[key]}, got {by_topic[topic][0].msgtype}")
    if "/tf" not in by_topic and "/tf_static" not in by_topic:
        problems.append("topics /tf and /tf_static (tf2_msgs/TFMessage) are not in the bag")
    if problems:
        raise InvalidInputError(f"{cfg.bag}: " + "; ".join(problems) + f". The bag's topics: {listing}")
    conns = {key: by_topic[topic] for key, topic in wanted.items()}
    conns["tf"] = by_topic.get("/tf", []) + by_topic.get("/tf_static", [])
    return conns


def _read_small(reader: AnyReader, conns: dict[str, list], cfg: RosbagImportConfig) -> _Small:
    """One pass over tf, camera info, joint states and the wrench."""
    small = _Small(TfBuffer(int(cfg.tf_tolerance_s * NS)))
    wanted = conns["tf"] + conns["info"] + conns["joints"] + conns.get("wrench", [])
    for conn, _, raw in reader.messages(connections=wanted):
        msg = reader.deserialize(raw, conn.msgtype)
        if conn.topic in ("/tf", "/tf_static"):
            for tr in msg.transforms:
                tt, q = tr.transform.translation, tr.transform.rotation
                small.tf.add(tr.header.frame_id, tr.child_frame_id, stamp_ns(tr.header), (tt.x, tt.y, tt.z),
                             (q.x, q.y, q.z, q.w), conn.topic == "/tf_static", conn.topic)
        elif conn.topic == cfg.info_topic:
            small.info.append(msg)
        elif conn.topic == cfg.joint_topic:
            small.joint_names.update(msg.name)
            if cfg.gripper_joint in msg.name:
                i = list(msg.name).index(cfg.gripper_joint)
                if i >= len(msg.position):
                    raise InvalidInputError(f"{conn.topic}: message at {stamp_ns(msg.header)} ns names {len(msg.name)} "
                                            f"joints but holds {len(msg.position)} positions")
                small.joint_ns.append(stamp_ns(msg.header))
                small.joint_pos.append(float(msg.position[i]))
        else:
            f = msg.wrench.force
            small.wrench_ns.append(stamp_ns(msg.header))
            small.wrench.append(float(np.linalg.norm([f.x, f.y, f.z])))
    return small


def _read_streams(reader: AnyReader, conns: dict[str, list], cfg: RosbagImportConfig) -> dict[str, _Stream]:
    """Stamps, sizes and frame ids of the colour and depth images (their pixels are read later)."""
    streams = {cfg.color_topic: _Stream(), cfg.depth_topic: _Stream()}
    for conn, log_ns, raw in reader.messages(connections=conns["color"] + conns["depth"]):
        msg = reader.deserialize(raw, conn.msgtype)
        s = streams[conn.topic]
        s.stamps.append(stamp_ns(msg.header))
        s.log_ns.append(log_ns)
        s.shape.add((int(msg.height), int(msg.width), msg.encoding))
        s.frame_ids.add(msg.header.frame_id.lstrip("/"))
    for topic, s in streams.items():
        check_sorted(np.asarray(s.stamps, np.int64), topic)
    return streams


def _intrinsics(small: _Small, streams: dict[str, _Stream], cfg: RosbagImportConfig) -> tuple[CameraIntrinsics, dict]:
    """The intrinsics from the camera info, checked against the images' sizes and encodings.

    Raises:
        InvalidInputError: listing every mismatch (sizes, encodings, changing camera info, distortion).
    """
    info = small.info
    problems = []
    if not info:
        raise InvalidInputError(f"{cfg.info_topic}: no sensor_msgs/CameraInfo message in the bag")
    first = info[0]
    K = np.asarray(getattr(first, "k", getattr(first, "K", None)), float).reshape(3, 3)
    D = np.asarray(getattr(first, "d", getattr(first, "D", [])), float)
    sizes = {(int(m.height), int(m.width)) for m in info}
    if any(not np.allclose(np.asarray(getattr(m, "k", getattr(m, "K", None)), float).reshape(3, 3), K) for m in info) \
            or len(sizes) > 1:
        problems.append(f"{cfg.info_topic}: the camera info changes during the recording (sizes {sorted(sizes)})")
    h, w = int(first.height), int(first.width)
    for topic, allowed in ((cfg.color_topic, COLOR_ENCODINGS), (cfg.depth_topic, DEPTH_ENCODINGS)):
        s = streams[topic]
        if not s.stamps:
            problems.append(f"{topic}: no images")
        for height, width, enc in sorted(s.shape):
            if enc not in allowed:
                problems.append(f"{topic}: unsupported encoding {enc!r}, expected one of {', '.join(allowed)}")
            if (height, width) != (h, w):
                problems.append(f"{topic}: image size {width}x{height} does not match the camera info's {w}x{h} "
                                f"({cfg.info_topic}); siam needs colour and depth registered, of one size")
    color_ids, depth_ids = streams[cfg.color_topic].frame_ids, streams[cfg.depth_topic].frame_ids
    if len(color_ids) > 1 or (color_ids and depth_ids and color_ids != depth_ids):
        problems.append(f"{cfg.depth_topic}: frame_id {sorted(depth_ids)} is not the colour images' {sorted(color_ids)}: "
                        "expected depth aligned to colour")
    if np.any(np.abs(D) > 1e-9) and not cfg.accept_distortion:
        problems.append(f"{cfg.info_topic}: distortion {D.round(5).tolist()} is not zero; siam models a pinhole "
                        "camera: record rectified images, or pass --accept-distortion to ignore it")
    if problems:
        raise InvalidInputError(f"{cfg.bag}: " + ("; ".join(problems)))
    try:
        intr = CameraIntrinsics(w, h, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    except InvalidInputError as exc:
        raise InvalidInputError(f"{cfg.info_topic}: K {K.tolist()}: {exc}") from exc
    return intr, {"K": K.tolist(), "D": D.tolist(), "distortion_model": first.distortion_model}


def decode_color(msg, topic: str) -> np.ndarray:
    """H x W x 3 uint8 RGB of a colour ``sensor_msgs/Image``."""
    c = COLOR_ENCODINGS[msg.encoding]
    return np.ascontiguousarray(_pixels(msg, topic, np.uint8, c)[..., [0, 1, 2] if msg.encoding[0] == "r" else [2, 1, 0]])


def decode_depth(msg, topic: str) -> np.ndarray:
    """H x W float32 metres of a depth ``sensor_msgs/Image`` (NaN, inf, negative and 0: invalid, 0)."""
    dtype, scale = DEPTH_ENCODINGS[msg.encoding]
    raw = _pixels(msg, topic, dtype, 1)[..., 0]
    depth = raw.astype(np.float32) * np.float32(scale) if scale != 1.0 else raw.astype(np.float32)
    return np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0)).astype(np.float32)


def _pixels(msg, topic: str, dtype, channels: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    row = w * channels * dt.itemsize
    data = np.asarray(msg.data, np.uint8)
    if step < row or len(data) < step * h:
        raise InvalidInputError(f"{topic}: image at {stamp_ns(msg.header)} ns: expected {h} rows of {row} bytes "
                                f"(step {step}), got {len(data)} bytes")
    rows = data[: step * h].reshape(h, step)[:, :row]
    return np.ascontiguousarray(rows).view(dt).reshape(h, w, channels).astype(dtype)


def _read_images(reader: AnyReader, conns: dict[str, list], cfg: RosbagImportConfig,
                 wanted: list[tuple[str, int, int]]) -> dict[tuple[str, int], np.ndarray]:
    """The pixels of the wanted images (topic, header stamp, log time), each read at its log time
    alone (the storages index messages by time)."""
    out: dict[tuple[str, int], np.ndarray] = {}
    by_topic = {cfg.color_topic: conns["color"], cfg.depth_topic: conns["depth"]}
    for topic, stamp, log_ns in wanted:
        if (topic, stamp) in out:
            continue
        for conn, _, raw in reader.messages(connections=by_topic[topic], start=log_ns, stop=log_ns + 1):
            msg = reader.deserialize(raw, conn.msgtype)
            if stamp_ns(msg.header) == stamp:
                out[(topic, stamp)] = decode_color(msg, topic) if topic == cfg.color_topic else decode_depth(msg, topic)
                break
    return out


def _check_frames(tf: TfBuffer, cfg: RosbagImportConfig, camera_frame: str) -> None:
    """Raises InvalidInputError naming both frames and the bag's frames when one has no tf path to the base."""
    for what, frame, flag in (("camera", camera_frame, "--camera-frame"), ("gripper", cfg.gripper_frame,
                                                                           "--gripper-frame")):
        if not tf.has_path(cfg.base_frame, frame):
            raise InvalidInputError(
                f"{cfg.bag}: /tf, /tf_static: no tf path from the {what} frame {frame!r} ({flag}) to the base frame "
                f"{cfg.base_frame!r} (--base-frame); the bag's frames: {', '.join(tf.frames) or '(none)'}")


def _gripper_path(small: _Small, cfg: RosbagImportConfig, lo_ns: int, hi_ns: int) -> GripperPath:
    """The gripper's pose, fraction and force at each gripper-state stamp in ``lo_ns .. hi_ns``."""
    stamps = np.asarray(small.joint_ns, np.int64)
    fraction = (np.asarray(small.joint_pos) - cfg.gripper_open) / (cfg.gripper_closed - cfg.gripper_open)
    keep = (stamps >= lo_ns) & (stamps <= hi_ns)
    stamps, fraction = stamps[keep], fraction[keep]
    force = np.zeros(len(stamps))
    if cfg.wrench_topic is not None:
        wrench_ns = np.asarray(small.wrench_ns, np.int64)
        check_sorted(wrench_ns, cfg.wrench_topic)
        tol = int(cfg.tf_tolerance_s * NS)
        if not len(wrench_ns) or len(stamps) and (stamps[0] < wrench_ns[0] - tol or stamps[-1] > wrench_ns[-1] + tol):
            got = f"{wrench_ns[0]} .. {wrench_ns[-1]} ns" if len(wrench_ns) else "no messages"
            raise InvalidInputError(f"{cfg.wrench_topic}: expected wrenches over the trajectory, {stamps[0]} .. "
                                    f"{stamps[-1]} ns (within --tf-tolerance-s), got {got}")
        force = np.interp(stamps, wrench_ns, np.asarray(small.wrench))
    poses = small.tf.lookup(cfg.base_frame, cfg.gripper_frame, stamps) if len(stamps) else np.zeros((0, 4, 4))
    return GripperPath(stamps, poses, fraction, force)


def _joint_states(small: _Small, cfg: RosbagImportConfig) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and gripper fractions of every gripper state (checked: present, sorted)."""
    if not small.joint_ns:
        raise InvalidInputError(f"{cfg.joint_topic}: no message names the gripper joint {cfg.gripper_joint!r} "
                                f"(--gripper-joint); the joints named: {', '.join(sorted(small.joint_names)) or 'none'}")
    stamps = np.asarray(small.joint_ns, np.int64)
    check_sorted(stamps, cfg.joint_topic)
    return stamps, (np.asarray(small.joint_pos) - cfg.gripper_open) / (cfg.gripper_closed - cfg.gripper_open)


def _given(cfg: RosbagImportConfig, start_ns: int) -> dict[str, int | None]:
    """The phase times the user gave, as stamps (ns): seconds from the bag's start."""
    times = {"pre": cfg.pre_t, "grasp": cfg.grasp_t, "release": cfg.release_t, "post": cfg.post_t}
    return {k: None if v is None else start_ns + int(round(v * NS)) for k, v in times.items()}


def _posed(stream: _Stream, tf: TfBuffer, cfg: RosbagImportConfig, camera_frame: str) -> tuple[_Stream, int]:
    """The colour images that tf gives a camera pose (a recording's first images may come before
    its first transform), and how many were left out.

    Raises:
        InvalidInputError: no colour image has a camera pose.
    """
    lo, hi = tf.time_range(cfg.base_frame, camera_frame)
    keep = [i for i, t in enumerate(stream.stamps) if lo <= t <= hi]
    if not keep:
        raise InvalidInputError(f"{cfg.color_topic}: no image lies in the time range of the tf path from "
                                f"{camera_frame!r} to {cfg.base_frame!r} ({lo} .. {hi} ns)")
    kept = _Stream([stream.stamps[i] for i in keep], [stream.log_ns[i] for i in keep], stream.shape, stream.frame_ids)
    return kept, len(stream.stamps) - len(keep)


def _choose(reader: AnyReader, cfg: RosbagImportConfig, small: _Small, streams: dict[str, _Stream],
            camera_frame: str):
    """The phases and the chosen images' indices: pre, the views, post."""
    grip_ns, fraction = _joint_states(small, cfg)
    image_ns = np.asarray(streams[cfg.color_topic].stamps, np.int64)

    def camera_at(t: np.ndarray) -> np.ndarray:
        return small.tf.lookup(cfg.base_frame, camera_frame, t)

    phases, pre, post, post_first = find_phases(image_ns, camera_at, grip_ns, fraction,
                                                _given(cfg, reader.start_time), cfg.phases, str(cfg.bag),
                                                f"{cfg.joint_topic} {cfg.gripper_joint}")
    return phases, [pre, *choose_views(image_ns, pre + 1, post_first, cfg.views), post]


def _images(reader: AnyReader, conns: dict[str, list], cfg: RosbagImportConfig, small: _Small,
            streams: dict[str, _Stream], chosen: list[int], camera_frame: str) -> list[Image]:
    """The chosen colour images with their nearest depth images and camera poses."""
    color, depth = streams[cfg.color_topic], streams[cfg.depth_topic]
    color_ns = np.asarray(color.stamps, np.int64)[chosen]
    depth_all = np.asarray(depth.stamps, np.int64)
    d = pair_nearest(depth_all, color_ns, int(cfg.pair_tolerance_s * NS), cfg.depth_topic,
                     lambda i: f"the colour image at {int(color_ns[i])} ns (--pair-tolerance-s)")
    wanted = [(cfg.color_topic, int(color.stamps[i]), color.log_ns[i]) for i in chosen]
    wanted += [(cfg.depth_topic, int(depth.stamps[j]), depth.log_ns[j]) for j in d]
    pixels = _read_images(reader, conns, cfg, wanted)
    poses = small.tf.lookup(cfg.base_frame, camera_frame, color_ns)
    return [Image(pixels[(cfg.color_topic, int(c))], pixels[(cfg.depth_topic, int(depth_all[j]))], T, int(c))
            for c, j, T in zip(color_ns, d, poses)]


def _read_bag(reader: AnyReader, cfg: RosbagImportConfig):
    """Everything the capture needs from an open bag, and what config.json records of it."""
    conns = _connections(reader, cfg)
    small = _read_small(reader, conns, cfg)
    streams = _read_streams(reader, conns, cfg)
    K, camera_doc = _intrinsics(small, streams, cfg)
    camera_frame = (cfg.camera_frame or next(iter(streams[cfg.color_topic].frame_ids))).lstrip("/")
    _check_frames(small.tf, cfg, camera_frame)
    streams[cfg.color_topic], n_unposed = _posed(streams[cfg.color_topic], small.tf, cfg, camera_frame)
    phases, chosen = _choose(reader, cfg, small, streams, camera_frame)
    images = _images(reader, conns, cfg, small, streams, chosen, camera_frame)
    path = _gripper_path(small, cfg, phases.pre_ns, phases.post_ns)
    capture = build_capture(K, images[0], images[-1], images[1:-1], path, phases, cfg.phases, cfg.robot,
                            cfg.object_name, str(cfg.bag))
    t0 = images[0].stamp_ns
    record = {
        "kind": "rosbag", "ros": 2 if reader.is2 else 1, "bag_start_ns": int(reader.start_time),
        "topics": {"color": cfg.color_topic, "depth": cfg.depth_topic, "camera_info": cfg.info_topic,
                   "joint_states": cfg.joint_topic, "wrench": cfg.wrench_topic,
                   "tf": sorted({c.topic for c in conns["tf"]})},
        "messages": {"color": len(streams[cfg.color_topic].stamps), "depth": len(streams[cfg.depth_topic].stamps),
                     "gripper_states": len(small.joint_ns), "tf_repeated_samples_ignored": small.tf.repeated_samples,
                     "color_without_camera_pose_ignored": n_unposed},
        "encodings": {"color": sorted(e for *_, e in streams[cfg.color_topic].shape),
                      "depth": sorted(e for *_, e in streams[cfg.depth_topic].shape)},
        "frames": {"base (world)": cfg.base_frame, "gripper": cfg.gripper_frame, "camera": camera_frame,
                   "all": small.tf.frames},
        "camera_info": camera_doc,
        "gripper": {"joint": cfg.gripper_joint, "open": cfg.gripper_open, "closed": cfg.gripper_closed},
        "force": f"from {cfg.wrench_topic} (force magnitude)" if cfg.wrench_topic else "not recorded (0)",
        "phases": phases.to_doc(t0),
        "time_axis": "seconds from the pre image's stamp",
        "images": frame_record({"pre": images[:1], "views": images[1:-1], "post": images[-1:]}, t0),
    }
    return capture, record


def import_rosbag(cfg: RosbagImportConfig) -> ImportResult:
    """Read a bag of one interaction and write the capture folder ``cfg.out`` (all or nothing).

    Raises:
        InvalidInputError: the bag is not readable or lacks what a capture needs (the message
            names the topic, frame or field); ``--out`` is refused. Nothing is written then.
    """
    t_start = time.perf_counter()
    files = bag_files(Path(cfg.bag))
    check_output_folder(cfg.out, cfg.overwrite, [cfg.bag], kind="capture")
    try:
        with AnyReader([Path(cfg.bag)], default_typestore=ros_typestore(2)) as reader:
            capture, record = _read_bag(reader, cfg)
    except READ_ERRORS as exc:
        raise InvalidInputError(f"{cfg.bag}: not a readable bag ({type(exc).__name__}: {str(exc)[:300]})") from exc
    except InvalidInputError as exc:
        if str(exc).startswith(str(cfg.bag)):
            raise
        raise InvalidInputError(f"{cfg.bag}: {exc}") from exc  # every problem named with the bag it is in
    record["source"] = describe_source(files)
    out = write_import(capture, cfg.out, cfg.overwrite, [Path(cfg.bag)], cfg, record)
    return ImportResult(out, len(capture.views), record["phases"], time.perf_counter() - t_start)
