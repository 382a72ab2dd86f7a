"""The external split: articulated objects written the way public asset libraries write them,
not the way ``siam.objects`` does (``siam bench --split external``).

Each object is a file a user might bring: MJCF whose world is the base (static geoms in the
worldbody, parts jointed to the world), MJCF with ``<include>`` and default classes, several
top-level bodies, mesh assets in millimetres scaled by ``<mesh scale>``; URDF in the
PartNet-Mobility layout (``mobility.urdf`` + ``textured_objs/*.obj``, normalised units that need
``--scale``, parts named ``link_k``, the front not along +x), continuous and mimic joints, a ROS
description package (``package://`` mesh paths to binary STL). No
file carries a handle annotation. The set is deterministic: :func:`write_external_set` writes
the same files for the same seed.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh


@dataclass(frozen=True)
class ExternalObject:
    """One file of the external split and what ``siam simulate`` needs to place it."""

    name: str
    convention: str
    """The family of files it stands for (a column of the benchmark table)."""
    path: str
    """The URDF or MJCF, relative to the set's folder."""
    kind: str
    """``urdf`` or ``mjcf``."""
    scale: float = 1.0
    """Metres per unit (PartNet-Mobility style files are normalised)."""
    yaw_deg: float = 0.0
    """Turn that brings the object's front to +x."""


CONVENTIONS = ("mjcf-world-base", "mjcf-include-defaults", "mjcf-multi-body", "mjcf-mesh-mm", "urdf-partnet",
               "urdf-continuous-mimic", "urdf-ros-package")


def _f(v) -> str:
    return " ".join(f"{float(x):.4f}" for x in np.atleast_1d(v))


# --- MJCF, world as the base ---------------------------------------------------------------


