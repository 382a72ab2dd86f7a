"""URDF writer: a static base and one revolute or prismatic child link per estimated part.

The model folder holds ``object.urdf``, ``meshes/<link>.obj`` (visual) and
``meshes/<link>_collision_<k>.obj`` (convex pieces: MuJoCo and PyBullet collide a concave mesh as
its convex hull, so a drawer could not enter its carcass). Frames: the ``base`` link frame is
``T_world_base``; each part's link frame is its joint frame, translated from the base frame to a
point on the axis with no rotation, so that joint position 0 is the pre-interaction configuration.

Collision pieces: V-HACD proposes them, but its hulls can bridge a cavity (a drawer's opening)
or come back hollow; each is clipped to the mesh and cut by planes until it lies within a few
millimetres of the mesh and clear of the movable parts' swept pieces, which are inset slightly.
"""

from __future__ import annotations

import heapq
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import trimesh

from siam.config_check import check_config
from siam.errors import ExportError, InvalidInputError, format_problems
from siam.export.boxes import MovingLink, box_collisions
from siam.export.texture import write_textured_obj
from siam.geometry import apply, joint_transform
from siam.raycast import mesh_scene
from siam.types import JointEstimate, JointType
from siam.urdf_io import parse_xml_strict

URDF_NAME = "object.urdf"
MESH_DIR = "meshes"
BASE_LINK = "base"
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class ExportPart:
    """One movable part to export."""

    name: str
    """Link name, e.g. ``part_1``."""
    mesh: trimesh.Trimesh
    """Watertight mesh, world frame, at the pre-interaction configuration."""
    joint: JointEstimate
    """World-frame joint; ``delta >= 0`` is the observed motion (rad or m)."""
    colours: np.ndarray | None = None
    """V x 3 uint8 RGB of the mesh's vertices (None: an uncoloured visual mesh)."""


@dataclass(frozen=True)
class ExportConfig:
    """How meshes become links, inertials, joint limits and collision pieces."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"box_pitch_m", "max_collision_pieces", "max_convex_hulls",
                                                    "min_mass_kg", "vhacd_max_vertices", "vhacd_resolution"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"observed_fraction", "prismatic_max_extent_fraction"})

    density_kg_m3: float = 400.0
    """Density of each link's enclosed volume (light wood), kg/m^3. Reconstructed parts are 2 cm
    shells round an empty inside (the hollow prior) or solid slabs (doors, lids)."""
    min_mass_kg: float = 0.05
    """Mass given to a part whose volume is degenerate (or below this mass), kg."""
    observed_fraction: float = 0.4
    """Share of a joint's range one interaction is assumed to cover (the protocol moves a part
    by at most 40% of its range), so ``upper = delta / observed_fraction`` before the priors."""
    revolute_min_upper_rad: float = math.pi / 2
    """Prior: a revolute part opens at least this far (doors, lids open to ~90 degrees), rad."""
    revolute_max_upper_rad: float = math.pi
    """Prior: a revolute part opens at most this far (unless the observed motion is larger), rad."""
    prismatic_max_extent_fraction: float = 0.9
    """Prior: a prismatic part travels at most this share of its own extent along the axis (a
    drawer cannot leave its carcass), unless the observed motion is larger."""
    revolute_damping: float = 0.5
    """Revolute joint damping, N m s/rad."""
    prismatic_damping: float = 5.0
    """Prismatic joint damping, N s/m."""
    revolute_friction: float = 0.05
    """Revolute joint dry friction, N m."""
    prismatic_friction: float = 0.2
    """Prismatic joint dry friction, N."""
    revolute_effort: float = 50.0
    """Revolute effort limit, N m."""
    prismatic_effort: float = 200.0
    """Prismatic effort limit, N."""
    revolute_velocity: float = 2.0
    """Revolute velocity limit, rad/s."""
    prismatic_velocity: float = 0.5
    """Prismatic velocity limit, m/s."""
    collision: str = "boxes"
    """How collision pieces are made: "boxes" (the link's solid voxelised in the base frame and
    merged into boxes, the base kept clear of every part's swept volume) or "vhacd" (V-HACD
    pieces clipped to the mesh and cut until they clear the parts)."""
    box_pitch_m: float = 0.01
    """Voxel of the box collision, metres (grows for large objects to stay under 3M cells)."""
    max_convex_hulls: int = 16
    """Most pieces V-HACD proposes per link (``maxConvexHulls``), before they are refined."""
    vhacd_resolution: int = 50_000
    """V-HACD voxel count over the mesh's bounding box (50k: ~1 s for a 1 m carcass on 2 cores)."""
    vhacd_max_vertices: int = 32
    """Most vertices per V-HACD piece (the refined pieces are hulls of the mesh inside them)."""
    min_piece_volume_m3: float = 1e-8
    """Convex pieces smaller than this (10 mm^3) are degenerate and dropped, m^3."""
    max_concavity_m: float = 0.005
    """A collision piece may bridge empty space by at most this much (a reconstructed drawer has
    a voxel or two of clearance in its carcass); pieces farther off the mesh are cut in two, metres."""
    max_collision_pieces: int = 128
    """Most convex collision pieces per link after refinement."""
    part_collision_inset_m: float = 0.004
    """Collision pieces of movable parts are shrunk by this much (each face moved inwards):
    reconstructed parts touch their carcass where real ones have a gap, metres."""
    min_part_clearance_m: float = 0.0025
    """Base pieces are cut until they keep this gap (at most 80% of a part's actual inset) to
    every movable part's collision pieces at its lower, middle and upper joint positions; PyBullet
    jams a joint whose pieces come within its ~2 mm contact margin of the carcass, metres."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_urdf` wrote."""

    urdf: Path
    """The URDF file."""
    masses_kg: dict[str, float]
    """Link name -> mass, kg."""
    n_collision_pieces: dict[str, int]
    """Link name -> number of convex collision pieces."""
    decomposition_s: dict[str, float]
    """Link name -> seconds spent on convex decomposition."""
    joint_names: dict[str, str]
    """Part link name -> URDF joint name."""
    hull_fallback: list[str] = field(default_factory=list)
    """Links whose collision is their single convex hull (or nothing, for a flat mesh) because
    no convex pieces could be made."""
    notes: list[str] = field(default_factory=list)
    """Everything the export decided that a user should know (fallbacks, clamped masses)."""


