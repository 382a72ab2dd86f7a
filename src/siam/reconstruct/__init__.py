"""Shape reconstruction: TSDF fusion of every frame in the pre-interaction configuration, space
carving, watertight meshing, and the split into per-part meshes."""

from siam.reconstruct.fusion import ReconstructConfig, reconstruct
from siam.reconstruct.stage import config_of, run

__all__ = ["ReconstructConfig", "config_of", "reconstruct", "run"]