def _cabinet_panels(w: float, d: float, h: float, t: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Carcass panels (centre, half size) of an open-front box: bottom, top, sides, back."""
    return [
        (np.array([0, 0, t / 2]), np.array([d / 2, w / 2, t / 2])),
        (np.array([0, 0, h - t / 2]), np.array([d / 2, w / 2, t / 2])),
        (np.array([0, -w / 2 + t / 2, h / 2]), np.array([d / 2, t / 2, h / 2 - t])),
        (np.array([0, w / 2 - t / 2, h / 2]), np.array([d / 2, t / 2, h / 2 - t])),
        (np.array([-d / 2 + t / 2, 0, h / 2]), np.array([t / 2, w / 2 - t, h / 2 - t])),
    ]


def _door_body(name: str, w: float, d: float, h: float, t: float, hinge: str, grip: str, cls: str = "") -> str:
    """A front door hinged on one vertical edge; ``grip`` bar, knob or none (an edge to pull)."""
    sign = -1.0 if hinge == "left" else 1.0  # hinge on the -y (left, seen from the front) or +y edge
    pivot = np.array([d / 2 + t / 2, sign * w / 2, h / 2])
    axis = "0 0 -1" if hinge == "left" else "0 0 1"  # opening swings the free edge towards +x
    attr = f' class="{cls}"' if cls else ""
    panel = f'<geom{attr} type="box" pos="0 {-sign * w / 2:.4f} 0" size="{t / 2:.4f} {w / 2:.4f} {h / 2 - 0.002:.4f}"/>'
    grips = ""
    y = -sign * (w - 0.05)
    if grip == "bar":
        grips = (f'<geom type="capsule" fromto="{t / 2 + 0.025:.4f} {y:.4f} -0.06 {t / 2 + 0.025:.4f} {y:.4f} 0.06" '
                 f'size="0.008" rgba="0.25 0.25 0.27 1"/>'
                 f'<geom type="box" pos="{t / 2 + 0.012:.4f} {y:.4f} 0.055" size="0.012 0.006 0.006" rgba="0.25 0.25 0.27 1"/>'
                 f'<geom type="box" pos="{t / 2 + 0.012:.4f} {y:.4f} -0.055" size="0.012 0.006 0.006" rgba="0.25 0.25 0.27 1"/>')
    elif grip == "knob":
        grips = f'<geom type="sphere" pos="{t / 2 + 0.018:.4f} {y:.4f} 0" size="0.016" rgba="0.6 0.55 0.4 1"/>'
    return (f'<body name="{name}" pos="{_f(pivot)}"><joint name="{name}_hinge" type="hinge" axis="{axis}" '
            f'range="0 1.9" damping="0.4"/>{panel}{grips}</body>')


def _mjcf_world_base(rng: np.random.Generator, hinge: str, grip: str) -> str:
    w, d, h, t = rng.uniform(0.32, 0.44), rng.uniform(0.26, 0.34), rng.uniform(0.36, 0.5), 0.018
    panels = "".join(f'<geom class="panel" pos="{_f(c)}" size="{_f(s)}"/>' for c, s in _cabinet_panels(w, d, h, t))
    return f"""<mujoco model="wall_cabinet">
  <compiler angle="radian"/>
  <default>
    <default class="panel"><geom type="box" rgba="0.78 0.7 0.58 1" friction="1 0.005 0.0001"/></default>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    {panels}
    {_door_body("door", w, d, h, t, hinge, grip, "panel")}
  </worldbody>
</mujoco>
"""


# --- MJCF with an include and default classes -----------------------------------------------


def _drawer_body(name: str, w: float, d: float, z0: float, z1: float, t: float, grip: str) -> str:
    depth = d - 0.04
    front = f'<geom type="box" pos="0 0 0" size="{t / 2:.4f} {w / 2 - 0.003:.4f} {(z1 - z0) / 2 - 0.003:.4f}"/>'
    box = (f'<geom type="box" pos="{-depth / 2:.4f} 0 {-(z1 - z0) / 2 + 0.006:.4f}" '
           f'size="{depth / 2:.4f} {w / 2 - 0.012:.4f} 0.004"/>'
           f'<geom type="box" pos="{-depth / 2:.4f} {w / 2 - 0.014:.4f} 0" size="{depth / 2:.4f} 0.004 {(z1 - z0) / 2 - 0.01:.4f}"/>'
           f'<geom type="box" pos="{-depth / 2:.4f} {-w / 2 + 0.014:.4f} 0" size="{depth / 2:.4f} 0.004 {(z1 - z0) / 2 - 0.01:.4f}"/>'
           f'<geom type="box" pos="{-depth + 0.004:.4f} 0 0" size="0.004 {w / 2 - 0.012:.4f} {(z1 - z0) / 2 - 0.01:.4f}"/>')
    grips = ""
    if grip == "bar":
        grips = (f'<geom class="metal" type="capsule" fromto="{t / 2 + 0.025:.4f} -0.06 0 {t / 2 + 0.025:.4f} 0.06 0" '
                 f'size="0.008"/><geom class="metal" type="box" pos="{t / 2 + 0.012:.4f} -0.055 0" size="0.012 0.006 0.006"/>'
                 f'<geom class="metal" type="box" pos="{t / 2 + 0.012:.4f} 0.055 0" size="0.012 0.006 0.006"/>')
    elif grip == "knob":
        grips = f'<geom class="metal" type="sphere" pos="{t / 2 + 0.018:.4f} 0 0" size="0.016"/>'
    return (f'<body name="{name}" pos="{d / 2 + t / 2:.4f} 0 {(z0 + z1) / 2:.4f}" childclass="wood">'
            f'<joint name="{name}_slide" type="slide" axis="1 0 0" range="0 {depth * 0.9:.4f}" damping="3"/>'
            f'{front}{box}{grips}</body>')


def _mjcf_include(rng: np.random.Generator, folder: Path, n_drawers: int, grip: str) -> str:
    w, d, t = rng.uniform(0.34, 0.46), rng.uniform(0.3, 0.36), 0.018
    row = rng.uniform(0.12, 0.16)
    h = 2 * t + n_drawers * row + (n_drawers - 1) * t
    (folder / "common").mkdir(parents=True, exist_ok=True)
    (folder / "common" / "materials.xml").write_text("""<mujocoinclude>
  <default>
    <default class="wood"><geom type="box" rgba="0.55 0.4 0.28 1" contype="1" conaffinity="1"/></default>
    <default class="metal"><geom rgba="0.7 0.7 0.72 1"/></default>
  </default>
</mujocoinclude>
""")
    panels = "".join(f'<geom pos="{_f(c)}" size="{_f(s)}"/>' for c, s in _cabinet_panels(w, d, h, t))
    shelves, drawers, z = "", "", t
    for k in range(n_drawers):
        if k:
            shelves += f'<geom pos="0 0 {z - t / 2:.4f}" size="{d / 2:.4f} {w / 2 - t:.4f} {t / 2:.4f}"/>'
        drawers += _drawer_body(f"drawer{k}", w - 2 * t, d, z, z + row, t, grip)
        z += row + t
    return f"""<mujoco model="dresser">
  <include file="common/materials.xml"/>
  <worldbody>
    <body name="dresser_base" childclass="wood">
      {panels}{shelves}
      {drawers}
    </body>
  </worldbody>
</mujoco>
"""


# --- MJCF with several top-level bodies -------------------------------------------------------


def _mjcf_multi_body(rng: np.random.Generator, hinge: str) -> str:
    w, d, h, t = rng.uniform(0.34, 0.44), rng.uniform(0.28, 0.34), rng.uniform(0.3, 0.42), 0.02
    bodies = "".join(f'<body name="panel{i}" pos="{_f(c)}"><geom type="box" size="{_f(s)}" rgba="0.85 0.85 0.82 1"/>'
                     f'</body>' for i, (c, s) in enumerate(_cabinet_panels(w, d, h, t)))
    return f"""<mujoco model="microwave">
  <compiler angle="radian"/>
  <worldbody>
    {bodies}
    <body name="oven_frame" pos="0 0 0">
      {_door_body("door", w, d, h, t, hinge, "none")}
    </body>
  </worldbody>
</mujoco>
"""


# --- MJCF with mesh assets in millimetres --------------------------------------------------------


def _write_mm_box(path: Path, centre: np.ndarray, half: np.ndarray) -> None:
    mesh = trimesh.creation.box(extents=2 * half * 1000.0)
    mesh.apply_translation(centre * 1000.0)
    mesh.export(path)


def _mjcf_mesh_mm(rng: np.random.Generator, folder: Path, grip: str) -> str:
    """A chest of one drawer whose carcass panels are OBJ meshes in millimetres."""
    w, d, t = rng.uniform(0.36, 0.46), rng.uniform(0.3, 0.36), 0.018
    h = 2 * t + rng.uniform(0.16, 0.22)
    meshes = folder / "assets"
    meshes.mkdir(parents=True, exist_ok=True)
    assets, geoms = [], []
    for i, (c, s) in enumerate(_cabinet_panels(w, d, h, t)):
        _write_mm_box(meshes / f"panel_{i}.obj", c, s)
        assets.append(f'<mesh name="panel_{i}" file="panel_{i}.obj" scale="0.001 0.001 0.001"/>')
        geoms.append(f'<geom type="mesh" mesh="panel_{i}" rgba="0.3 0.32 0.36 1"/>')
    return f"""<mujoco model="chest_mm">
  <compiler meshdir="assets"/>
  <default><default class="wood"><geom type="box" rgba="0.62 0.5 0.36 1"/></default>
  <default class="metal"><geom rgba="0.8 0.8 0.8 1"/></default></default>
  <asset>{"".join(assets)}</asset>
  <worldbody>
    <body name="chest">
      {"".join(geoms)}
      {_drawer_body("drawer", w - 2 * t, d, t, h - t, t, grip)}
    </body>
  </worldbody>
</mujoco>
"""


# --- URDF in the PartNet-Mobility layout ----------------------------------------------------------


def _obj_box(path: Path, lo, hi) -> None:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)).export(path)


def _partnet(rng: np.random.Generator, folder: Path, kind: str) -> tuple[str, float]:
    """A PartNet-Mobility style cabinet (``door`` or ``drawer``) or lidded box (``lid``), in
    normalised units (about 1.6 across), front along -y as the dataset's objects, textured_objs/.

    Returns:
        The URDF text and the scale that gives it its size in metres.
    """
    objs = folder / "textured_objs"
    objs.mkdir(parents=True, exist_ok=True)
    w, d, h, t = 1.0, rng.uniform(0.7, 0.85), rng.uniform(0.8, 1.1), 0.04
    s = 1.6 / float(np.linalg.norm([w, d, h]))
    w, d, h, t = w * s, d * s, h * s, t * s
    # Carcass: the dataset's objects stand with +z up and face -y.
    pieces = [((-w / 2, -d / 2, 0), (w / 2, d / 2, t)), ((-w / 2, -d / 2, h - t), (w / 2, d / 2, h)),
              ((-w / 2, -d / 2, t), (-w / 2 + t, d / 2, h - t)), ((w / 2 - t, -d / 2, t), (w / 2, d / 2, h - t)),
              ((-w / 2, d / 2 - t, t), (w / 2, d / 2, h - t))]
    if kind == "lid":
        pieces = pieces[:1] + pieces[2:]  # an open top
    for i, (lo, hi) in enumerate(pieces):
        _obj_box(objs / f"original-{i + 1}.obj", lo, hi)
    base_visuals = "".join(
        f'<visual name="base-{i}"><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/original-{i + 1}.obj"/>'
        f'</geometry><material name="wood"/></visual>' for i in range(len(pieces)))
    if kind == "door":
        # PartNet-Mobility puts the joint at the hinge and offsets the child's visual back by it.
        pivot = np.array([-w / 2, -d / 2 - t / 2, h / 2])
        _obj_box(objs / "original-door.obj", (-w / 2 + 0.003, -d / 2 - t, t), (w / 2 - 0.003, -d / 2, h - t))
        child = (f'<link name="link_0"><visual name="door"><origin xyz="{_f(-pivot)}"/><geometry><mesh '
                 f'filename="textured_objs/original-door.obj"/></geometry><material name="wood"/></visual></link>')
        # The door lies along +x from its hinge; opening swings it out of the front (-y).
        joint = (f'<joint name="joint_0" type="revolute"><origin xyz="{_f(pivot)}"/><axis xyz="0 0 -1"/>'
                 f'<child link="link_0"/><parent link="link_1"/><limit lower="0" upper="1.745"/></joint>')
    elif kind == "drawer":
        _obj_box(objs / "original-drawer.obj", (-w / 2 + t, -d / 2 - t, t + 0.005), (w / 2 - t, -d / 2, h / 3))
        _obj_box(objs / "original-drawer-box.obj", (-w / 2 + 2 * t, -d / 2, t + 0.01), (w / 2 - 2 * t, d / 3, t + 0.03))
        child = ('<link name="link_0"><visual name="front"><origin xyz="0 0 0"/><geometry><mesh '
                 'filename="textured_objs/original-drawer.obj"/></geometry><material name="wood"/></visual>'
                 '<visual name="box"><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/original-drawer-box.obj"/>'
                 '</geometry><material name="wood"/></visual></link>')
        joint = (f'<joint name="joint_0" type="prismatic"><origin xyz="0 0 0"/><axis xyz="0 -1 0"/>'
                 f'<child link="link_0"/><parent link="link_1"/><limit lower="0" upper="{0.7 * d:.4f}"/></joint>')
    else:  # a lid hinged along the back edge
        pivot = np.array([0.0, d / 2, h])
        _obj_box(objs / "original-lid.obj", (-w / 2, -d / 2, h), (w / 2, d / 2, h + t))
        child = (f'<link name="link_0"><visual name="lid"><origin xyz="{_f(-pivot)}"/><geometry><mesh '
                 f'filename="textured_objs/original-lid.obj"/></geometry><material name="wood"/></visual></link>')
        # The lid lies along -y from its back hinge; opening lifts its front edge.
        joint = (f'<joint name="joint_0" type="revolute"><origin xyz="{_f(pivot)}"/><axis xyz="-1 0 0"/>'
                 f'<child link="link_0"/><parent link="link_1"/><limit lower="0" upper="1.57"/></joint>')
    metres = rng.uniform(0.26, 0.34)  # about 0.42-0.55 m across
    urdf = f"""<?xml version="1.0" ?>
<robot name="partnet_{kind}">
  <material name="wood"><color rgba="0.66 0.52 0.38 1"/></material>
  <link name="base"/>
  <link name="link_1">{base_visuals}</link>
  <joint name="joint_1" type="fixed"><origin rpy="0 0 0" xyz="0 0 0"/><child link="link_1"/><parent link="base"/></joint>
  {child}
  {joint}
</robot>
"""
    return urdf, metres


# --- URDF with continuous and mimic joints ------------------------------------------------------


def _urdf_box(name: str, lo, hi, rgba: str | None = None) -> str:
    """A URDF box visual spanning ``lo``-``hi`` (link frame), coloured by its own material when given."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    material = "" if rgba is None else f'<material name="m_{name}"><color rgba="{rgba}"/></material>'
    return (f'<visual name="{name}"><origin xyz="{_f((lo + hi) / 2)}"/><geometry><box size="{_f(hi - lo)}"/>'
            f'</geometry>{material}</visual>')


def _urdf_double_door(rng: np.random.Generator) -> str:
    """Two doors, the right one mimicking the left (one handle opens both), primitives only."""
    w, d, h, t = rng.uniform(0.4, 0.5), rng.uniform(0.28, 0.34), rng.uniform(0.34, 0.44), 0.02
    half = w / 2

    def box(name, lo, hi, rgba="0.8 0.78 0.74 1"):
        return _urdf_box(name, lo, hi, rgba)

    carcass = "".join(box(f"p{i}", c - s, c + s) for i, (c, s) in enumerate(_cabinet_panels(w, d, h, t)))
    left = box("left_panel", (0, 0.002, -h / 2 + 0.002), (t, half - 0.002, h / 2 - 0.002)) + \
        box("left_bar", (t, half - 0.05, -0.05), (t + 0.02, half - 0.035, 0.05), "0.3 0.3 0.3 1")
    right = box("right_panel", (0, -half + 0.002, -h / 2 + 0.002), (t, -0.002, h / 2 - 0.002))
    return f"""<?xml version="1.0"?>
<robot name="double_door_cabinet">
  <link name="carcass">{carcass}</link>
  <link name="left_door">{left}</link>
  <link name="right_door">{right}</link>
  <joint name="left_hinge" type="revolute"><parent link="carcass"/><child link="left_door"/>
    <origin xyz="{d / 2:.4f} {-half:.4f} {h / 2:.4f}"/><axis xyz="0 0 -1"/><limit lower="0" upper="1.8" effort="5" velocity="1"/></joint>
  <joint name="right_hinge" type="revolute"><parent link="carcass"/><child link="right_door"/>
    <origin xyz="{d / 2:.4f} {half:.4f} {h / 2:.4f}"/><axis xyz="0 0 1"/><limit lower="0" upper="1.8" effort="5" velocity="1"/>
    <mimic joint="left_hinge" multiplier="1" offset="0"/></joint>
</robot>
"""


def _urdf_continuous(rng: np.random.Generator) -> str:
    """A cabinet whose door hangs on a continuous joint (no limits), as some exporters write hinges."""
    w, d, h, t = rng.uniform(0.3, 0.4), rng.uniform(0.26, 0.32), rng.uniform(0.32, 0.42), 0.02
    carcass = "".join(_urdf_box(f"p{i}", c - s, c + s) for i, (c, s) in enumerate(_cabinet_panels(w, d, h, t)))
    door = _urdf_box("panel", (0, 0.002, -h / 2 + 0.002), (t, w - 0.002, h / 2 - 0.002)) + \
        f'<visual name="knob"><origin xyz="{t + 0.016:.4f} {w - 0.05:.4f} 0"/><geometry><sphere radius="0.016"/></geometry></visual>'
    return f"""<?xml version="1.0"?>
<robot name="continuous_hinge_cabinet">
  <link name="body">{carcass}</link>
  <link name="door">{door}</link>
  <joint name="door_joint" type="continuous"><parent link="body"/><child link="door"/>
    <origin xyz="{d / 2:.4f} {-w / 2:.4f} {h / 2:.4f}"/><axis xyz="0 0 -1"/></joint>
</robot>
"""


# --- URDF in a ROS description package ------------------------------------------------------------


def _ros_package(rng: np.random.Generator, folder: Path, drawer: bool) -> str:
    """``cabinet_description/urdf/cabinet.urdf`` whose meshes are ``package://cabinet_description/
    meshes/*.stl`` (binary STL, as ROS description packages ship them), with inertials."""
    meshes = folder / "meshes"
    meshes.mkdir(parents=True, exist_ok=True)
    w, d, h, t = rng.uniform(0.34, 0.44), rng.uniform(0.28, 0.34), rng.uniform(0.3, 0.4), 0.018
    carcass = trimesh.util.concatenate([trimesh.creation.box(extents=2 * s_, transform=trimesh.transformations
                                                             .translation_matrix(c)) for c, s_ in _cabinet_panels(w, d, h, t)])
    carcass.export(meshes / "carcass.stl")
    if drawer:
        part = trimesh.creation.box(extents=(t, w - 2 * t - 0.006, h - 2 * t - 0.006))
        joint = (f'<joint name="drawer_joint" type="prismatic"><parent link="carcass"/><child link="front"/>'
                 f'<origin xyz="{d / 2 + t / 2:.4f} 0 {h / 2:.4f}"/><axis xyz="1 0 0"/>'
                 f'<limit lower="0" upper="{0.8 * d:.4f}" effort="20" velocity="0.5"/></joint>')
        part_origin = "0 0 0"
    else:
        part = trimesh.creation.box(extents=(t, w - 0.004, h - 0.004))
        joint = (f'<joint name="door_joint" type="revolute"><parent link="carcass"/><child link="front"/>'
                 f'<origin xyz="{d / 2 + t / 2:.4f} {w / 2:.4f} {h / 2:.4f}"/><axis xyz="0 0 1"/>'
                 f'<limit lower="0" upper="1.9" effort="5" velocity="1"/></joint>')
        part_origin = f"0 {-w / 2:.4f} 0"
    part.export(meshes / "front.stl")
    knob = '<visual><origin xyz="0.03 0 0"/><geometry><sphere radius="0.016"/></geometry></visual>'
    if not drawer:
        knob = f'<visual><origin xyz="0.03 {-w + 0.05:.4f} 0"/><geometry><sphere radius="0.016"/></geometry></visual>'
    return f"""<?xml version="1.0"?>
<robot name="cabinet">
  <link name="carcass">
    <inertial><mass value="12.0"/><inertia ixx="0.3" iyy="0.3" izz="0.3" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://cabinet_description/meshes/carcass.stl"/></geometry></visual>
  </link>
  <link name="front">
    <inertial><mass value="1.5"/><inertia ixx="0.02" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="{part_origin}"/><geometry><mesh filename="package://cabinet_description/meshes/front.stl"/></geometry></visual>
    {knob}
  </link>
  {joint}
</robot>
"""


# --- the set ------------------------------------------------------------------------------------


def _write(folder: Path, rel: str, text: str) -> str:
    path = folder / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return rel


def write_external_set(folder: Path, seed: int = 0) -> list[ExternalObject]:
    """Write the external split into ``folder`` (an existing, empty folder) and its
    ``manifest.json``; the objects in order."""
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    objects: list[ExternalObject] = []
    for i, (hinge, grip) in enumerate([("left", "bar"), ("right", "knob"), ("left", "none"), ("right", "bar")]):
        rel = _write(folder, f"mjcf_world_base_{i}/cabinet.xml", _mjcf_world_base(rng, hinge, grip))
        objects.append(ExternalObject(f"world_base_{i}", "mjcf-world-base", rel, "mjcf"))
    for i, (n, grip) in enumerate([(1, "bar"), (2, "knob"), (3, "bar"), (2, "none")]):
        sub = folder / f"mjcf_include_{i}"
        sub.mkdir(parents=True, exist_ok=True)
        rel = _write(folder, f"mjcf_include_{i}/dresser.xml", _mjcf_include(rng, sub, n, grip))
        objects.append(ExternalObject(f"include_{i}", "mjcf-include-defaults", rel, "mjcf"))
    for i, hinge in enumerate(["left", "right", "left"]):
        rel = _write(folder, f"mjcf_multi_body_{i}/microwave.xml", _mjcf_multi_body(rng, hinge))
        objects.append(ExternalObject(f"multi_body_{i}", "mjcf-multi-body", rel, "mjcf"))
    for i, grip in enumerate(["bar", "knob", "none"]):
        sub = folder / f"mjcf_mesh_mm_{i}"
        sub.mkdir(parents=True, exist_ok=True)
        rel = _write(folder, f"mjcf_mesh_mm_{i}/chest.xml", _mjcf_mesh_mm(rng, sub, grip))
        objects.append(ExternalObject(f"mesh_mm_{i}", "mjcf-mesh-mm", rel, "mjcf"))
    for i, kind in enumerate(["door", "drawer", "lid", "door", "drawer"]):
        sub = folder / f"partnet_{i}"
        sub.mkdir(parents=True, exist_ok=True)
        text, metres = _partnet(rng, sub, kind)
        rel = _write(folder, f"partnet_{i}/mobility.urdf", text)
        objects.append(ExternalObject(f"partnet_{kind}_{i}", "urdf-partnet", rel, "urdf", scale=round(metres, 4),
                                      yaw_deg=90.0))
    rel = _write(folder, "urdf_mimic/double_door.urdf", _urdf_double_door(rng))
    objects.append(ExternalObject("mimic_double_door", "urdf-continuous-mimic", rel, "urdf"))
    rel = _write(folder, "urdf_continuous/cabinet.urdf", _urdf_continuous(rng))
    objects.append(ExternalObject("continuous_door", "urdf-continuous-mimic", rel, "urdf"))
    for i, drawer in enumerate([False, True]):
        pkg = folder / f"ros_{i}" / "cabinet_description"
        rel = _write(folder, f"ros_{i}/cabinet_description/urdf/cabinet.urdf", _ros_package(rng, pkg, drawer))
        objects.append(ExternalObject(f"ros_{'drawer' if drawer else 'door'}_{i}", "urdf-ros-package", rel, "urdf"))
    (folder / "manifest.json").write_text(json.dumps([asdict(o) for o in objects], indent=2))
    return objects
