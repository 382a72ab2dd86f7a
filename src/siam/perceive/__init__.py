"""Perception: object clouds, scene flow, motion-geometry part segmentation."""
