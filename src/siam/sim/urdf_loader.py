"""Add a URDF's link tree to a MuJoCo ``MjSpec`` body by body (one loader for robot and objects).

MuJoCo's own URDF import fuses the root into the world, drops visual geoms by default and does
not resolve ``package://``; building the bodies ourselves keeps visuals, materials, mimic joints
and link names, and reads any mesh format trimesh reads (the vertices go in as data).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import trimesh

from siam.errors import ObjectFormatError
from siam.urdf_io import load_urdf, resolve_relative

VISUAL_GROUP = 1


@dataclass
class LoadedTree:
    """What :func:`add_urdf` created: MuJoCo names keyed by URDF names."""

    bodies: dict[str, str] = field(default_factory=dict)  # link -> body
    joints: dict[str, str] = field(default_factory=dict)  # movable joint -> mj joint
    joint_child: dict[str, str] = field(default_factory=dict)  # movable joint -> child link
    parent_link: dict[str, str] = field(default_factory=dict)  # link -> parent link
    root: str = ""


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def _mesh_data(filename: str, scale, urdf_path: Path) -> trimesh.Trimesh:
    if not Path(filename).is_file():
        raise ObjectFormatError(f"{urdf_path}: mesh {filename} referenced by the URDF does not exist")
    try:
        mesh = trimesh.load(filename, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise ObjectFormatError(f"{urdf_path}: mesh {filename} cannot be read: {exc}") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ObjectFormatError(f"{urdf_path}: mesh {filename} holds no triangles")
    if scale is not None:
        mesh.apply_scale(np.broadcast_to(np.asarray(scale, float), (3,)))
    return mesh


def add_urdf(
    spec: mujoco.MjSpec,
    parent: mujoco.MjsBody,
    urdf_path: Path,
    prefix: str,
    T_parent_root: np.ndarray,
    *,
    filename_handler: Callable[[str], str] | None = None,
    joint_damping_min: float = 0.0,
    gravcomp: bool = False,
    default_rgba=(0.7, 0.7, 0.7, 1.0),
    triangle_inequality: bool = False,
    scale: float = 1.0,
    estimate_inertia: bool = False,
) -> LoadedTree:
    """Add every link of the URDF at ``urdf_path`` below ``parent`` (visual geoms only).

    Args:
        spec: the scene being built.
        parent: body the URDF's root link is fixed to.
        urdf_path: the URDF file; relative mesh paths resolve against its folder.
        prefix: prepended to every MuJoCo name, to keep several models apart.
        T_parent_root: pose of the root link in ``parent``'s frame.
        filename_handler: maps a URDF mesh filename to a path (e.g. for ``package://``).
        joint_damping_min: lower bound on joint damping (N m s/rad or N s/m).
        gravcomp: compensate gravity on every body (robots holding themselves up).
        triangle_inequality: reject inertias that break the triangle inequality (off by default:
            the scene compiles with ``balanceinertia``, and the xArm's shipped inertias break it).
        scale: metres per URDF length unit (PartNet-Mobility objects come normalised): lengths,
            meshes and prismatic limits are scaled, masses kept, inertias scaled with the square.
        estimate_inertia: give a link without ``<inertial>`` the mass and inertia of its visual
            surfaces' convex hull (else a 1 g placeholder).

    Raises:
        ObjectFormatError: the file fails :func:`siam.urdf_io.validate_urdf` (every problem
            named: two parents, cycles, non-finite numbers, bad masses, missing meshes...), or
            a mesh cannot be read.
    """
    urdf_path = Path(urdf_path)
    handler = filename_handler or (lambda fname: resolve_relative(fname, urdf_path.parent))
    # Validated before MuJoCo sees it: a link with two parents or a NaN crashes engines.
    checked, urdf = load_urdf(urdf_path, meshes="resolve", filename_handler=handler,
                              triangle_inequality=triangle_inequality)
    builder = _TreeBuilder(spec, urdf.robot, urdf_path, prefix, handler, joint_damping_min, gravcomp, default_rgba,
                           LoadedTree(root=checked.root), scale, estimate_inertia)
    root_body = parent.add_body(name=f"{prefix}{checked.root}", pos=T_parent_root[:3, 3],
                                quat=_quat_wxyz(T_parent_root[:3, :3]))
    builder.add_link(root_body, builder.links[checked.root])
    return builder.tree


def _has_inertial(link) -> bool:
    return link.inertial is not None and link.inertial.mass is not None and link.inertial.mass > 0


def _set_inertial(body: mujoco.MjsBody, link, gravcomp: bool, scale: float = 1.0) -> None:
    """The link's mass and full inertia tensor (a tiny placeholder where it has none), and gravity compensation."""
    if _has_inertial(link):
        T = link.inertial.origin if link.inertial.origin is not None else np.eye(4)
        inertia = np.asarray(link.inertial.inertia if link.inertial.inertia is not None else np.eye(3) * 1e-4)
        inertia = inertia * scale**2
        body.mass = float(link.inertial.mass)
        body.ipos = T[:3, 3] * scale
        # MuJoCo takes the full inertia tensor in the inertial frame's orientation.
        I = T[:3, :3] @ inertia @ T[:3, :3].T
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        body.explicitinertial = True
    else:
        body.mass, body.fullinertia, body.explicitinertial = 1e-3, [1e-6, 1e-6, 1e-6, 0, 0, 0], True
    body.gravcomp = 1.0 if gravcomp else 0.0


ESTIMATED_DENSITY_KG_M3 = 400.0
"""Density of a link without an ``<inertial>`` (wood and chipboard furniture, as the export assumes)."""


def _estimate_inertial(body: mujoco.MjsBody, surfaces: list[trimesh.Trimesh]) -> None:
    """Mass, centre and inertia of a link the URDF gives none (PartNet-Mobility gives none): its
    visual surfaces' convex hull, solid at ``ESTIMATED_DENSITY_KG_M3``. A nearly massless part
    makes the grasp constraint soft: the hand would drift centimetres off the part it holds."""
    if not surfaces:
        return
    try:
        hull = trimesh.util.concatenate(surfaces).convex_hull
        volume = float(hull.volume)
    except Exception:  # qhull fails on flat or degenerate point sets
        return
    if not np.isfinite(volume) or volume <= 1e-9:
        return
    mass = max(ESTIMATED_DENSITY_KG_M3 * volume, 0.05)
    inertia = hull.moment_inertia * (mass / float(hull.mass)) + np.eye(3) * 1e-6
    body.mass, body.ipos = mass, hull.center_mass
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    body.explicitinertial = True


def _joint_kwargs(j, name: str, joint_damping_min: float, scale: float = 1.0) -> dict:
    """``MjsBody.add_joint`` arguments for a movable URDF joint: type, axis, limits (a prismatic
    one's in scaled lengths), damping, friction."""
    axis = np.asarray(j.axis if j.axis is not None else [1.0, 0, 0], float)
    kw = dict(name=name, axis=axis / np.linalg.norm(axis),
              type=mujoco.mjtJoint.mjJNT_SLIDE if j.type == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE)
    if j.type != "continuous" and j.limit is not None and j.limit.lower is not None and j.limit.upper is not None:
        unit = scale if j.type == "prismatic" else 1.0
        kw.update(range=[j.limit.lower * unit, j.limit.upper * unit], limited=mujoco.mjtLimited.mjLIMITED_TRUE)
    else:
        kw.update(limited=mujoco.mjtLimited.mjLIMITED_FALSE)
    damping = j.dynamics.damping if j.dynamics is not None and j.dynamics.damping else 0.0
    friction = j.dynamics.friction if j.dynamics is not None and j.dynamics.friction else 0.0
    kw.update(damping=max(float(damping), joint_damping_min), frictionloss=float(friction))
    return kw


@dataclass
class _TreeBuilder:
    """Adds one URDF's links depth first: bodies, inertia, visual geoms and meshes, joints and mimics."""

    spec: mujoco.MjSpec
    robot: Any  # the parsed URDF (yourdfpy's Robot)
    urdf_path: Path
    prefix: str
    handler: Callable[[str], str]
    joint_damping_min: float
    gravcomp: bool
    default_rgba: Any
    tree: LoadedTree
    scale: float = 1.0
    estimate_inertia: bool = False
    mesh_count: int = 0
    links: dict = field(init=False)
    children: dict[str, list] = field(init=False)
    materials: dict = field(init=False)

    def __post_init__(self) -> None:
        self.links = {link.name: link for link in self.robot.links}
        self.children = {}
        for j in self.robot.joints:
            self.children.setdefault(j.parent, []).append(j)
        self.materials = {m.name: m for m in self.robot.materials}

    def add_link(self, body: mujoco.MjsBody, link) -> None:
        """Fill ``body`` from ``link``, then add the links below it."""
        self.tree.bodies[link.name] = body.name
        _set_inertial(body, link, self.gravcomp, self.scale)
        surfaces = [self.add_visual(body, link, k, visual) for k, visual in enumerate(link.visuals)]
        if self.estimate_inertia and not _has_inertial(link):
            _estimate_inertial(body, [m for m in surfaces if m is not None])
        for j in self.children.get(link.name, []):
            self.add_child(body, link, j)

    def rgba_of(self, visual) -> tuple:
        mat = visual.material
        if mat is not None and mat.color is None and mat.name in self.materials:
            mat = self.materials[mat.name]
        if mat is not None and mat.color is not None:
            return tuple(float(c) for c in mat.color.rgba)
        return tuple(self.default_rgba)

    def add_visual(self, body: mujoco.MjsBody, link, k: int, visual) -> trimesh.Trimesh | None:
        """One visual geom (mesh, box, cylinder or sphere), which does not collide; its surface in
        the link frame (None for a geometry it does not know)."""
        T = visual.origin if visual.origin is not None else np.eye(4)
        s = self.scale
        geom_kw = dict(pos=T[:3, 3] * s, quat=_quat_wxyz(T[:3, :3]), rgba=self.rgba_of(visual), contype=0,
                       conaffinity=0, group=VISUAL_GROUP, name=f"{self.prefix}{link.name}_visual_{k}")
        g = visual.geometry
        if g.mesh is not None:
            name, surface = self.add_mesh(g.mesh)
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, **geom_kw)
        elif g.box is not None:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=np.asarray(g.box.size) / 2 * s, **geom_kw)
            surface = trimesh.creation.box(extents=np.asarray(g.box.size) * s)
        elif g.cylinder is not None:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                          size=[g.cylinder.radius * s, g.cylinder.length / 2 * s, 0], **geom_kw)
            surface = trimesh.creation.cylinder(radius=g.cylinder.radius * s, height=g.cylinder.length * s)
        elif g.sphere is not None:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[g.sphere.radius * s, 0, 0], **geom_kw)
            surface = trimesh.creation.icosphere(radius=g.sphere.radius * s, subdivisions=1)
        else:
            return None
        placed = np.eye(4)
        placed[:3, :3], placed[:3, 3] = T[:3, :3], T[:3, 3] * s
        return surface.copy().apply_transform(placed)

    def add_mesh(self, urdf_mesh) -> tuple[str, trimesh.Trimesh]:
        """Read a URDF mesh into the spec (vertices as data); its MuJoCo name and the mesh."""
        mesh = _mesh_data(self.handler(urdf_mesh.filename), urdf_mesh.scale, self.urdf_path)
        if self.scale != 1.0:
            mesh.apply_scale(self.scale)
        name = f"{self.prefix}mesh_{self.mesh_count}"
        self.mesh_count += 1
        self.spec.add_mesh(name=name, uservert=mesh.vertices.astype(np.float32).ravel(),
                           userface=mesh.faces.astype(np.int32).ravel())
        return name, mesh

    def add_child(self, body: mujoco.MjsBody, link, j) -> None:
        """The child body of URDF joint ``j`` (with its MuJoCo joint unless fixed), and everything below it."""
        T = j.origin if j.origin is not None else np.eye(4)
        child = body.add_body(name=f"{self.prefix}{j.child}", pos=T[:3, 3] * self.scale, quat=_quat_wxyz(T[:3, :3]))
        self.tree.parent_link[j.child] = link.name
        if j.type in ("revolute", "continuous", "prismatic"):
            self.add_joint(child, j)
        self.add_link(child, self.links[j.child])

    def add_joint(self, child: mujoco.MjsBody, j) -> None:
        """A movable joint on ``child``, and an equality constraint for a mimic joint."""
        prefix = self.prefix
        child.add_joint(**_joint_kwargs(j, f"{prefix}{j.name}", self.joint_damping_min, self.scale))
        self.tree.joints[j.name] = f"{prefix}{j.name}"
        self.tree.joint_child[j.name] = j.child
        if j.mimic is not None:
            self.spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=f"{prefix}{j.name}",
                                   name2=f"{prefix}{j.mimic.joint}", objtype=mujoco.mjtObj.mjOBJ_JOINT,
                                   data=[(j.mimic.offset or 0.0) * (self.scale if j.type == "prismatic" else 1.0),
                                         j.mimic.multiplier or 1.0] + [0.0] * 10)
