"""Perception: object clouds, scene flow, motion-geometry part segmentation."""

from siam.perceive.stage import PerceiveConfig, SegmentConfig, run, without_trajectory

__all__ = ["PerceiveConfig", "SegmentConfig", "run", "without_trajectory"]
