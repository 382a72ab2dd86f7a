"""Procedural articulated assets: primitive pieces per link, watertight meshes, URDF export.

A generated object is a tree of links. Each link is a set of primitive pieces (boxes and
cylinders, optionally subtracted) in the *object* frame: x forward (the side facing the robot),
y left, z up, origin at the centre of the footprint on the floor. Visual meshes are the boolean
union of a link's pieces per colour, so every mesh is closed; collision geometry is the primitive
pieces themselves, so a drawer can slide inside its carcass in a physics engine.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from siam.errors import InvalidInputError
from siam.types import JointType, unit

DENSITY_KG_M3 = 400.0  # a light wood/particle-board; sets link masses for simulation


@dataclass(frozen=True)
class Piece:
    """A box (``size`` = full extents) or a z-aligned cylinder (``size`` = radius, radius, height)."""

    kind: str  # "box" | "cylinder"
    size: tuple[float, float, float]
    T_object_piece: np.ndarray  # 4x4, object frame
    rgba: tuple[float, float, float, float]
    cut: bool = False  # subtract from the link's union instead of adding
    collide: bool = True

    def mesh(self) -> trimesh.Trimesh:
        if self.kind == "box":
            m = trimesh.creation.box(extents=self.size)
        elif self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=self.size[0], height=self.size[2], sections=32)
        else:
            raise ValueError(f"unknown piece kind {self.kind!r}")
        m.apply_transform(self.T_object_piece)
        return m


@dataclass(frozen=True)
class Handle:
    """A graspable spot: ``point`` on the handle, ``normal`` pointing away from the part (object frame)."""

    point: np.ndarray
    normal: np.ndarray


@dataclass
class Link:
    name: str
    pieces: list[Piece] = field(default_factory=list)
    handles: list[Handle] = field(default_factory=list)


@dataclass(frozen=True)
class JointSpec:
    """A joint in the object frame at the object's rest state (all joints at 0)."""

    name: str
    type: JointType
    parent: str
    child: str
    origin: np.ndarray  # 3, object frame: hinge point (revolute) or child frame origin (prismatic)
    axis: np.ndarray  # 3 unit, object frame; positive motion opens the part
    lower: float
    upper: float
    damping: float = 0.5
    friction: float = 0.05


@dataclass
class Asset:
    """A procedurally generated articulated object with its ground-truth annotations."""

    name: str
    category: str
    links: list[Link]
    joints: list[JointSpec]
    initial_state: dict[str, float] = field(default_factory=dict)

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(name)

    def joint_of_child(self, child: str) -> JointSpec | None:
        return next((j for j in self.joints if j.child == child), None)

    def scaled(self, factor: float) -> Asset:
        """The same object scaled uniformly about the object-frame origin (prismatic limits too)."""
        S = np.diag([factor, factor, factor, 1.0])

        def piece(p: Piece) -> Piece:
            T = p.T_object_piece.copy()
            T[:3, 3] *= factor
            return Piece(p.kind, tuple(v * factor for v in p.size), T, p.rgba, p.cut, p.collide)

        links = [Link(l.name, [piece(p) for p in l.pieces],
                      [Handle(np.asarray(h.point) * factor, np.asarray(h.normal)) for h in l.handles]) for l in self.links]
        joints = [JointSpec(j.name, j.type, j.parent, j.child, (S[:3, :3] @ j.origin), j.axis,
                            j.lower * (factor if j.type is JointType.PRISMATIC else 1.0),
                            j.upper * (factor if j.type is JointType.PRISMATIC else 1.0), j.damping, j.friction)
                  for j in self.joints]
        return Asset(self.name, self.category, links, joints, dict(self.initial_state))

    def translated(self, offset) -> Asset:
        """The same object moved by ``offset`` (object frame, m): pieces, handles and joints."""
        offset = np.asarray(offset, float)

        def piece(p: Piece) -> Piece:
            T = p.T_object_piece.copy()
            T[:3, 3] += offset
            return Piece(p.kind, p.size, T, p.rgba, p.cut, p.collide)

        links = [Link(l.name, [piece(p) for p in l.pieces],
                      [Handle(np.asarray(h.point) + offset, np.asarray(h.normal)) for h in l.handles]) for l in self.links]
        joints = [JointSpec(j.name, j.type, j.parent, j.child, np.asarray(j.origin) + offset, j.axis, j.lower, j.upper,
                            j.damping, j.friction) for j in self.joints]
        return Asset(self.name, self.category, links, joints, dict(self.initial_state))

    @property
    def extent(self) -> np.ndarray:
        """Axis-aligned bounds (2 x 3) of every piece, object frame, rest state."""
        bounds = np.array([p.mesh().bounds for link in self.links for p in link.pieces if not p.cut])
        return np.stack([bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)])


