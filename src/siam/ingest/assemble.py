"""Shared by the importers: a recording's chosen images, gripper path and phases made into a
``Capture``, written as a capture folder with its ``config.json`` (all or nothing), and checked
by reading it back."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from siam.capture import read_capture, write_capture
from siam.errors import CaptureFormatError, ContractError, InvalidInputError
from siam.ingest.phases import NS, PhaseConfig, Phases, travel_direction
from siam.ingest.tf import matrix_to_quat
from siam.outputs import config_doc, git_commit, write_atomically, write_json
from siam.types import CameraIntrinsics, Capture, CaptureMeta, EETrajectory, GraspProposal, GraspSource, RGBDFrame


@dataclass(frozen=True)
class Image:
    """One registered RGB-D image of a recording."""

    rgb: np.ndarray  # H x W x 3 uint8
    depth: np.ndarray  # H x W float32 metres, 0 = invalid
    T_world_cam: np.ndarray  # 4 x 4
    stamp_ns: int


@dataclass(frozen=True)
class GripperPath:
    """The gripper frame in the world at the gripper-state stamps."""

    stamps_ns: np.ndarray  # T int64
    poses: np.ndarray  # T x 4 x 4, T_world_gripper
    fraction: np.ndarray  # T, 0 open .. 1 closed
    force: np.ndarray  # T newtons (zeros when not recorded)


def quaternions_wxyz(poses: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions of the rotations of ``poses``, signs kept continuous (first w >= 0)."""
    q = np.array([matrix_to_quat(T[:3, :3]) for T in poses])[:, [3, 0, 1, 2]].reshape(-1, 4)
    for i in range(len(q)):
        ref = q[i - 1] if i else np.array([1.0, 0, 0, 0])
        if q[i] @ ref < 0:
            q[i] = -q[i]
    return q


def build_grasp(path: GripperPath, phases: Phases, cfg: PhaseConfig, where: str) -> GraspProposal:
    """Where and how the gripper took the part: its position when it closed, the direction of its
    last ``approach_m`` of travel before, and of its first ``pull_m`` after (source: user)."""
    t = path.stamps_ns
    close = int(np.clip(np.searchsorted(t, phases.grasp_ns), 0, len(t) - 1))
    release = int(np.clip(np.searchsorted(t, phases.release_ns), close, len(t) - 1))
    positions = path.poses[:, :3, 3]
    approach = travel_direction(positions[: close + 1], close, -1, cfg.approach_m, "approach", where)
    pull = travel_direction(positions[close: release + 1], 0, 1, cfg.pull_m, "pull", where)
    return GraspProposal(point=positions[close].copy(), approach=approach, pull=pull, source=GraspSource.USER)


def build_capture(K: CameraIntrinsics, pre: Image, post: Image, views: list[Image], path: GripperPath,
                  phases: Phases, cfg: PhaseConfig, robot: str, object_name: str, where: str) -> Capture:
    """The capture of a recording: times in seconds from the pre image, the trajectory at every
    gripper-state stamp from pre to post.

    Raises:
        InvalidInputError: the recording breaks a capture's contract (named by the contract).
    """
    t0 = pre.stamp_ns
    keep = (path.stamps_ns >= phases.pre_ns) & (path.stamps_ns <= phases.post_ns)
    if keep.sum() < 2:
        raise InvalidInputError(f"{where}: expected gripper states between pre and post, got {int(keep.sum())}")
    rows = GripperPath(path.stamps_ns[keep], path.poses[keep], path.fraction[keep], path.force[keep])
    grasp = build_grasp(rows, phases, cfg, where)

    def frame(im: Image) -> RGBDFrame:
        return RGBDFrame(rgb=im.rgb, depth=im.depth, T_world_cam=im.T_world_cam, K=K, t=(im.stamp_ns - t0) / NS)

    try:
        trajectory = EETrajectory(t=(rows.stamps_ns - t0) / NS, positions=rows.poses[:, :3, 3].copy(),
                                  quaternions=quaternions_wxyz(rows.poses), gripper=rows.fraction.astype(np.float64),
                                  force=rows.force.astype(np.float64))
        meta = CaptureMeta(robot=robot, object_name=object_name, grasp_source=GraspSource.USER, moved=True,
                           moved_reason="recorded on a robot and imported (siam import)", sim=False)
        return Capture(pre=frame(pre), post=frame(post), views=[frame(v) for v in views], trajectory=trajectory,
                       grasp=grasp, meta=meta)
    except ContractError as exc:
        raise InvalidInputError(f"{where}: {exc}") from exc


