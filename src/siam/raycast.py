"""Ray casting on triangle meshes (Open3D / Embree): one scene builder, one set of pinhole rays."""

from __future__ import annotations

import numpy as np

from siam.types import CameraIntrinsics


def mesh_scene(meshes: list):
    """An Open3D ``RaycastingScene`` holding ``meshes`` (trimesh), geometry id = list index."""
    import open3d as o3d
    import open3d.core as o3c

    scene = o3d.t.geometry.RaycastingScene()
    for mesh in meshes:
        scene.add_triangles(o3c.Tensor(np.asarray(mesh.vertices, np.float32)), o3c.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene


def camera_rays(K: CameraIntrinsics, T_world_cam: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World origins and directions of the rays through pixels ``(u, v)`` (full-resolution pixel
    coordinates, OpenCV camera: x right, y down, z forward). Directions are not normalised: a
    ray's hit distance is the depth along the camera's z axis."""
    cam = np.stack([(np.ravel(u) - K.cx) / K.fx, (np.ravel(v) - K.cy) / K.fy, np.ones(np.size(u))], axis=1)
    dirs = cam @ T_world_cam[:3, :3].T
    return np.broadcast_to(T_world_cam[:3, 3], dirs.shape), dirs