def joint_name(link: str) -> str:
    """URDF joint name of the part link ``link``."""
    return f"joint_{link}"


def joint_limits(joint: JointEstimate, mesh_local: trimesh.Trimesh, axis_local: np.ndarray,
                 cfg: ExportConfig) -> tuple[float, float]:
    """Joint range ``[lower, upper]`` covering the observed ``[0, delta]`` plus the type prior.

    Revolute: ``upper = clip(delta / observed_fraction, pi/2, pi)``. Prismatic: ``upper =
    delta / observed_fraction`` capped at 0.9 x the part's extent along the axis. Either way
    ``upper >= delta``. ``lower = 0``: the pre-interaction state is taken as closed, and a part
    may not pass through its carcass.
    """
    delta = float(joint.delta)
    guess = delta / cfg.observed_fraction
    if joint.type is JointType.REVOLUTE:
        upper = min(max(guess, cfg.revolute_min_upper_rad), cfg.revolute_max_upper_rad)
    else:
        along = mesh_local.vertices @ axis_local
        upper = min(guess, cfg.prismatic_max_extent_fraction * float(np.ptp(along)))
    return 0.0, max(upper, delta)


def export_urdf(
    base: trimesh.Trimesh,
    parts: list[ExportPart],
    folder: Path,
    T_world_base: np.ndarray | None = None,
    cfg: ExportConfig | None = None,
    name: str = "object",
    base_colours: np.ndarray | None = None,
) -> ExportResult:
    """Write ``folder/object.urdf`` with its visual and convex collision meshes.

    Args:
        base: the static part, world frame.
        base_colours: V x 3 uint8 RGB of ``base``'s vertices; coloured parts and base get a
            textured visual mesh (``siam.export.texture``).
        parts: the movable parts, each with its world-frame joint.
        folder: an existing, empty directory (the caller renames it into place atomically).
        T_world_base: pose of the URDF's ``base`` link frame in the world (identity if None);
            keep its z axis up (a yaw and a translation), as simulators pull along the base's -z.
        cfg: inertial, limit and decomposition settings.
        name: the URDF robot name.

    Returns:
        What was written, with masses, collision piece counts, timings and notes.

    Raises:
        InvalidInputError: a mesh, name, joint, pose or the folder is not what is expected.
        ExportError: the written URDF does not re-load, validate or reference its meshes safely.
    """
    import yourdfpy as yd

    cfg = cfg or ExportConfig()
    folder = Path(folder)
    T_world_base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=np.float64)
    _check_inputs(base, parts, folder, T_world_base, name, base_colours)
    T_base_world = np.linalg.inv(T_world_base)
    tilt = math.degrees(math.acos(np.clip(T_world_base[2, 2], -1.0, 1.0)))
    if cfg.collision not in ("boxes", "vhacd"):
        raise InvalidInputError(f"collision: expected 'boxes' or 'vhacd', got {cfg.collision!r}")
    (folder / MESH_DIR).mkdir()
    boxes, box_notes, box_seconds = _box_pieces(base, parts, T_base_world, cfg) if cfg.collision == "boxes" \
        else (None, [], 0.0)
    joints, written, swept = [], {}, []
    for part in parts:
        joint, written[part.name], moved = _movable_link(folder, part, T_base_world, cfg, boxes)
        joints.append(joint)
        if moved is not None:
            swept.append(moved)
    # The base goes last: its pieces are cut until they clear the parts' swept pieces.
    written = {BASE_LINK: _write_link(folder, BASE_LINK, _transformed(base, T_base_world), cfg,
                                      obstacles=swept, pieces=None if boxes is None else boxes[BASE_LINK],
                                      colours=base_colours),
               **written}
    robot = yd.Robot(name=name, links=[w.link for w in written.values()], joints=joints,
                     materials=[], transmission=[], gazebo=[])
    # yourdfpy passes filenames through its handler when writing; keep them as given (relative).
    urdf = yd.URDF(robot=robot, build_scene_graph=False, load_meshes=False, filename_handler=lambda fname: fname)
    _require_valid(urdf, "the URDF built in memory")
    path = folder / URDF_NAME
    urdf.write_xml_file(str(path))
    check_written(path, joints)
    return ExportResult(
        urdf=path,
        masses_kg={k: w.mass for k, w in written.items()},
        n_collision_pieces={k: len(w.pieces) for k, w in written.items()},
        decomposition_s={k: w.seconds for k, w in written.items()} | ({"boxes, all links": box_seconds} if boxes else {}),
        joint_names={p.name: joint_name(p.name) for p in parts},
        hull_fallback=[k for k, w in written.items() if w.hull_fallback],
        notes=box_notes + [f"{k}: {note}" for k, w in written.items() for note in w.notes]
        + ([f"T_world_base: the base z axis is tilted {tilt:.1f} deg from the world's; simulators "
            "apply gravity along the base frame's -z"] if tilt > 1.0 else []),
    )


