"""Kinematic induction: joint type, axis and state from a part's motion (paper Eq. 5-12)."""

from siam.kinematics.induce import GraspHint
from siam.kinematics.solver import KinematicsConfig
from siam.kinematics.stage import config_of, run

__all__ = ["GraspHint", "KinematicsConfig", "config_of", "run"]
