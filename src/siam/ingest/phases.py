"""The phases of one recorded interaction, found from the gripper state and the camera's motion.

A robot observes the object from a still camera (pre), approaches and closes the gripper on a
part (grasp), moves it, opens the gripper (release), returns to the observation pose and looks
again from a still camera (post). With the gripper state as a fraction (0 open .. 1 closed):

- grasp: the last time the fraction rises past ``grasp_threshold``;
- release: the first time after the grasp that it falls back below;
- still camera: at an image whose camera pose moved less than ``still_mm`` and ``still_deg``
  over the ``still_window_s`` before it; consecutive still images form a still segment;
- post: the last image of the last still segment (it must end after the release);
- pre: the last image, before the grasp, of a still segment whose camera pose is that of post
  (within ``same_pose_mm`` and ``same_pose_deg``: the capture's pre and post share a camera pose);
- views: the images strictly between pre and the start of the post segment.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.geometry import rotation_angle_deg

NS = 1_000_000_000


@dataclass(frozen=True)
class PhaseConfig:
    """How the phases of an interaction are found when they are not given."""

    grasp_threshold: float = 0.5
    """Gripper fraction (0 open .. 1 closed) above which the gripper counts as closed (siam's
    modelling reads the trajectory's closed rows with the same threshold)."""
    still_mm: float = 1.0
    """The camera is still at an image when it moved less than this (mm) ..."""
    still_deg: float = 0.1
    """... and turned less than this (degrees) ..."""
    still_window_s: float = 0.3
    """... over this many seconds before the image."""
    same_pose_mm: float = 10.0
    """Pre and post are taken from the same camera pose: at most this far apart (mm) ..."""
    same_pose_deg: float = 3.0
    """... and turned at most this much (degrees)."""
    approach_m: float = 0.03
    """The grasp's approach direction: the gripper's travel over this distance before it closed."""
    pull_m: float = 0.01
    """The grasp's pull direction: the gripper's travel over this distance after it closed."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"still_mm", "still_deg", "still_window_s", "same_pose_mm",
                                                    "same_pose_deg", "approach_m", "pull_m"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"grasp_threshold"})

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class Phases:
    """Phase times of one interaction (ns, the recording's clock) and whether each was found or given."""

    pre_ns: int
    grasp_ns: int
    release_ns: int
    post_ns: int
    views_end_ns: int  # views are the images strictly between pre_ns and this
    detected: dict[str, bool]

    def to_doc(self, t0_ns: int) -> dict:
        """The phase times as ``config.json`` records them: seconds from ``t0_ns`` and the stamps."""
        names = {"pre": self.pre_ns, "grasp": self.grasp_ns, "release": self.release_ns, "post": self.post_ns}
        return {k: {"t": (v - t0_ns) / NS, "stamp_ns": int(v), "how": "detected" if self.detected[k] else "given"}
                for k, v in names.items()}


def gripper_events(times_ns: np.ndarray, fraction: np.ndarray, threshold: float, where: str) -> tuple[int, int]:
    """Stamps of the last closing of the gripper and of the release after it.

    Raises:
        InvalidInputError: the gripper never closes, or never opens after its last closing.
    """
    closed = fraction > threshold
    rising = np.nonzero(~closed[:-1] & closed[1:])[0] + 1
    if len(rising) == 0:
        raise InvalidInputError(
            f"{where}: the gripper never closes: its fraction (0 open .. 1 closed) stays in "
            f"[{fraction.min():.3f}, {fraction.max():.3f}] and never rises past {threshold} "
            f"(check the gripper joint and its open/closed positions, or give --grasp-t)")
    close = rising[-1]
    opened = np.nonzero(~closed[close:])[0]
    if len(opened) == 0:
        raise InvalidInputError(f"{where}: the gripper closes at {times_ns[close]} ns and never opens again before "
                                "the recording ends; give --release-t")
    return int(times_ns[close]), int(times_ns[close + opened[0]])


def pose_change(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (mm) and rotation angle (degrees) between poses ``A`` and ``B`` (N x 4 x 4)."""
    mm = 1000 * np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=-1)
    return mm, rotation_angle_deg(np.swapaxes(A[:, :3, :3], -1, -2) @ B[:, :3, :3])


def still_images(image_ns: np.ndarray, camera_at: Callable[[np.ndarray], np.ndarray], cfg: PhaseConfig) -> np.ndarray:
    """Whether the camera is still at each image: its pose at four times over the window before
    the image (not before the first image) is that of the image."""
    poses = camera_at(image_ns)
    still = np.ones(len(image_ns), bool)
    window = int(cfg.still_window_s * NS)
    for k in (1, 2, 3, 4):
        before = np.maximum(image_ns - k * window // 4, image_ns[0])
        mm, deg = pose_change(poses, camera_at(before))
        still &= (mm < cfg.still_mm) & (deg < cfg.still_deg)
    return still


def _segments(still: np.ndarray) -> list[tuple[int, int]]:
    """First and last index of each run of consecutive still images."""
    edges = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    return list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0] - 1))


def observation_images(image_ns: np.ndarray, poses: np.ndarray, still: np.ndarray, grasp_ns: int, release_ns: int,
                       cfg: PhaseConfig, where: str) -> tuple[int, int, int]:
    """Indices of the pre image, the post image and the first image of the post segment.

    Raises:
        InvalidInputError: no still segment after the release, or none before the grasp at the post pose.
    """
    runs = _segments(still)
    if not runs or image_ns[runs[-1][1]] <= release_ns:
        raise InvalidInputError(f"{where}: the camera is never still after the release at {release_ns} ns (still: "
                                f"moved < {cfg.still_mm} mm and {cfg.still_deg} deg over {cfg.still_window_s} s); "
                                "hold the camera still at the end, or give --post-t")
    post_first, post = runs[-1]
    before = [(a, b) for a, b in runs if image_ns[b] < grasp_ns]
    mm, deg = pose_change(poses[[b for _, b in before]], np.repeat(poses[post][None], len(before), 0))
    match = [b for (_, b), m, d in zip(before, mm, deg) if m <= cfg.same_pose_mm and d <= cfg.same_pose_deg]
    if not match:
        closest = f"; the closest is {mm.min():.1f} mm, {deg[np.argmin(mm)]:.2f} deg away" if len(before) else ""
        raise InvalidInputError(
            f"{where}: no still camera pose before the grasp at {grasp_ns} ns is the post pose (within "
            f"{cfg.same_pose_mm} mm and {cfg.same_pose_deg} deg; {len(before)} still segments before the grasp"
            f"{closest}); observe from the same pose before and after, or give --pre-t")
    return match[-1], post, post_first


def choose_views(image_ns: np.ndarray, first: int, stop: int, n_views: int) -> list[int]:
    """Indices of at most ``n_views`` images in ``first .. stop - 1``: all of them, or that many
    evenly spaced in time (each the image nearest to its time)."""
    candidates = np.arange(first, stop)
    if len(candidates) <= n_views:
        return candidates.tolist()
    targets = np.linspace(image_ns[candidates[0]], image_ns[candidates[-1]], n_views)
    nearest = [int(candidates[np.argmin(np.abs(image_ns[candidates] - t))]) for t in targets]
    return sorted(set(nearest))


def travel_direction(positions: np.ndarray, start: int, step: int, distance: float, what: str, where: str) -> np.ndarray:
    """Unit direction from ``positions[start]`` to the first position (walking by ``step``) at
    least ``distance`` away from it; for ``step = -1`` the direction of travel towards ``start``.

    Raises:
        InvalidInputError: the gripper never gets that far.
    """
    origin = positions[start]
    walk = positions[start::step] if step > 0 else positions[start::-1]
    far = np.nonzero(np.linalg.norm(walk - origin, axis=1) >= distance)[0]
    if len(far) == 0:
        got = float(np.linalg.norm(walk - origin, axis=1).max()) if len(walk) else 0.0
        raise InvalidInputError(f"{where}: {what}: the gripper travels at most {100 * got:.1f} cm "
                                f"({'before' if step < 0 else 'after'} it closes), expected at least "
                                f"{100 * distance:.1f} cm to give a direction")
    d = walk[far[0]] - origin
    d = -d if step < 0 else d
    return d / np.linalg.norm(d)


def _nearest(stamps: np.ndarray, t_ns: int, what: str, where: str, tolerance_ns: int) -> int:
    i = int(np.argmin(np.abs(stamps - t_ns)))
    if abs(int(stamps[i]) - t_ns) > tolerance_ns:
        raise InvalidInputError(f"{where}: {what}: no image within {tolerance_ns / NS:.2f} s of {t_ns} ns (nearest at "
                                f"{int(stamps[i])} ns)")
    return i


def find_phases(image_ns: np.ndarray, camera_at: Callable[[np.ndarray], np.ndarray], grip_ns: np.ndarray,
                fraction: np.ndarray, given: dict[str, int | None], cfg: PhaseConfig, where: str, gripper: str
                ) -> tuple[Phases, int, int, int]:
    """The phases of a recording, with the indices of the pre image, the post image and the image
    that ends the views. ``given`` holds the stamps (ns) the user gave for pre, grasp, release and
    post (None: find it); a given pre or post is the image nearest to it (within 0.5 s).
    ``gripper`` names where the gripper state comes from, for the messages."""
    grasp, release = given.get("grasp"), given.get("release")
    if grasp is None:
        grasp, found = gripper_events(grip_ns, fraction, cfg.grasp_threshold, f"{where}: {gripper}")
        release = found if release is None else release
    elif release is None:
        later = np.nonzero((grip_ns > grasp) & (fraction <= cfg.grasp_threshold))[0]
        if not len(later):
            raise InvalidInputError(f"{where}: {gripper}: the gripper never opens after the given grasp at {grasp} ns; "
                                    "give --release-t")
        release = int(grip_ns[later[0]])
    if not grasp < release:
        raise InvalidInputError(f"{where}: the grasp at {grasp} ns is not before the release at {release} ns")
    detected = {k: given.get(k) is None for k in ("pre", "grasp", "release", "post")}
    if given.get("pre") is None or given.get("post") is None:
        poses = camera_at(image_ns)
        pre, post, post_first = observation_images(image_ns, poses, still_images(image_ns, camera_at, cfg), grasp,
                                                   release, cfg, where)
    half_s = NS // 2
    if given.get("post") is not None:
        post = post_first = _nearest(image_ns, given["post"], "--post-t", where, half_s)
    if given.get("pre") is not None:
        pre = _nearest(image_ns, given["pre"], "--pre-t", where, half_s)
    if not image_ns[pre] < grasp < release < image_ns[post]:
        raise InvalidInputError(f"{where}: expected pre < grasp < release < post, got pre {int(image_ns[pre])}, grasp "
                                f"{grasp}, release {release}, post {int(image_ns[post])} ns")
    phases = Phases(int(image_ns[pre]), int(grasp), int(release), int(image_ns[post]), int(image_ns[post_first]),
                    detected)
    return phases, pre, post, post_first