def _box_pieces(base: trimesh.Trimesh, parts: list[ExportPart], T_base_world: np.ndarray,
                cfg: ExportConfig) -> tuple[dict[str, list[trimesh.Trimesh]], list[str], float]:
    """Box collision pieces of every link (base frame), their notes and the time they took."""
    t0 = time.perf_counter()
    moving = []
    for part in parts:
        j = part.joint
        axis = T_base_world[:3, :3] @ j.axis
        axis = axis / np.linalg.norm(axis)
        mesh_base = _transformed(part.mesh, T_base_world)
        origin = apply(T_base_world, np.asarray(j.origin if j.origin is not None else part.mesh.centroid, float)[None])[0]
        lower, upper = joint_limits(j, mesh_base, axis, cfg)
        moving.append(MovingLink(part.name, mesh_base, j.type, axis, origin, (lower, upper)))
    boxes, notes = box_collisions(_transformed(base, T_base_world), moving, cfg.box_pitch_m, cfg.max_collision_pieces)
    return boxes, notes, time.perf_counter() - t0


def _movable_link(folder: Path, part: ExportPart, T_base_world: np.ndarray, cfg: ExportConfig,
                  boxes: dict[str, list[trimesh.Trimesh]] | None):
    """Write one movable link; its URDF joint, the written link, and (without box pieces) the
    points its collision pieces sweep with the clearance the base must keep from them."""
    import yourdfpy as yd

    j = part.joint
    axis = T_base_world[:3, :3] @ j.axis
    axis = axis / np.linalg.norm(axis)
    # A revolute joint frame sits on the axis; a prismatic one has no preferred point, so
    # the part's centroid keeps the frame on the part.
    anchor_world = j.origin if j.type is JointType.REVOLUTE else part.mesh.centroid
    T_base_joint = np.eye(4)
    T_base_joint[:3, 3] = apply(T_base_world, np.asarray(anchor_world, float)[None])[0]
    mesh_local = _transformed(part.mesh, np.linalg.inv(T_base_joint) @ T_base_world)
    lower, upper = joint_limits(j, mesh_local, axis, cfg)
    given = None if boxes is None else [_transformed(b, np.linalg.inv(T_base_joint)) for b in boxes[part.name]]
    written = _write_link(folder, part.name, mesh_local, cfg, inset=cfg.part_collision_inset_m, pieces=given,
                          colours=part.colours)
    # Where a part is too thin for the full inset, the gap asked of the base shrinks with it.
    gap = min(cfg.min_part_clearance_m, 0.8 * written.inset)
    swept = None
    if boxes is None:
        swept = (_swept_points(written.pieces, T_base_joint, j.type, axis, (lower, upper)), gap)
    revolute = j.type is JointType.REVOLUTE
    joint = yd.Joint(
        name=joint_name(part.name), type=j.type.value, parent=BASE_LINK, child=part.name,
        origin=T_base_joint, axis=axis,
        limit=yd.Limit(effort=cfg.revolute_effort if revolute else cfg.prismatic_effort,
                       velocity=cfg.revolute_velocity if revolute else cfg.prismatic_velocity,
                       lower=lower, upper=upper),
        dynamics=yd.Dynamics(damping=cfg.revolute_damping if revolute else cfg.prismatic_damping,
                             friction=cfg.revolute_friction if revolute else cfg.prismatic_friction),
    )
    return joint, written, swept