# --- piece helpers --------------------------------------------------------------------------


def translation(xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


def box(center, size, rgba, **kw) -> Piece:
    return Piece("box", tuple(float(s) for s in size), translation(center), tuple(rgba), **kw)


def box_between(lo, hi, rgba, **kw) -> Piece:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return box((lo + hi) / 2, hi - lo, rgba, **kw)


def cylinder(center, radius, height, axis, rgba, **kw) -> Piece:
    """A cylinder of ``height`` along ``axis`` ("x", "y" or "z") centred at ``center``."""
    R = {"x": trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]),
         "y": trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]),
         "z": np.eye(4)}[axis]
    T = translation(center) @ R
    return Piece("cylinder", (float(radius), float(radius), float(height)), T, tuple(rgba), **kw)


def bar_handle(center, along: str, length: float, outward, rgba, radius=0.007, standoff=0.025) -> tuple[list[Piece], Handle]:
    """A bar handle: a rod of ``length`` along ``along`` held ``standoff`` in front of a face.

    ``center`` is on the face; ``outward`` is the face normal (object frame, axis-aligned).
    """
    center, outward = np.asarray(center, float), unit(outward)
    rod_center = center + outward * standoff
    axis_vec = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}[along]
    pieces = [cylinder(rod_center, radius, length, along, rgba)]
    for s in (-1, 1):
        foot = center + axis_vec * s * (length / 2 - 0.012) + outward * (standoff / 2 + 0.002)
        size = np.full(3, 0.012)
        size[np.argmax(np.abs(outward))] = standoff + 0.004
        pieces.append(box(foot, size, rgba))
    return pieces, Handle(rod_center, outward)


def knob_handle(center, outward, rgba, radius=0.014, length=0.03) -> tuple[list[Piece], Handle]:
    center, outward = np.asarray(center, float), unit(outward)
    along = "xyz"[int(np.argmax(np.abs(outward)))]
    tip = center + outward * length
    pieces = [cylinder(center + outward * length / 2, radius * 0.55, length, along, rgba),
              cylinder(tip - outward * 0.006, radius, 0.012, along, rgba)]
    return pieces, Handle(tip - outward * 0.006, outward)


def recessed_grip(center, along: str, length: float, outward, rgba, height=0.025, depth=0.012) -> tuple[list[Piece], Handle]:
    """A groove cut into a front (no handle stands out): the fingers hook into it."""
    center, outward = np.asarray(center, float), unit(outward)
    size = np.full(3, height)
    size["xyz".index(along)] = length
    size[int(np.argmax(np.abs(outward)))] = 2 * depth
    return [box(center, size, rgba, cut=True, collide=False)], Handle(center - outward * depth / 2, outward)


def make_handle(style: str, center, along: str, length: float, outward, rgba):
    """A handle of ``style``: "bar", "knob", "flat" (a thin edge pull), "recessed" (a groove cut
    into the front) or "edge" (nothing: the fingers pinch the front where ``center`` is, near
    its free edge)."""
    if style == "recessed":
        return recessed_grip(center, along, length, outward, rgba)
    if style == "edge":
        return [], Handle(np.asarray(center, float), unit(outward))
    if style == "bar":
        return bar_handle(center, along, length, outward, rgba)
    if style == "knob":
        return knob_handle(center, outward, rgba)
    if style == "flat":
        return bar_handle(center, along, length, outward, rgba, radius=0.005, standoff=0.015)
    raise InvalidInputError(f"handle style: expected one of bar, knob, flat, recessed, edge; got {style!r}")


# --- meshing --------------------------------------------------------------------------------


