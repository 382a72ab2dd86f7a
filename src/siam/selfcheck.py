"""Does a model explain the capture it came from? ``siam model`` runs these checks before it
writes anything, so a capture whose parts do not belong together (a post frame of another
object or camera pose, wrong intrinsics, a trajectory of another run) gives an error instead of a
confident model.

- ``trajectory``: the gripper is closed on at least ``min_grasp_rows`` rows of the trajectory.
- ``held point, pre`` / ``held point, post``: where the gripper closed lies on (or behind) the
  surface the pre frame observed, and where it let go on the post frame's: the camera may not
  see farther than ``held_tolerance_m`` past it, and the point must project into the image. A
  held point hidden behind something nearer is no evidence either way.
- ``held point, views``: the same for the views taken while the gripper held the part, among
  those that show the held point at all (a wrist camera usually does not: then no row).
- ``replay, pre to post``: the estimated joints carry the dense pre-interaction cloud where the
  post frame saw surface (or something in front of it): the post camera may see past at most
  ``max_replay_contradicted`` of the moved points.
- ``replay, post to pre``: the post cloud lies where the pre frame saw surface or could not see,
  except the points the motion brought (its inverse carries them back onto the moved part, or
  just behind it where the pre frame could not see: a door's inside face): the
  pre camera may see past at most ``max_arrival_contradicted`` of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.spatial import cKDTree

from siam.camera import depth_window, observed_depth
from siam.config_check import check_config
from siam.geometry import apply
from siam.registration import closed_rows, grasp_interval, position_at
from siam.types import EETrajectory, RGBDFrame


@dataclass(frozen=True)
class SelfCheckConfig:
    """Tolerances of the checks that a model explains its capture."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"held_tolerance_m", "held_window_px", "min_grasp_rows",
                                                    "replay_surface_m"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"max_contradicting_views", "max_replay_contradicted",
                                                  "max_arrival_contradicted"})

    min_grasp_rows: int = 3
    """The trajectory must show the gripper closed on at least this many rows."""
    held_tolerance_m: float = 0.04
    """A frame may see at most this far (m) past the point the gripper held."""
    held_window_px: int = 3
    """Pixels around the held point's projection whose depth readings are compared."""
    max_contradicting_views: float = 0.5
    """Share of the views taken while grasping that may see past the held point."""
    replay_surface_m: float = 0.02
    """A moved pre point is contradicted when the post frame sees more than this (m, or the
    depth term where larger) past it."""
    replay_surface_z2: float = 0.008
    """Far away the replay's surface tolerance is this times depth squared (m per m^2; from 1.6 m
    on, 50 mm at 2.5 m): two readings of one surface by a depth sensor differ more there."""
    max_replay_contradicted: float = 0.2
    """Largest share of the moved pre points the post frame may see past (31 simulated captures
    of the ten categories: at most 0.126; drop-down doors modelled without a trajectory, right
    to 1-2 degrees: 0.16-0.17)."""
    arrival_depth_m: float = 0.05
    """A post point that a part's inverse motion carries to within this (m) of the part's pre
    points, to where the pre camera did not see past it, arrived with the part too: a surface of
    the part the pre frame could not see (a door's inside face, seen once it swung open, lands a
    door's thickness behind the front the pre frame saw)."""
    max_arrival_contradicted: float = 0.1
    """Largest share of the post points, other than those the motion brought, the pre frame may
    see past (31 simulated captures: at most 0.023; a post frame of another object, camera pose
    or random depth: 0.37-0.96)."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class Check:
    """One consistency check: its measured value against its tolerance."""

    name: str
    passed: bool
    value: float | None
    tolerance: float
    unit: str
    detail: str

    def message(self) -> str:
        value = "none" if self.value is None else f"{self.value:.4g} {self.unit}"
        return f"{self.name}: {self.detail} (measured {value}, tolerance {self.tolerance:g} {self.unit})"

    def to_json(self) -> dict:
        return {"check": self.name, "passed": self.passed, "value": self.value, "tolerance": self.tolerance,
                "unit": self.unit, "detail": self.detail}


def seen_past(frame: RGBDFrame, point: np.ndarray, window_px: int) -> tuple[float | None, str]:
    """How far (m) the camera of ``frame`` saw past ``point``: the smallest depth reading near its
    projection minus the point's depth, 0 when something at or in front of it was seen. None,
    with the reason, when it projects outside the image or onto no depth reading."""
    readings, z = depth_window(frame, point, window_px)
    if readings is None:
        return None, "outside the image"
    if len(readings) == 0:
        return None, "no depth reading"
    return max(0.0, float(readings.min() - z)), ""


def trajectory_check(trajectory: EETrajectory | None, cfg: SelfCheckConfig) -> Check:
    """The gripper closed on enough trajectory rows for the held point to be read."""
    closed = len(closed_rows(trajectory))
    rows = 0 if trajectory is None else len(trajectory.t)
    return Check("trajectory", closed >= cfg.min_grasp_rows, float(closed), cfg.min_grasp_rows, "rows",
                 f"{rows} trajectory rows, the gripper closed on {closed}; at least {cfg.min_grasp_rows} needed")


def _held_frame_check(name: str, frame: RGBDFrame, point: np.ndarray, cfg: SelfCheckConfig,
                      must_see: bool) -> Check:
    past, why = seen_past(frame, point, cfg.held_window_px)
    where = np.round(point, 3).tolist()
    if past is None:
        # The robot chose where to grasp from the pre view: it must be in that view. After the
        # motion the held point may leave the view; that proves nothing.
        failed = must_see and why == "outside the image"
        hint = "; are the intrinsics and camera poses those of this capture?" if failed else " (no evidence)"
        return Check(name, not failed, None, cfg.held_tolerance_m, "m", f"the held point {where} falls {why}{hint}")
    return Check(name, past <= cfg.held_tolerance_m, past, cfg.held_tolerance_m, "m",
                 f"the camera sees {1000 * past:.0f} mm past the held point {where}")


def held_point_checks(trajectory: EETrajectory, pre: RGBDFrame, post: RGBDFrame, views: list[RGBDFrame],
                      cfg: SelfCheckConfig) -> list[Check]:
    """Where the gripper closed lies on the pre surface, where it let go on the post surface, and
    where it was meanwhile on (or behind) the surface of the views taken while it held the part
    (the last time it closed: earlier attempts moved nothing)."""
    first, last = grasp_interval(trajectory) or (closed_rows(trajectory)[0], closed_rows(trajectory)[-1])
    checks = [_held_frame_check("held point, pre", pre, trajectory.positions[first], cfg, must_see=True),
              _held_frame_check("held point, post", post, trajectory.positions[last], cfg, must_see=False)]
    t0, t1 = trajectory.t[first], trajectory.t[last]
    during = [v for v in views if t0 <= v.t <= t1]
    gaps = [seen_past(v, position_at(trajectory, v.t), cfg.held_window_px)[0] for v in during]
    seen = [g for g in gaps if g is not None]
    if seen:
        bad = sum(g > cfg.held_tolerance_m for g in seen)
        share = bad / len(seen)
        checks.append(Check("held point, views", share <= cfg.max_contradicting_views, share,
                            cfg.max_contradicting_views, "share",
                            f"{bad} of the {len(seen)} views taken while grasping that show the held point see more "
                            f"than {1000 * cfg.held_tolerance_m:.0f} mm past it"))
    return checks


def _seen_past(points: np.ndarray, frame: RGBDFrame, surface_m: float, surface_z2: float) -> tuple[np.ndarray, np.ndarray]:
    """(points with a depth reading in ``frame``, points it sees more than ``surface_m``, or
    ``surface_z2 * depth**2`` where larger, past)."""
    seen, z = observed_depth(frame, points)
    read = seen > 0
    return read, read & (seen > z + np.maximum(surface_m, surface_z2 * z**2))


def _seen_past_share(points: np.ndarray, frame: RGBDFrame, surface_m: float, surface_z2: float,
                     excused: np.ndarray | None = None) -> tuple[float, int, int]:
    """Share of ``points`` with a depth reading in ``frame`` that it sees more than ``surface_m``
    (or ``surface_z2 * depth**2``, where larger) past (``excused`` points never count against),
    with the two counts."""
    read, past = _seen_past(points, frame, surface_m, surface_z2)
    if excused is not None:
        past &= ~excused
    return float(past.sum() / max(1, read.sum())), int(past.sum()), int(read.sum())


def replay_checks(pre_points: np.ndarray, part_of: np.ndarray, motions: dict[int, np.ndarray], pre: RGBDFrame,
                  post_points: np.ndarray, post: RGBDFrame, cfg: SelfCheckConfig) -> list[Check]:
    """The estimated joints replayed both ways.

    Forward: the dense pre cloud, each point moved with its part (``part_of``, ``motions``: part
    -> 4x4 world motion pre -> post; parts without one stay), against what the post frame saw
    along the same rays. Backward: the dense post cloud against what the pre frame saw, a post
    point being excused when some part's inverse motion carries it back onto that part's pre
    points, or to within ``arrival_depth_m`` of them where the pre frame did not see past it (it
    arrived with the part: a face of it the pre frame saw, or one it could not see). A surface the motion revealed or hid contradicts nothing;
    a model of another object, camera pose or depth image does.
    """
    predicted = pre_points.copy()
    arrived = np.zeros(len(post_points), bool)
    _, z_post = observed_depth(pre, post_points)
    near = np.maximum(cfg.replay_surface_m, cfg.replay_surface_z2 * z_post ** 2)  # two readings of one surface
    for part, T in motions.items():
        mine = part_of == part
        predicted[mine] = apply(T, pre_points[mine])
        if mine.any():
            back = apply(np.linalg.inv(T), post_points)
            d = cKDTree(pre_points[mine]).query(back, distance_upper_bound=max(float(near.max()), cfg.arrival_depth_m))[0]
            arrived |= d <= near
            behind = (d <= cfg.arrival_depth_m) & ~arrived
            if behind.any():
                _, past = _seen_past(back[behind], pre, cfg.replay_surface_m, cfg.replay_surface_z2)
                arrived[np.flatnonzero(behind)[~past]] = True
    checks = []
    for name, share, n_past, n_read, frame, tolerance in (
            ("replay, pre to post", *_seen_past_share(predicted, post, cfg.replay_surface_m, cfg.replay_surface_z2), "post",
             cfg.max_replay_contradicted),
            ("replay, post to pre", *_seen_past_share(post_points, pre, cfg.replay_surface_m, cfg.replay_surface_z2,
                                                      arrived), "pre",
             cfg.max_arrival_contradicted)):
        checks.append(Check(name, share <= tolerance, share, tolerance, "share",
                            f"the {frame} frame sees more than {1000 * cfg.replay_surface_m:.0f} mm (or {1000 * cfg.replay_surface_z2:.0f} "
                            f"mm x depth^2 in m, where larger) past {n_past} of "
                            f"the {n_read} {'moved pre' if frame == 'post' else 'post'} points in its view"))
    return checks