@dataclass
class _WrittenLink:
    link: object  # yourdfpy.Link
    mass: float
    pieces: list[trimesh.Trimesh]
    inset: float  # the smallest inset applied to a piece, metres
    seconds: float
    hull_fallback: bool
    notes: list[str]


def _write_link(folder: Path, name: str, mesh_local: trimesh.Trimesh, cfg: ExportConfig, inset: float = 0.0,
                obstacles: list[tuple[np.ndarray, float]] | None = None,
                pieces: list[trimesh.Trimesh] | None = None, colours: np.ndarray | None = None) -> _WrittenLink:
    """Write one link's visual and collision meshes and describe it (mesh in the link frame);
    ``pieces`` given (link frame) are used as they are, else V-HACD makes them; with vertex
    ``colours``, the visual mesh is textured."""
    import yourdfpy as yd

    visual_file = f"{MESH_DIR}/{name}.obj"
    if colours is None:
        _write_obj(mesh_local, folder / visual_file, normals=True)
    else:
        write_textured_obj(mesh_local, colours, folder / visual_file)
    inertial, mass, note = _inertial(mesh_local, cfg)
    t0 = time.perf_counter()
    if pieces is not None:
        notes, fell_back, inset = [], False, 0.0
    else:
        pieces, notes, fell_back = _collision_pieces(mesh_local, cfg, obstacles)
    if inset > 0 and pieces:
        pieces, insets = zip(*[_inset(piece, inset) for piece in pieces])
        pieces, inset = list(pieces), min(insets)
    seconds = time.perf_counter() - t0
    collisions = []
    for k, piece in enumerate(pieces):
        piece_file = f"{MESH_DIR}/{name}_collision_{k}.obj"
        _write_obj(piece, folder / piece_file, normals=False)
        collisions.append(yd.Collision(name=f"{name}_collision_{k}", origin=np.eye(4),
                                       geometry=yd.Geometry(mesh=yd.Mesh(filename=piece_file))))
    visual = yd.Visual(name=f"{name}_visual", origin=np.eye(4), geometry=yd.Geometry(mesh=yd.Mesh(filename=visual_file)))
    link = yd.Link(name=name, inertial=inertial, visuals=[visual], collisions=collisions)
    return _WrittenLink(link, mass, pieces, inset, seconds, fell_back, ([note] if note else []) + notes)


def check_written(path: Path, joints: list) -> None:
    """Re-load ``path`` with yourdfpy and check it validates, keeps ``joints`` and references
    only existing mesh files by relative paths inside its folder.

    Raises:
        ExportError: naming every problem found.
    """
    import yourdfpy as yd

    try:
        urdf = yd.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                            filename_handler=lambda fname: str(Path(path).parent / fname))
    except Exception as exc:  # yourdfpy raises lxml and its own errors; both mean "does not load"
        raise ExportError(f"{path}: written URDF does not re-load: {exc}") from exc
    _require_valid(urdf, str(path))
    # The filenames exactly as written, straight from the XML.
    root = parse_xml_strict(path, "URDF")
    problems = mesh_reference_problems(path, [m.get("filename", "") for m in root.iter("mesh")])
    loaded = {j.name: j for j in urdf.robot.joints}
    for j in joints:
        got = loaded.get(j.name)
        if got is None:
            problems.append(f"joint {j.name}: expected in the re-loaded URDF, got none")
            continue
        if got.type != j.type or not np.allclose(got.origin, j.origin, atol=1e-9) \
                or not np.allclose(got.axis, j.axis, atol=1e-9):
            problems.append(f"joint {j.name}: re-loaded type/origin/axis differ from those written")
    if problems:
        raise ExportError(format_problems(str(path), problems))


