"""Where the mobile base stands: for the observation, for each grasp, and the path between.

Pure geometry: candidate base poses (x, y, yaw, lift) in the order they are tried, and the
waypoints of a drive that goes around the object rather than through it. Whether the arm can
take a pose from a candidate is the caller's IK check.
"""

from __future__ import annotations

import numpy as np

from siam.sim.robot import LIFT_RANGE, MOUNT_Z, base_pose_facing
from siam.types import unit

VIEW_AZIMUTHS_DEG = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)
"""Sides the robot looks from, relative to the side facing where it starts."""
VIEW_MARGINS = (0.65, 0.9)
"""Share of the image the object's box may fill: a lid or a drop-down door opens out of its box,
so a view with room around the object comes first."""
VIEW_ELEVATIONS_DEG = (30.0, 20.0, 40.0, 10.0, 50.0, 0.0)
MIN_VIEW_DISTANCE_M = 0.4  # a small object is seen from at least this far (the cloud starts at 0.15 m)
MAX_VIEW_RANGE_M = 2.9  # every corner of the faces a view sees nearer than this (the sensor reads to 3 m)
LIFT_TRAVEL = (MOUNT_Z + LIFT_RANGE[0], MOUNT_Z + LIFT_RANGE[1])  # height of the arm's base link (m)
EYE_STANDOFF_M = 0.30  # the wrist camera this far ahead of the shoulder, horizontally
EYE_ABOVE_SHOULDER_M = 0.15
GRASP_STANDOFFS_M = (0.52, 0.45, 0.60, 0.38, 0.68)
GRASP_LATERALS_M = (0.0, 0.12, -0.12, 0.24, -0.24)
CLEARANCE_M = 0.6  # radius beyond the object's outline of the circle the base drives round it on
MIN_CLEARANCE_M = 0.2  # a straight drive keeps the arm's base this far outside the outline


def side_toward(center: np.ndarray, start_xy: np.ndarray, azimuth_deg: float) -> np.ndarray:
    """Unit horizontal direction from the object's centre, ``azimuth_deg`` around z from the side
    facing the robot's start."""
    toward = np.array([start_xy[0] - center[0], start_xy[1] - center[1], 0.0])
    toward = unit(toward) if np.linalg.norm(toward) > 1e-6 else np.array([-1.0, 0.0, 0.0])
    c, s = np.cos(np.radians(azimuth_deg)), np.sin(np.radians(azimuth_deg))
    return np.array([c * toward[0] - s * toward[1], s * toward[0] + c * toward[1], 0.0])


def view_direction(horizontal: np.ndarray, elevation_deg: float) -> np.ndarray:
    """Unit direction from the object's centre to the camera: the horizontal ``horizontal``
    raised ``elevation_deg`` above it."""
    e = np.radians(elevation_deg)
    return np.cos(e) * unit(np.array([horizontal[0], horizontal[1], 0.0])) + np.sin(e) * np.array([0.0, 0.0, 1.0])


def base_for_eye(eye: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Base joints from which the wrist camera at ``eye``, looking back along ``direction``
    (object to camera), is a comfortable reach."""
    facing = -np.array([direction[0], direction[1], 0.0])
    return base_pose_facing(eye, facing, EYE_STANDOFF_M, -EYE_ABOVE_SHOULDER_M)


def grasp_bases(point: np.ndarray, approach: np.ndarray, pull: np.ndarray, current_xy: np.ndarray):
    """Candidate base joints for grasping at ``point`` along ``approach`` and then moving along
    ``pull``, nearest to a comfortable reach first. The robot faces along the approach; a
    vertical approach (a lid from above) faces from where the base stands now."""
    facing = np.array([approach[0], approach[1], 0.0])
    if np.linalg.norm(facing) < 0.3:
        facing = np.array([point[0] - current_xy[0], point[1] - current_xy[1], 0.0])
    facing = unit(facing)
    # Stand where the part's motion goes, not only where it starts.
    target = np.asarray(point, float) + 0.5 * 0.15 * np.array([pull[0], pull[1], 0.0])
    for standoff in GRASP_STANDOFFS_M:
        for lateral in GRASP_LATERALS_M:
            yield base_pose_facing(target, facing, standoff, 0.05, lateral)


class Footprint:
    """The object's outline on the floor (the convex hull of its surface, from above)."""

    def __init__(self, points_xy: np.ndarray) -> None:
        from scipy.spatial import ConvexHull

        hull = ConvexHull(np.asarray(points_xy, float)[:, :2])
        self.equations = hull.equations  # n . p + d <= 0 inside
        self.center = np.asarray(points_xy, float)[hull.vertices, :2].mean(axis=0)
        self.radius = float(np.max(np.linalg.norm(np.asarray(points_xy)[hull.vertices, :2] - self.center, axis=1)))

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """A lower bound on each point's distance outside the outline (negative inside), m."""
        xy = np.atleast_2d(xy)
        return np.max(xy @ self.equations[:, :2].T + self.equations[:, 2], axis=1)


def drive_waypoints(start: np.ndarray, goal: np.ndarray, footprint: Footprint) -> list[np.ndarray]:
    """Base poses from ``start`` to ``goal`` (x, y, yaw, lift) that never take the base over the
    object: straight when the line keeps ``MIN_CLEARANCE_M`` outside its outline, else out to a
    circle ``CLEARANCE_M`` beyond it, around, and back in. Each pose's yaw is reached on the way."""
    a, b = np.asarray(start, float), np.asarray(goal, float)
    line = a[None, :2] + np.linspace(0.0, 1.0, 50)[:, None] * (b[:2] - a[:2])[None, :]
    if np.all(footprint.clearance(line) >= min(MIN_CLEARANCE_M, footprint.clearance(a[:2])[0],
                                                footprint.clearance(b[:2])[0]) - 1e-9):
        return [b]
    c, R = footprint.center, footprint.radius + CLEARANCE_M
    ang_a, ang_b = (float(np.arctan2(p[1] - c[1], p[0] - c[0])) for p in (a, b))
    sweep = (ang_b - ang_a + np.pi) % (2 * np.pi) - np.pi
    steps = max(2, int(np.ceil(abs(sweep) / np.radians(20))))
    points = []
    for k in range(steps + 1):
        ang = ang_a + sweep * k / steps
        xy = c + R * np.array([np.cos(ang), np.sin(ang)])
        points.append(np.array([xy[0], xy[1], ang + np.pi, a[3] + (b[3] - a[3]) * k / steps]))
    return [*points, b]
