"""Data contracts: every hand-off between stages is one of these frozen, validated dataclasses.

Units are metres and radians, frames are right-handed with z up; the world frame is the robot
base frame. Poses are ``T_<to>_<from>`` 4x4 float64 matrices. Camera frames follow OpenCV
(x right, y down, z forward). Depth is float32 metres with 0 meaning invalid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from siam.errors import ContractError, format_problems


class JointType(str, Enum):
    """Kinematic type of a movable part."""

    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"


class SolverStatus(str, Enum):
    """How an optimiser ended; not converging is a status, not an exception."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    FAILED = "failed"


class GraspSource(str, Enum):
    """Where a grasp proposal came from."""

    ORACLE = "oracle"  # read from the simulator's ground truth
    LEARNED = "learned"  # the trained interaction prior, from the pre frame alone
    HEURISTIC = "heuristic"  # geometry only: the most protruding region of the front
    RANDOM = "random"  # a random visible object point and direction
    PRIOR = "prior"  # never written; older readers knew the name
    USER = "user"


# --- validation helpers ---------------------------------------------------------------------


class _Checker:
    """Collects every problem of one contract before raising, so a user fixes them all at once."""

    def __init__(self, owner: str) -> None:
        self.owner = owner
        self.problems: list[str] = []

    def array(
        self,
        name: str,
        value: Any,
        shape: tuple[int | None, ...],
        kind: str = "f",
        finite: bool = True,
    ) -> bool:
        """Check ``value`` is an ndarray of ``shape`` (None = any) and dtype kind in ``kind``."""
        if not isinstance(value, np.ndarray):
            self.problems.append(f"{name}: expected a numpy array, got {type(value).__name__}")
            return False
        ok_shape = value.ndim == len(shape) and all(
            want is None or want == got for want, got in zip(shape, value.shape)
        )
        if not ok_shape:
            want = "x".join("N" if s is None else str(s) for s in shape)
            self.problems.append(f"{name}: expected shape {want}, got {value.shape}")
            return False
        if value.dtype.kind not in kind:
            self.problems.append(f"{name}: expected dtype kind {kind!r}, got {value.dtype}")
            return False
        if finite and value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            self.problems.append(f"{name}: expected finite values, got {int((~np.isfinite(value)).sum())} NaN/inf")
            return False
        return True

    def unit(self, name: str, value: Any) -> None:
        if self.array(name, value, (3,)):
            norm = float(np.linalg.norm(value))
            if abs(norm - 1.0) > 1e-6:
                self.problems.append(f"{name}: expected a unit vector, got norm {norm:.6g}")

    def pose(self, name: str, value: Any) -> None:
        if self.array(name, value, (4, 4)):
            if not np.allclose(value[3], [0, 0, 0, 1], atol=1e-9):
                self.problems.append(f"{name}: expected last row [0 0 0 1], got {value[3].tolist()}")
            R = value[:3, :3]
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
                self.problems.append(f"{name}: expected a rotation in the top-left 3x3, got {R.tolist()}")

    def require(self, condition: bool, message: str) -> None:
        if not condition:
            self.problems.append(message)

    def done(self) -> None:
        if self.problems:
            raise ContractError(format_problems(self.owner, self.problems))


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` normalised to unit length (float64)."""
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


# --- cameras and frames ---------------------------------------------------------------------


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels (OpenCV convention, principal point in pixel units)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        c = _Checker("CameraIntrinsics")
        c.require(isinstance(self.width, int) and self.width > 0, f"width: expected a positive int, got {self.width!r}")
        c.require(isinstance(self.height, int) and self.height > 0, f"height: expected a positive int, got {self.height!r}")
        for name in ("fx", "fy"):
            value = getattr(self, name)
            c.require(np.isfinite(value) and value > 0, f"{name}: expected a positive focal length, got {value!r}")
        for name in ("cx", "cy"):
            c.require(np.isfinite(getattr(self, name)), f"{name}: expected a finite value, got {getattr(self, name)!r}")
        c.done()

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    @classmethod
    def realsense_like(cls, width: int = 640, height: int = 480) -> CameraIntrinsics:
        """Intrinsics resembling a RealSense D435 depth stream at 640x480 (about 80 x 64 degrees),
        with RGB registered to depth."""
        f = 383.0 * width / 640.0
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    def to_dict(self) -> dict[str, float]:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}


@dataclass(frozen=True)
class RGBDFrame:
    """One RGB-D image with its camera pose; ``labels`` exist only in simulation."""

    rgb: np.ndarray  # H x W x 3 uint8
    depth: np.ndarray  # H x W float32, metres, 0 = invalid
    T_world_cam: np.ndarray  # 4 x 4, OpenCV camera frame to world
    K: CameraIntrinsics
    t: float  # seconds since the capture started
    labels: np.ndarray | None = None  # H x W int32 part id, -1 background (robot included)

    def __post_init__(self) -> None:
        c = _Checker("RGBDFrame")
        h, w = self.K.height, self.K.width
        c.array("rgb", self.rgb, (h, w, 3), kind="u")
        if c.array("depth", self.depth, (h, w), kind="f", finite=True):
            c.require(self.depth.dtype == np.float32, f"depth: expected float32, got {self.depth.dtype}")
            c.require(bool(np.all(self.depth >= 0)), f"depth: expected metres >= 0 (0 = invalid), got min {float(self.depth.min()):.4g}")
        c.pose("T_world_cam", self.T_world_cam)
        c.require(np.isfinite(self.t), f"t: expected a finite time, got {self.t!r}")
        if self.labels is not None and c.array("labels", self.labels, (h, w), kind="i"):
            c.require(bool(np.all(self.labels >= -1)), f"labels: expected ids >= -1, got min {int(self.labels.min())}")
        c.done()


@dataclass(frozen=True)
class GraspProposal:
    """Where to grasp and which way to pull, in the world frame."""

    point: np.ndarray  # 3, contact point, metres
    approach: np.ndarray  # 3, unit, direction the gripper moves to reach the point
    pull: np.ndarray  # 3, unit, initial pull direction
    source: GraspSource
    score: float = 1.0
    part: str | None = None  # which part the proposer meant, when it knows

    def __post_init__(self) -> None:
        c = _Checker("GraspProposal")
        c.array("point", self.point, (3,))
        c.unit("approach", self.approach)
        c.unit("pull", self.pull)
        c.require(isinstance(self.source, GraspSource), f"source: expected a GraspSource, got {self.source!r}")
        c.require(np.isfinite(self.score), f"score: expected finite, got {self.score!r}")
        c.done()


@dataclass(frozen=True)
class EETrajectory:
    """End-effector (grasp site) trajectory in the world frame, one row per control tick."""

    t: np.ndarray  # T, seconds
    positions: np.ndarray  # T x 3, metres
    quaternions: np.ndarray  # T x 4, (w, x, y, z)
    gripper: np.ndarray  # T, 0 open .. 1 closed
    force: np.ndarray  # T, newtons transmitted through the grasp (0 when not grasping)

    def __post_init__(self) -> None:
        c = _Checker("EETrajectory")
        if c.array("t", self.t, (None,)):
            n = len(self.t)
            c.require(bool(np.all(np.diff(self.t) >= 0)), "t: expected non-decreasing times")
            c.array("positions", self.positions, (n, 3))
            c.array("quaternions", self.quaternions, (n, 4))
            c.array("gripper", self.gripper, (n,))
            c.array("force", self.force, (n,))
        c.done()


SAME_CAMERA_M = 0.01
"""A capture's post camera is where its pre camera was, to within this (m)."""


@dataclass(frozen=True)
class CaptureMeta:
    """What a robot knows about one capture (no ground truth)."""

    robot: str
    object_name: str
    grasp_source: GraspSource
    moved: bool
    moved_reason: str
    seed: int | None = None
    depth_noise: bool = True
    sim: bool = True
    format_version: int = 1
    attempts: tuple[dict, ...] = ()
    """Every interaction attempt (grasp point, direction, why it stopped, how far the held point
    travelled); the frames show the last. Empty for captures that record none."""
    placements: tuple[dict, ...] = ()
    """Where a mobile base stood, in the world (odometry) frame: each observation viewpoint tried
    (and why it was left) and the base pose of each attempt. Empty for a fixed arm."""


@dataclass(frozen=True)
class Capture:
    """One interaction: ``pre`` and ``post`` from the same camera pose, views along the way."""

    pre: RGBDFrame
    post: RGBDFrame
    views: list[RGBDFrame]
    trajectory: EETrajectory | None  # None: the robot logged no end-effector trajectory
    grasp: GraspProposal
    meta: CaptureMeta
    looks: list[RGBDFrame] = field(default_factory=list)
    """Frames of the untouched object from other camera poses, taken before the pre frame with
    nothing touched in between (a mobile robot looking round it before it acts); their ``t`` is
    negative (seconds before the pre frame). Empty where the robot took none."""

    def __post_init__(self) -> None:
        c = _Checker("Capture")
        for i, look in enumerate(self.looks):
            c.require(look.K == self.pre.K, f"looks[{i}].K: expected the intrinsics of pre, got {look.K}")
            c.require(look.t <= self.pre.t, f"looks[{i}].t: expected at most pre's {self.pre.t}, got {look.t}")
        c.require(self.pre.K == self.post.K, f"post.K: expected the intrinsics of pre {self.pre.K}, got {self.post.K}")
        moved = np.linalg.norm(self.pre.T_world_cam[:3, 3] - self.post.T_world_cam[:3, 3])
        c.require(moved < SAME_CAMERA_M, f"post.T_world_cam: expected the pre camera pose (within "
                  f"{SAME_CAMERA_M * 100:g} cm), got {moved:.4f} m away")
        for i, view in enumerate(self.views):
            c.require(view.K == self.pre.K, f"views[{i}].K: expected the intrinsics of pre, got {view.K}")
        c.done()


@dataclass(frozen=True)
class DepthCut:
    """Which depth readings are the object: those between ``min_depth`` and ``max_depth`` (m,
    along the camera axis) and higher than ``floor_z`` by more than ``floor_margin`` or, where that
    is larger, ``floor_margin_z2 * depth**2`` (m, world z: the floor's noise grows with the square
    of depth, as a depth sensor's does)."""

    min_depth: float
    max_depth: float
    floor_z: float
    floor_margin: float
    floor_margin_z2: float = 0.0
    flying_rel: float = 0.0
    """Leave out depth pixels that fewer than 3 of their 8 neighbours agree with to this share of
    their depth (flying pixels at depth edges, speckle); 0 keeps every pixel."""

    def keep(self, depth: np.ndarray, world_z: np.ndarray) -> np.ndarray:
        """Mask of the readings (depth along the axis, world height) that may be the object."""
        floor = self.floor_z + np.maximum(self.floor_margin, self.floor_margin_z2 * depth**2)
        return (depth >= self.min_depth) & (depth <= self.max_depth) & (world_z > floor)

    def __post_init__(self) -> None:
        c = _Checker("DepthCut")
        c.require(all(np.isfinite([self.min_depth, self.max_depth, self.floor_z, self.floor_margin, self.floor_margin_z2,
                                     self.flying_rel])),
                  f"expected finite values, got {self}")
        c.require(0 <= self.min_depth < self.max_depth,
                  f"min_depth, max_depth: expected 0 <= min < max, got {self.min_depth}, {self.max_depth}")
        c.done()


# --- perception -------------------------------------------------------------------------------


@dataclass(frozen=True)
class PointCloud:
    """Points in the world frame with optional per-point attributes."""

    points: np.ndarray  # N x 3, metres
    normals: np.ndarray | None = None  # N x 3 unit
    colors: np.ndarray | None = None  # N x 3 in [0, 1]
    labels: np.ndarray | None = None  # N int part id (simulation only)

    def __post_init__(self) -> None:
        c = _Checker("PointCloud")
        if c.array("points", self.points, (None, 3)):
            n = len(self.points)
            if self.normals is not None:
                c.array("normals", self.normals, (n, 3))
            if self.colors is not None:
                c.array("colors", self.colors, (n, 3))
            if self.labels is not None:
                c.array("labels", self.labels, (n,), kind="i")
        c.done()


@dataclass(frozen=True)
class SceneFlow:
    """Per-point displacement from the pre- to the post-interaction cloud."""

    points: np.ndarray  # N x 3, metres, world
    flow: np.ndarray  # N x 3, metres

    def __post_init__(self) -> None:
        c = _Checker("SceneFlow")
        if c.array("points", self.points, (None, 3)):
            c.array("flow", self.flow, (len(self.points), 3))
        c.done()


@dataclass(frozen=True)
class PartProposals:
    """K candidate movable parts over N points."""

    masks: np.ndarray  # K x N bool
    semantic: list[JointType]  # K
    scores: np.ndarray  # K in [0, 1]

    def __post_init__(self) -> None:
        c = _Checker("PartProposals")
        if c.array("masks", self.masks, (None, None), kind="b"):
            k = len(self.masks)
            c.require(len(self.semantic) == k, f"semantic: expected {k} labels, got {len(self.semantic)}")
            c.array("scores", self.scores, (k,))
        c.done()


@dataclass(frozen=True)
class JointEstimate:
    """An estimated joint: ``origin`` is a point on a revolute axis (None for prismatic)."""

    type: JointType
    axis: np.ndarray  # 3 unit, world
    origin: np.ndarray | None  # 3, world (revolute)
    delta: float  # rad or m, positive in the axis' right-hand sense
    residual: float
    status: SolverStatus

    def __post_init__(self) -> None:
        c = _Checker("JointEstimate")
        c.unit("axis", self.axis)
        if self.type is JointType.REVOLUTE:
            c.require(self.origin is not None, "origin: expected a point on the axis for a revolute joint, got None")
        if self.origin is not None:
            c.array("origin", self.origin, (3,))
        c.require(np.isfinite(self.delta), f"delta: expected finite, got {self.delta!r}")
        c.done()


# --- geometry and models --------------------------------------------------------------------


@dataclass(frozen=True)
class GTPart:
    """A rigid part of the ground truth: the links fused to it by fixed joints."""

    id: int
    name: str
    links: list[str]


@dataclass(frozen=True)
class GTJoint:
    """Ground-truth joint of one movable part, in the world frame at the pre-interaction state."""

    name: str
    part: int
    type: JointType
    axis: np.ndarray  # 3 unit, world
    origin: np.ndarray  # 3, world, a point on the axis (the joint frame origin)
    lower: float
    upper: float
    state_before: float
    state_after: float
    parent_part: int = 0

    def __post_init__(self) -> None:
        c = _Checker(f"GTJoint {self.name!r}")
        c.unit("axis", self.axis)
        c.array("origin", self.origin, (3,))
        c.require(self.lower <= self.upper, f"limits: expected lower <= upper, got {self.lower} > {self.upper}")
        c.done()

    @property
    def delta(self) -> float:
        return self.state_after - self.state_before

    @property
    def range(self) -> float:
        return self.upper - self.lower


@dataclass(frozen=True)
class GroundTruth:
    """Parts, joints and per-part meshes (world frame, pre-interaction state)."""

    parts: list[GTPart]
    joints: list[GTJoint]
    moved_part: int | None
    T_world_object: np.ndarray
    meshes: dict[int, Any] = field(default_factory=dict)  # part id -> trimesh.Trimesh
    view_states: list[dict[int, float]] | None = None
    """Per view of the capture, each jointed part's state (part id -> rad or m); None where the
    capture does not record them (captures written before they were)."""
    look_states: list[dict[int, float]] | None = None
    """The same per look (``Capture.looks``); None where the capture records none."""

    def __post_init__(self) -> None:
        c = _Checker("GroundTruth")
        ids = [p.id for p in self.parts]
        c.require(ids == list(range(len(ids))), f"parts: expected ids 0..{len(ids) - 1} in order, got {ids}")
        for j in self.joints:
            c.require(0 < j.part < len(ids), f"joints[{j.name}].part: expected a movable part id, got {j.part}")
        c.require(
            self.moved_part is None or self.moved_part in {j.part for j in self.joints},
            f"moved_part: expected the id of a jointed part or None, got {self.moved_part}",
        )
        c.pose("T_world_object", self.T_world_object)
        jointed = {j.part for j in self.joints}
        for key in ("view_states", "look_states"):
            for i, states in enumerate(getattr(self, key) or []):
                c.require(set(states) == jointed, f"{key}[{i}]: expected the parts {sorted(jointed)}, got {sorted(states)}")
        c.done()

    def states_of(self, frame: str, i: int | None = None) -> dict[int, float] | None:
        """Every jointed part's state in the ``pre`` or ``post`` frame, in view ``i`` or in look
        ``i`` (``frame`` "look") (None where the capture does not record it)."""
        if frame in ("pre", "post"):
            return {j.part: j.state_before if frame == "pre" else j.state_after for j in self.joints}
        views = (self.look_states if frame == "look" else self.view_states) or []
        return views[i] if i is not None and i < len(views) else None

    def joint_of(self, part: int) -> GTJoint:
        for j in self.joints:
            if j.part == part:
                return j
        raise KeyError(part)