def mesh_reference_problems(urdf_path: Path, filenames: list[str]) -> list[str]:
    """Problems with the mesh ``filenames`` of ``urdf_path``: each must be a relative path that
    stays inside the URDF's folder and names an existing file."""
    root = Path(urdf_path).resolve().parent
    problems = []
    for fname in filenames:
        if "://" in fname or Path(fname).is_absolute():
            problems.append(f"mesh {fname!r}: expected a path relative to the URDF's folder, got "
                            f"{'a URL' if '://' in fname else 'an absolute path'}")
            continue
        resolved = (root / fname).resolve()
        if not resolved.is_relative_to(root):
            problems.append(f"mesh {fname!r}: expected a path inside {root}, got one resolving to {resolved}")
        elif not resolved.is_file():
            problems.append(f"mesh {fname!r}: expected an existing file, got none at {resolved}")
    return problems


# --- helpers --------------------------------------------------------------------------------


def _require_valid(urdf, where: str) -> None:
    errors: list = []

    def collect(found: list) -> bool:
        errors.extend(found)
        return not found

    if not urdf.validate(validation_fn=collect):
        raise ExportError(format_problems(where, [f"yourdfpy validation: {e}" for e in errors]))


def _check_inputs(base, parts: list[ExportPart], folder: Path, T_world_base: np.ndarray, name: str,
                  base_colours: np.ndarray | None = None) -> None:
    problems = []
    if not folder.is_dir():
        problems.append(f"folder: expected an existing directory, got {folder}")
    elif any(folder.iterdir()):
        problems.append(f"folder: expected an empty directory, got {folder} with files in it")
    if T_world_base.shape != (4, 4) or not np.all(np.isfinite(T_world_base)) \
            or not np.allclose(T_world_base[:3, :3] @ T_world_base[:3, :3].T, np.eye(3), atol=1e-6) \
            or not np.allclose(T_world_base[3], [0, 0, 0, 1]) or np.linalg.det(T_world_base[:3, :3]) < 0:
        problems.append(f"T_world_base: expected a rigid 4x4 transform, got {T_world_base.tolist()}")
    if not _NAME.match(name):
        problems.append(f"name: expected letters, digits, '_' or '-', got {name!r}")
    problems += _mesh_problems("base", base)
    problems += _colour_problems("base_colours", base_colours, base)
    seen = {BASE_LINK}
    for i, part in enumerate(parts):
        where = f"parts[{i}]"
        if not isinstance(part.name, str) or not _NAME.match(part.name):
            problems.append(f"{where}.name: expected letters, digits, '_' or '-', got {part.name!r}")
        elif part.name in seen:
            problems.append(f"{where}.name: expected a unique link name other than {BASE_LINK!r}, got {part.name!r}")
        seen.add(part.name)
        problems += _mesh_problems(f"{where}.mesh", part.mesh)
        problems += _colour_problems(f"{where}.colours", part.colours, part.mesh)
        if not isinstance(part.joint, JointEstimate):
            problems.append(f"{where}.joint: expected a JointEstimate, got {type(part.joint).__name__}")
        elif part.joint.delta < 0:
            problems.append(f"{where}.joint.delta: expected >= 0 (flip the axis for a negative motion), "
                            f"got {part.joint.delta}")
    if problems:
        raise InvalidInputError(format_problems("export_urdf", problems))


def _colour_problems(where: str, colours: np.ndarray | None, mesh) -> list[str]:
    if colours is None or not isinstance(mesh, trimesh.Trimesh):
        return []
    expected = (len(mesh.vertices), 3)
    if not isinstance(colours, np.ndarray) or colours.shape != expected or colours.dtype != np.uint8:
        got = f"{colours.shape} {colours.dtype}" if isinstance(colours, np.ndarray) else type(colours).__name__
        return [f"{where}: expected a {expected[0]} x 3 uint8 array (one RGB per mesh vertex), got {got}"]
    return []


