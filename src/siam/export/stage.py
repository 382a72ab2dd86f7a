"""The export stage: a reconstruction and its kinematic model -> a URDF folder (with the replay
spec ``siam verify`` re-renders against the observation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from siam.artifacts import KinematicModel, Reconstruction, part_links
from siam.errors import EstimationError
from siam.export.urdf import ExportConfig, ExportPart, ExportResult, export_urdf
from siam.export.verify import ReplaySpec, write_replay
from siam.mjcf import write_mujoco_model
from siam.types import RGBDFrame


def run(reconstruction: Reconstruction, kinematics: KinematicModel, post: RGBDFrame, observed: np.ndarray,
        folder: Path, cfg: ExportConfig, what: str = "model", depth_noise_z2: float | None = None) -> ExportResult:
    """Write ``folder/object.urdf``, its meshes, the same model as MuJoCo MJCF with its colours
    (``object_mujoco.xml``) and ``replay.json``.

    Args:
        post: the post-interaction frame, the view the replay re-renders.
        observed: the dense post-interaction object cloud the replay is scored against.
        depth_noise_z2: the capture's measured depth noise (sigma / depth^2), for the replay's tolerance.

    Raises:
        EstimationError: the reconstruction has no static base.
    """
    links = part_links(reconstruction)
    if "base" not in links:
        raise EstimationError(f"{what}: the reconstruction has no static base to export")
    colours = reconstruction.colours
    movable = [ExportPart(name, reconstruction.parts[k], kinematics.part_joints[k], colours.get(k))
               for name, k in links.items() if name != "base"]
    result = export_urdf(reconstruction.parts[0], movable, folder, reconstruction.T_world_base, cfg,
                         base_colours=colours.get(0))
    write_mujoco_model(result.urdf)
    write_replay(folder, ReplaySpec(K=post.K, T_world_cam=post.T_world_cam, T_world_base=reconstruction.T_world_base,
                                    joint_states={result.joint_names[p.name]: p.joint.delta for p in movable},
                                    observed=observed, depth_noise_z2=depth_noise_z2))
    return result