def describe_source(paths: list[Path]) -> list[dict]:
    """Size and modification time of each input file (what ``config.json`` records of the source)."""
    out = []
    for p in paths:
        st = os.stat(p)
        out.append({"path": str(Path(p).resolve()), "size_bytes": st.st_size, "mtime_ns": st.st_mtime_ns})
    return out


def write_import(capture: Capture, out: Path, overwrite: bool, inputs: list[Path], cfg, record: dict) -> Path:
    """Write ``capture`` and ``config.json`` (the resolved config and ``record``: what was read and
    found) into ``out`` atomically, then read it back.

    Raises:
        InvalidInputError: ``out`` is refused (as every siam command refuses it).
        CaptureFormatError: the written folder does not read back (nothing is left behind).
    """
    def fill(folder: Path) -> None:
        write_capture(capture, folder)
        write_json(folder / "config.json", {"config": config_doc(cfg), "config_type": type(cfg).__name__,
                                            "seed": None, "git_commit": git_commit(),
                                            "siam_version": __import__("siam").__version__, "import": record})
        try:
            read_capture(folder)
        except CaptureFormatError as exc:
            raise CaptureFormatError(f"the imported capture does not read back: {exc}") from exc

    return write_atomically(out, fill, "capture", overwrite=overwrite, inputs=inputs)


def frame_record(images: dict[str, list[Image]], t0_ns: int) -> dict:
    """The chosen images of ``config.json``: stamps and times of pre, views and post."""
    return {k: [{"stamp_ns": int(im.stamp_ns), "t": (im.stamp_ns - t0_ns) / NS} for im in v] for k, v in images.items()}


def pair_nearest(stamps: np.ndarray, wanted: np.ndarray, tolerance_ns: int, what: str,
                 describe: Callable[[int], str]) -> np.ndarray:
    """Index of the stamp nearest to each wanted stamp.

    Raises:
        InvalidInputError: one has no stamp within ``tolerance_ns`` (named by ``describe(i)``).
    """
    j = np.clip(np.searchsorted(stamps, wanted), 1, max(1, len(stamps) - 1))
    j = np.where(np.abs(stamps[j - 1] - wanted) <= np.abs(stamps[np.minimum(j, len(stamps) - 1)] - wanted), j - 1,
                 np.minimum(j, len(stamps) - 1))
    gap = np.abs(stamps[j] - wanted)
    bad = np.nonzero(gap > tolerance_ns)[0]
    if len(bad):
        i = int(bad[0])
        raise InvalidInputError(f"{what}: no stamp within {tolerance_ns / NS:.3f} s of {describe(i)} "
                                f"(nearest {int(gap[i]) / NS:.3f} s away)")
    return j


@dataclass(frozen=True)
class ImportResult:
    """What ``siam import`` wrote: the capture folder, its number of views, the phases (as config.json records them)."""

    out: Path
    n_views: int
    phases: dict
    wall_s: float


def check_sorted(stamps: np.ndarray, topic: str, item: str = "message") -> None:
    """Raises InvalidInputError naming the topic (or file) when its stamps go back in time;
    ``item`` names its entries (messages, counted from 0; rows, from 1)."""
    back = np.nonzero(np.diff(stamps) < 0)[0]
    if len(back):
        i = int(back[0]) + 1
        k = i + (item == "row")
        raise InvalidInputError(f"{topic}: stamps out of order: {item} {k} has stamp {int(stamps[i])} ns, before the "
                                f"{int(stamps[i - 1])} ns of {item} {k - 1} (expected non-decreasing)")