def _mesh_problems(where: str, mesh) -> list[str]:
    if not isinstance(mesh, trimesh.Trimesh):
        return [f"{where}: expected a trimesh.Trimesh, got {type(mesh).__name__}"]
    if len(mesh.faces) == 0:
        return [f"{where}: expected triangles, got an empty mesh"]
    if not np.all(np.isfinite(mesh.vertices)):
        return [f"{where}: expected finite vertices, got NaN/inf"]
    return []


def _transformed(mesh: trimesh.Trimesh, T: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(T)
    return out


def _write_obj(mesh: trimesh.Trimesh, path: Path, normals: bool) -> None:
    text = trimesh.exchange.obj.export_obj(mesh, include_normals=normals, include_color=False,
                                           include_texture=False, digits=9)
    path.write_text(text)


def _inertial(mesh: trimesh.Trimesh, cfg: ExportConfig):
    """Inertial of ``mesh`` (link frame) at ``cfg.density_kg_m3``, its mass and a note, if any.

    A non-watertight mesh has no defined volume: its convex hull stands in. A degenerate one
    (mass below ``min_mass_kg``) gets that mass as a solid box of its bounds.
    """
    import yourdfpy as yd

    note = None
    solid = mesh.copy() if mesh.is_watertight else _hull(mesh.vertices)
    if not mesh.is_watertight and solid is not None:
        note = "mesh is not watertight; mass properties of its convex hull"
    if solid is not None and solid.volume < 0:
        solid.invert()  # inside-out winding gives a negative volume and inertia
    mass = cfg.density_kg_m3 * float(solid.volume) if solid is not None else 0.0
    if mass >= cfg.min_mass_kg and np.isfinite(mass):
        solid.density = cfg.density_kg_m3
        com, inertia = np.asarray(solid.center_mass), np.asarray(solid.moment_inertia)
    else:
        volume = 0.0 if solid is None else float(solid.volume)
        note = f"volume {volume:.3g} m^3 is degenerate; mass set to {cfg.min_mass_kg} kg (solid box of its bounds)"
        mass = cfg.min_mass_kg
        lo, hi = mesh.bounds
        com = (lo + hi) / 2
        # A flat or empty bound would give a singular tensor; 1 mm keeps it positive definite.
        a, b, c = np.maximum(hi - lo, 1e-3)
        inertia = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    inertia = (inertia + inertia.T) / 2
    # Round-off can leave a slightly negative eigenvalue for thin parts; engines reject those.
    w, V = np.linalg.eigh(inertia)
    inertia = V @ np.diag(np.maximum(w, 1e-9)) @ V.T
    origin = np.eye(4)
    origin[:3, 3] = com
    return yd.Inertial(origin=origin, mass=mass, inertia=inertia), mass, note


def _collision_pieces(mesh: trimesh.Trimesh, cfg: ExportConfig,
                      obstacles: list[tuple[np.ndarray, float]] | None = None) -> tuple[list[trimesh.Trimesh], list[str], bool]:
    """Convex collision pieces of ``mesh``, notes on how they were made, and whether they fell
    back to the single convex hull.

    V-HACD proposes pieces; each is clipped to the mesh (its hull can bridge a cavity) and cut
    by planes until it lies within ``max_concavity_m`` of the mesh and keeps each obstacle's gap
    to its points (a part's swept collision surfaces, and the gap it needs).
    """
    if mesh.is_watertight and mesh.is_convex and _hull(mesh.vertices) is not None:
        return [_hull(mesh.vertices)], [], False
    import vhacdx

    notes = []
    # V-HACD fills its voxels from the outside; triangles longer than a voxel leave gaps it leaks
    # through (a solid box came back as a hollow shell), so split them first.
    voxel = max(float(np.prod(mesh.extents) / cfg.vhacd_resolution) ** (1 / 3), 1e-3)
    try:
        dense = mesh.subdivide_to_size(voxel, max_iter=12)
    except ValueError:  # a sliver would need too many rounds; V-HACD gets it as it is
        dense = mesh
    hulls = vhacdx.compute_vhacd(
        np.ascontiguousarray(dense.vertices, dtype=np.float64), np.ascontiguousarray(dense.faces, dtype=np.uint32),
        maxConvexHulls=cfg.max_convex_hulls, resolution=cfg.vhacd_resolution,
        maxNumVerticesPerCH=cfg.vhacd_max_vertices,
    )
    proposals = [h for h in (_hull(v) for v, _ in hulls) if h is not None and h.volume >= cfg.min_piece_volume_m3]
    if not mesh.is_volume:
        notes.append("mesh is not a closed volume; V-HACD pieces used as they are (not clipped to the mesh)")
        pieces = proposals
    else:
        seeds = [p for p in (trimesh.boolean.intersection([mesh, h], engine="manifold") for h in proposals)
                 if len(p.faces) and p.volume >= cfg.min_piece_volume_m3]
        covered = sum(p.volume for p in seeds) / mesh.volume
        if covered < 0.9:
            notes.append(f"V-HACD pieces covered {100 * covered:.0f}% of the volume; cut from the whole mesh instead")
            seeds = [mesh]
        pieces, worst = _cut_until_close(seeds, cfg, obstacles)
        if worst > 0:
            notes.append(f"piece budget ({cfg.max_collision_pieces}) reached; the worst piece is "
                         f"{1000 * worst:.2f} mm past its concavity or part-clearance bound")
    if pieces:
        return pieces, notes, False
    hull = _hull(mesh.vertices)
    if hull is None:
        notes.append("mesh is flat: no collision geometry")
        return [], notes, True
    notes.append(f"V-HACD gave no usable piece out of {len(hulls)}; collision is the convex hull")
    return [hull], notes, True


def _hull(points: np.ndarray) -> trimesh.Trimesh | None:
    """Convex hull of ``points``, or None when they are too few or flat (a degenerate piece)."""
    if len(points) < 4:
        return None
    with np.errstate(invalid="ignore", divide="ignore"):  # flat hulls divide by a zero volume
        try:
            hull = trimesh.convex.convex_hull(points)
        except Exception:  # qhull raises on flat or repeated point sets
            return None
        return hull if np.isfinite(hull.volume) and hull.volume > 0 else None


def _concavity(piece: trimesh.Trimesh, hull: trimesh.Trimesh, spacing: float) -> float:
    """Largest distance from ``hull``'s surface to ``piece`` (how far the hull bridges empty space)."""
    import open3d as o3d

    scene = mesh_scene([piece])
    n = int(np.clip(hull.area / spacing**2, 200, 20_000))
    samples = np.vstack([trimesh.sample.sample_surface(hull, n, seed=0)[0], hull.triangles_center])
    return float(scene.compute_distance(o3d.core.Tensor(samples.astype(np.float32))).numpy().max())


def _clearance(hull: trimesh.Trimesh, points: np.ndarray | None, within: float) -> float:
    """Gap between the convex ``hull`` and ``points`` (negative: how deep they lie inside it),
    as the largest face-plane distance: never more than the true distance. Points farther than
    ``within`` from the hull's bounds are not looked at (the result is then at least ``within``)."""
    if points is None or len(points) == 0:
        return np.inf
    lo, hi = hull.bounds
    points = points[np.all((points > lo - within) & (points < hi + within), axis=1)]
    if len(points) == 0:
        return np.inf
    normals = hull.face_normals
    offsets = np.einsum("ij,ij->i", normals, hull.triangles[:, 0])
    return float((points @ normals.T - offsets[None]).max(axis=1).min())


def _cut_until_close(seeds: list[trimesh.Trimesh], cfg: ExportConfig,
                     obstacles: list[tuple[np.ndarray, float]] | None) -> tuple[list[trimesh.Trimesh], float]:
    """Hulls of ``seeds``; the worst one cut in two by a plane until every hull is within
    ``max_concavity_m`` of its piece and each obstacle's gap clear of its points, or the piece
    budget is spent.

    Returns the hulls and the largest remaining excess over those bounds, metres.
    """
    done: list[trimesh.Trimesh] = []
    todo: list[tuple[float, int, trimesh.Trimesh, trimesh.Trimesh]] = []  # (-excess, tie, piece, hull)
    spacing = cfg.max_concavity_m  # samples one tolerance apart miss no wider bridge
    counter = iter(range(1 << 30))  # heap tie-breaker, so pieces are never compared

    def add(piece: trimesh.Trimesh) -> None:
        hull = _hull(piece.vertices)
        if hull is None or hull.volume < cfg.min_piece_volume_m3:
            return
        excess = max([_concavity(piece, hull, spacing) - cfg.max_concavity_m]
                     + [gap - _clearance(hull, points, gap) for points, gap in obstacles or []])
        if excess <= 0:
            done.append(hull)
        else:
            heapq.heappush(todo, (-excess, next(counter), piece, hull))

    for seed in seeds:
        add(seed)
    while todo and len(done) + len(todo) < cfg.max_collision_pieces:
        _, _, piece, hull = heapq.heappop(todo)
        halves = _halves(piece)
        if len(halves) < 2:
            done.append(hull)  # no cut separates it: keep its hull rather than lose it
            continue
        for half in halves:
            add(half)
    worst = -todo[0][0] if todo else 0.0
    return done + [hull for _, _, _, hull in todo], worst


def _swept_points(pieces: list[trimesh.Trimesh], T_base_joint: np.ndarray, joint_type: JointType,
                  axis_base: np.ndarray, limits: tuple[float, float], n: int = 10_000,
                  edge_step: float = 0.002) -> np.ndarray:
    """Points on a part's collision pieces (base frame) at its lower, middle and upper joint
    positions: surface samples, plus dense samples along the edges, where carcass pieces that
    bridge an inner corner reach first."""
    local = [np.zeros((0, 3))]
    for piece in pieces:
        count = max(100, int(n * piece.area / sum(p.area for p in pieces)))
        local.append(trimesh.sample.sample_surface(piece, count, seed=0)[0])
        a, b = piece.vertices[piece.edges_unique].transpose(1, 0, 2)
        steps = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / edge_step)).astype(int)
        t = np.concatenate([np.arange(k + 1) / k for k in steps])
        local.append(np.repeat(a, steps + 1, axis=0) + t[:, None] * np.repeat(b - a, steps + 1, axis=0))
    home = apply(T_base_joint, np.vstack(local))
    origin = T_base_joint[:3, 3]
    return np.vstack([apply(joint_transform(joint_type, axis_base, origin, q), home)
                      for q in np.linspace(limits[0], limits[1], 3)])


