"""Shape reconstruction: TSDF fusion of every frame in the pre-interaction configuration, space
carving, watertight meshing, and the split into per-part meshes."""

from siam.reconstruct.fusion import ReconstructConfig, Reconstruction, reconstruct

__all__ = ["ReconstructConfig", "Reconstruction", "reconstruct"]