def _boolean(meshes: list[trimesh.Trimesh], cuts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    merged = meshes[0] if len(meshes) == 1 else trimesh.boolean.union(meshes, engine="manifold")
    if cuts:
        merged = trimesh.boolean.difference([merged, *cuts], engine="manifold")

    return merged


def link_meshes(link: Link) -> list[tuple[trimesh.Trimesh, tuple[float, ...]]]:
    """Closed visual meshes of a link, one per colour, in the object frame (rest state)."""
    cuts = [p.mesh() for p in link.pieces if p.cut]
    groups: dict[tuple[float, ...], list[trimesh.Trimesh]] = {}
    for p in link.pieces:
        if not p.cut:
            groups.setdefault(p.rgba, []).append(p.mesh())
    return [(_boolean(ms, cuts), rgba) for rgba, ms in groups.items()]


def _inertial(meshes: list[trimesh.Trimesh], T_object_link: np.ndarray):
    import yourdfpy

    solid = trimesh.util.concatenate(meshes)
    solid.apply_transform(np.linalg.inv(T_object_link))
    solid.density = DENSITY_KG_M3
    mass = max(float(solid.mass), 0.05)
    com = solid.center_mass
    inertia = solid.moment_inertia * (mass / max(float(solid.mass), 1e-9))
    # Keep the tensor positive definite for thin panels.
    inertia = inertia + np.eye(3) * 1e-5
    return yourdfpy.Inertial(origin=translation(com), mass=mass, inertia=inertia)


def write_urdf(asset: Asset, folder: Path) -> Path:
    """Write ``asset`` as ``folder/object.urdf`` with ``folder/meshes/*.obj`` (relative paths).

    Built from yourdfpy's typed objects and re-loaded before it is returned.

    Returns:
        The URDF path.
    """
    import yourdfpy

    folder = Path(folder)
    (folder / "meshes").mkdir(parents=True, exist_ok=True)
    T_object_link = {asset.links[0].name: np.eye(4)}
    for j in asset.joints:
        T_object_link[j.child] = T_object_link[j.parent] @ translation(j.origin - _origin_in_object(asset, j.parent))
    links, materials = [], {}
    for link in asset.links:
        T_link_object = np.linalg.inv(T_object_link[link.name])
        visuals, solids = [], []
        for k, (mesh, rgba) in enumerate(link_meshes(link)):
            solids.append(mesh)
            local = mesh.copy()
            local.apply_transform(T_link_object)
            rel = f"meshes/{link.name}_{k}.obj"
            local.export(folder / rel)
            mat_name = "rgba_" + "_".join(f"{c:.3f}" for c in rgba)
            materials[mat_name] = yourdfpy.Material(name=mat_name, color=yourdfpy.Color(rgba=np.array(rgba)))
            visuals.append(yourdfpy.Visual(
                name=f"{link.name}_visual_{k}",
                geometry=yourdfpy.Geometry(mesh=yourdfpy.Mesh(filename=rel)),
                material=yourdfpy.Material(name=mat_name),
            ))
        collisions = []
        for k, p in enumerate(q for q in link.pieces if q.collide and not q.cut):
            origin = T_link_object @ p.T_object_piece
            geom = (yourdfpy.Geometry(box=yourdfpy.Box(size=np.array(p.size))) if p.kind == "box"
                    else yourdfpy.Geometry(cylinder=yourdfpy.Cylinder(radius=p.size[0], length=p.size[2])))
            collisions.append(yourdfpy.Collision(name=f"{link.name}_collision_{k}", origin=origin, geometry=geom))
        links.append(yourdfpy.Link(name=link.name, visuals=visuals, collisions=collisions,
                                   inertial=_inertial(solids, T_object_link[link.name])))
    joints = []
    for j in asset.joints:
        origin = translation(j.origin - _origin_in_object(asset, j.parent))
        joints.append(yourdfpy.Joint(
            name=j.name, type=j.type.value, parent=j.parent, child=j.child, origin=origin,
            axis=np.asarray(j.axis, float),
            limit=yourdfpy.Limit(effort=100.0, velocity=2.0, lower=float(j.lower), upper=float(j.upper)),
            dynamics=yourdfpy.Dynamics(damping=j.damping, friction=j.friction),
        ))
    robot = yourdfpy.Robot(name=asset.name, links=links, joints=joints, materials=list(materials.values()))
    # The null filename handler writes mesh paths exactly as given: relative to the URDF.
    urdf = yourdfpy.URDF(robot=robot, load_meshes=False, build_scene_graph=False,
                         filename_handler=yourdfpy.filename_handler_null)
    path = folder / "object.urdf"
    urdf.write_xml_file(str(path))
    # Re-load from disk and validate: proves the relative paths resolve and the file parses.
    loaded = yourdfpy.URDF.load(str(path), load_meshes=True, build_scene_graph=True)
    if not loaded.validate():
        raise InvalidInputError(f"{path}: generated URDF for {asset.name!r} failed yourdfpy validation")
    return path


def _origin_in_object(asset: Asset, link_name: str) -> np.ndarray:
    """Where the frame of ``link_name`` sits in the object frame (a chain of joint origins)."""
    j = asset.joint_of_child(link_name)
    return np.zeros(3) if j is None else np.asarray(j.origin, float)