def _halves(piece: trimesh.Trimesh, n_positions: int = 7, max_points: int = 2000) -> list[trimesh.Trimesh]:
    """``piece`` cut by the axis-aligned plane that most reduces the summed volume of the two
    halves' hulls (positions at 1/8 .. 7/8 of its bounds on each axis)."""
    points = piece.vertices[:: len(piece.vertices) // max_points + 1]  # the hull cost needs no full mesh
    lo, hi = piece.bounds
    best = (np.inf, 0, 0.0)
    for axis in range(3):
        for f in np.arange(1, n_positions + 1) / (n_positions + 1):
            at = lo[axis] + f * (hi[axis] - lo[axis])
            normal, origin = np.eye(3)[axis], np.eye(3)[axis] * at
            lines = trimesh.intersections.mesh_plane(piece, normal, origin)
            section = lines.reshape(-1, 3)[:: len(lines) // 500 + 1] if len(lines) else np.zeros((0, 3))
            above = points[:, axis] >= at
            cost = sum(_hull_volume(np.vstack([points[side], section])) for side in (above, ~above))
            if cost < best[0]:
                best = (cost, axis, at)
    _, axis, at = best
    halves = []
    for below in (True, False):
        box_lo, box_hi = lo - 1.0, hi + 1.0
        (box_hi if below else box_lo)[axis] = at
        half = trimesh.boolean.intersection([piece, trimesh.creation.box(bounds=[box_lo, box_hi])], engine="manifold")
        if len(half.faces):
            halves.append(half)
    return halves


def _inset(piece: trimesh.Trimesh, distance: float) -> tuple[trimesh.Trimesh, float]:
    """The convex ``piece`` with every face plane moved inwards by ``distance`` (less for a piece
    thinner than five times that, so it never vanishes), and the distance used."""
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    planes = ConvexHull(piece.vertices).equations  # rows (n, b): n . x + b <= 0 inside, |n| = 1
    centre = piece.vertices.mean(axis=0)
    clearance = -(planes[:, :3] @ centre + planes[:, 3])
    distance = min(distance, 0.4 * float(clearance.min()))
    if distance <= 0:
        return piece, 0.0
    shifted = planes.copy()
    shifted[:, 3] += distance
    shrunk = _hull(HalfspaceIntersection(shifted, centre).intersections)
    return (piece, 0.0) if shrunk is None else (shrunk, distance)


def _hull_volume(points: np.ndarray) -> float:
    from scipy.spatial import ConvexHull, QhullError

    if len(points) < 4:
        return 0.0
    try:
        return float(ConvexHull(points).volume)  # qhull alone: a trimesh hull costs 5x more
    except (QhullError, ValueError):  # flat or repeated points: no volume
        return 0.0
