"""The replay checks of ``siam model``'s self-check, on rendered fixtures."""

import numpy as np

from siam.geometry import joint_transform
from siam.perceive.cloud import object_cloud
from siam.selfcheck import SelfCheckConfig, replay_checks
from siam.types import JointType
from test_reconstruct import FLOOR, box, frame, look_at

CARCASS = [box((0.0, -0.2, 0.0), (0.02, 0.2, 0.5)), box((0.0, -0.2, 0.0), (0.4, -0.18, 0.5)),
           box((0.0, 0.18, 0.0), (0.4, 0.2, 0.5)), box((0.0, -0.2, 0.0), (0.4, 0.2, 0.02)),
           box((0.0, -0.2, 0.48), (0.4, 0.2, 0.5))]
DOOR = box((0.4, -0.2, 0.0), (0.43, 0.2, 0.5))  # 3 cm thick
HINGE = (np.array([0.0, 0.0, 1.0]), np.array([0.43, -0.2, 0.0]))


def _replay(true_angle: float, model_angle: float) -> dict[str, float]:
    """Pre and post frames of a door swung ``true_angle`` (rad), replayed with ``model_angle``."""
    T = look_at(np.array([1.3, 0.5, 0.9]), [0.3, -0.1, 0.25])
    moved = joint_transform(JointType.REVOLUTE, *HINGE, true_angle)
    pre, post = frame([*CARCASS, DOOR, FLOOR], T), frame([*CARCASS, DOOR.copy().apply_transform(moved), FLOOR], T, t=1.0)
    pre_points, post_points = object_cloud(pre).dense.points, object_cloud(post).dense.points
    part_of = np.where(pre_points[:, 0] > 0.405, 1, 0)
    motions = {1: joint_transform(JointType.REVOLUTE, *HINGE, model_angle)}
    checks = replay_checks(pre_points, part_of, motions, pre, post_points, post, SelfCheckConfig())
    return {c.name: c.value for c in checks}


def test_a_door_swung_wide_shows_its_inside_face_and_still_replays():
    """Swung 100 degrees, the door shows the post camera its inside face, which the pre frame
    could not see: carried back by the right joint it lands a door's thickness behind the front
    the pre frame saw. It arrived with the door and contradicts nothing."""
    right = _replay(np.radians(-100.0), np.radians(-100.0))
    assert right["replay, post to pre"] < 0.02
    assert right["replay, pre to post"] < 0.05


def test_a_wrong_door_angle_still_fails_the_replay():
    """The same capture replayed with a joint 40 degrees short: the door's post points stand
    where the pre frame saw free space, and no inverse motion carries them onto the door."""
    wrong = _replay(np.radians(-100.0), np.radians(-60.0))
    assert wrong["replay, post to pre"] > SelfCheckConfig().max_arrival_contradicted
