"""The reconstruct stage: a capture, its perception and kinematic model -> closed whole and
per-part meshes (a :class:`siam.artifacts.Reconstruction`)."""

from __future__ import annotations

import time
from dataclasses import replace

from siam.artifacts import KinematicModel, Perception, Reconstruction
from siam.outputs import config_doc
from siam.reconstruct.fusion import ReconstructConfig, reconstruct
from siam.types import Capture


def run(capture: Capture, perception: Perception, kinematics: KinematicModel, cfg: ReconstructConfig) -> Reconstruction:
    """Fuse every frame of ``capture`` in the pre-interaction configuration and split the closed
    surface into the base and the moving parts of ``kinematics``.

    Raises:
        EstimationError: nothing to reconstruct (no occupied voxel).
    """
    t = time.perf_counter()
    recon = reconstruct(capture, perception.points, kinematics.part_labels, kinematics.part_joints, perception.cut, cfg,
                        post_points=perception.dense_post)
    return replace(recon, timing_s=recon.timing_s | {"total": time.perf_counter() - t}, config=config_of(capture, cfg))


def config_of(capture: Capture, cfg: ReconstructConfig) -> dict:
    """What the stage's result depends on besides its inputs, as its artifact records it."""
    return {"reconstruct": config_doc(cfg), "trajectory": "used" if capture.trajectory is not None else "none"}
