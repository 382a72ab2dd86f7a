"""Visual meshes with their colours: OBJ + MTL + PNG, which MuJoCo (through ``object_mujoco.xml``),
PyBullet and mesh viewers read.

The reconstruction colours mesh vertices; engines read colour from a texture. Each face gets one
colour (the mean of its vertices') in its own square cell of a texture atlas, and all three corners
of the face sample the cell's centre. Faces are laid out along a Morton curve of their centroids,
so neighbouring cells hold neighbouring surface and the coarser mipmap levels engines sample at a
distance blend colours that were near each other on the object.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

CELL_PX = 4
"""Texture pixels along a face cell's side (2 where the atlas would exceed ``MAX_TEXTURE_PX``)."""
MAX_TEXTURE_PX = 4096


def _morton_order(points: np.ndarray) -> np.ndarray:
    """Indices of ``points`` along a 3D Morton (Z-order) curve, 10 bits per axis."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    q = ((points - lo) / np.maximum(hi - lo, 1e-9) * 1023).astype(np.uint64)
    code = np.zeros(len(points), np.uint64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return np.argsort(code, kind="stable")


def face_atlas(mesh: trimesh.Trimesh, vertex_colours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H x W x 3 uint8 texture, F x 2 texture coordinates of each face's cell centre)."""
    faces = np.asarray(mesh.faces)
    colours = vertex_colours[faces].astype(np.float64).mean(axis=1)
    order = _morton_order(np.asarray(mesh.triangles_center))
    side = int(np.ceil(np.sqrt(len(faces))))
    cell = CELL_PX if side * CELL_PX <= MAX_TEXTURE_PX else 2
    grid = np.tile(colours.mean(axis=0), (side * side, 1))
    grid[: len(faces)] = colours[order]
    image = np.repeat(np.repeat(grid.reshape(side, side, 3), cell, axis=0), cell, axis=1)
    slot = np.empty(len(faces), np.int64)
    slot[order] = np.arange(len(faces))
    row, col = slot // side, slot % side
    size = side * cell
    uv = np.stack([(col + 0.5) * cell / size, 1.0 - (row + 0.5) * cell / size], axis=1)
    return np.clip(np.round(image), 0, 255).astype(np.uint8), uv


def write_textured_obj(mesh: trimesh.Trimesh, vertex_colours: np.ndarray, path: Path) -> list[Path]:
    """Write ``path`` (OBJ with normals and texture coordinates), ``<stem>.mtl`` and ``<stem>.png``
    beside it; returns the three files."""
    path = Path(path)
    image, uv = face_atlas(mesh, vertex_colours)
    png, mtl = path.with_suffix(".png"), path.with_suffix(".mtl")
    Image.fromarray(image).save(png)
    mtl.write_text(f"newmtl {path.stem}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {png.name}\n")
    v, n = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    f = np.asarray(mesh.faces, np.int64) + 1
    t = np.arange(1, len(f) + 1)
    corners = np.stack([f[:, 0], t, f[:, 0], f[:, 1], t, f[:, 1], f[:, 2], t, f[:, 2]], axis=1)
    # One formatting call per block (a Python loop per line takes seconds on a 300k-face mesh).
    lines = [f"mtllib {mtl.name}", f"o {path.stem}",
             _rows("v %.9f %.9f %.9f", v), _rows("vn %.6f %.6f %.6f", n), _rows("vt %.6f %.6f", uv),
             f"usemtl {path.stem}", _rows("f %d/%d/%d %d/%d/%d %d/%d/%d", corners)]
    path.write_text("\n".join(line for line in lines if line) + "\n")
    return [path, mtl, png]


def _rows(fmt: str, values: np.ndarray) -> str:
    """``values`` (N x k) as N lines of ``fmt``."""
    if len(values) == 0:
        return ""
    return "\n".join([fmt] * len(values)) % tuple(values.ravel().tolist())
