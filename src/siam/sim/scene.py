"""The simulated world: floor, lights, an articulated object, the xArm6 and its wrist camera.

Contacts: the object is fixed to the world and the robot's links carry no collision geometry, so
the simulation has no contacts. The arm moves the object only through the grasp, a ball-joint
(connect) equality constraint that is switched on while the gripper touches the part and off
when it lets go; while the robot holds still at the end of a pull, a weld at the pose the hand
and the part have then makes the grip rigid, as closed fingers are. Object bodies are
gravity-compensated, like friction hinges and drawer slides that hold a part where it is left.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from siam.errors import ObjectFormatError
from siam.sim.robot import ArmIndex, add_xarm
from siam.sim.urdf_loader import add_urdf
from siam.types import CameraIntrinsics, GTJoint, GTPart, JointType
from siam.urdf_io import validate_mjcf

OBJECT_PREFIX = "object/"
OBJECT_DAMPING_MIN = 0.5  # N m s/rad or N s/m: parts come to rest when released


@dataclass
class Scene:
    """A compiled world and the maps from MuJoCo ids to ground-truth parts."""

    model: mujoco.MjModel
    data: mujoco.MjData
    arm: ArmIndex
    K: CameraIntrinsics
    parts: list[GTPart]
    body_part: np.ndarray  # nbody, part id or -1 (world, robot)
    part_joint: dict[int, int]  # movable part id -> MuJoCo joint id
    part_body: dict[int, int]  # part id -> its root body
    grasp_eq: dict[int, int]  # part id (0: the static base) -> connect equality id
    grip_eq: dict[int, int]  # part id -> weld equality id (the rigid grip while holding still)
    T_world_object: np.ndarray
    object_name: str

    def joint_state(self, part: int) -> float:
        return float(self.data.qpos[self.model.jnt_qposadr[self.part_joint[part]]])

    def gt_joints(self, before: dict[int, float], after: dict[int, float]) -> list[GTJoint]:
        """Ground-truth joints in the world frame (axis and anchor from the current kinematics)."""
        joints = []
        for part, jid in self.part_joint.items():
            jtype = JointType.REVOLUTE if self.model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE else JointType.PRISMATIC
            axis = self.data.xaxis[jid] / np.linalg.norm(self.data.xaxis[jid])
            if self.model.jnt_limited[jid]:
                lower, upper = (float(v) for v in self.model.jnt_range[jid])
            else:  # continuous joints: a full turn either way
                lower, upper = -np.pi, np.pi
            parent_body = self.model.body_parentid[self.part_body[part]]
            joints.append(GTJoint(
                name=self.model.joint(jid).name.removeprefix(OBJECT_PREFIX), part=part, type=jtype, axis=axis,
                origin=self.data.xanchor[jid].copy(), lower=lower, upper=upper,
                state_before=before[part], state_after=after[part], parent_part=int(self.body_part[parent_body]),
            ))
        return joints

    def part_meshes(self) -> dict[int, trimesh.Trimesh]:
        """Every part's visual surface in the world frame at the current state."""
        pieces: dict[int, list[trimesh.Trimesh]] = {}
        m, d = self.model, self.data
        for g in range(m.ngeom):
            part = int(self.body_part[m.geom_bodyid[g]])
            if part < 0 or m.geom_group[g] > 2 or m.geom_rgba[g, 3] == 0:
                continue
            mesh = _geom_mesh(m, g)
            if mesh is None:
                continue
            T = np.eye(4)
            T[:3, :3] = d.geom_xmat[g].reshape(3, 3)
            T[:3, 3] = d.geom_xpos[g]
            mesh.apply_transform(T)
            pieces.setdefault(part, []).append(mesh)
        return {p: trimesh.util.concatenate(ms) for p, ms in sorted(pieces.items())}


def _geom_mesh(m: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    size = m.geom_size[g]
    t = m.geom_type[g]
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = m.geom_dataid[g]
        v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        return trimesh.Trimesh(m.mesh_vert[v0:v0 + nv].copy(), m.mesh_face[f0:f0 + nf].copy(), process=False)
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=32)
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(radius=size[0], subdivisions=2)
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(radius=size[0], height=2 * size[1])
    if t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        s = trimesh.creation.icosphere(subdivisions=2)
        s.apply_scale(size)
        return s
    return None  # planes, heightfields: not part of an object's surface


def _pose_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T[:3, :3]).ravel())
    return T[:3, 3].copy(), q


def new_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.compiler.balanceinertia = True  # pybullet's xArm inertias break the triangle inequality
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.timestep = 0.002
    spec.visual.quality.offsamples = 0  # no multisampling: llvmpipe renders 4x faster
    spec.visual.quality.shadowsize = 0
    spec.visual.map.znear = 0.01
    spec.visual.map.zfar = 50.0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    wb = spec.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[4, 4, 0.1], rgba=[0.62, 0.6, 0.56, 1])
    wb.add_light(name="sun", pos=[0.5, -0.5, 3.0], dir=[-0.1, 0.1, -1.0], diffuse=[0.6, 0.6, 0.6],
                 castshadow=False, type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    wb.add_light(name="fill", pos=[-1.0, 1.0, 2.0], dir=[0.5, -0.3, -1.0], diffuse=[0.25, 0.25, 0.25], castshadow=False)
    return spec


def build_scene(T_world_object: np.ndarray, K: CameraIntrinsics, urdf: Path | None = None,
                mjcf: Path | None = None, object_name: str = "object", scale: float = 1.0,
                robot: str = "mobile") -> Scene:
    """Compile the world with the object (from ``urdf`` or ``mjcf``) at ``T_world_object``, scaled
    by ``scale`` metres per unit, and the robot (``mobile``: the arm on a mobile base standing at
    the world origin facing +x; ``fixed``: the arm on the floor at the origin).

    Raises:
        ObjectFormatError: the object file fails :mod:`siam.urdf_io`'s validation (every problem
            named), MuJoCo cannot compile it, or it is no fixed-base object with a movable joint.
    """
    if (urdf is None) == (mjcf is None):
        raise ValueError("build_scene: give exactly one of urdf, mjcf")
    spec = new_spec()
    if urdf is not None:
        add_urdf(spec, spec.worldbody, Path(urdf), OBJECT_PREFIX, T_world_object, joint_damping_min=OBJECT_DAMPING_MIN,
                 triangle_inequality=True, scale=scale, estimate_inertia=True)
    else:
        _attach_mjcf(spec, Path(mjcf), T_world_object, scale)
    fovy = float(np.degrees(2 * np.arctan(K.height / 2 / K.fy)))
    add_xarm(spec, fovy, robot)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise ObjectFormatError(f"{urdf or mjcf}: MuJoCo cannot compile the object: {exc}") from exc
    arm = ArmIndex.of(model)
    parts, body_part, part_joint, part_body = _parts(model, arm, urdf or mjcf)
    # Grasp constraints are compile-time equalities: one connect per part, off until grasped (the
    # static base's too: a gripper closed on it holds on, and the pull feels it rigid).
    spec_eq, spec_grip = {}, {}
    for part, body in part_body.items():
        for names, kind, prefix in ((spec_eq, mujoco.mjtEq.mjEQ_CONNECT, "grasp"), (spec_grip, mujoco.mjtEq.mjEQ_WELD, "grip")):
            eq = spec.add_equality(name=f"{prefix}/{part}", type=kind, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                   name1=model.body(arm.ee_body).name, name2=model.body(body).name, active=False)
            names[part] = eq.name
    model = spec.compile()
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, K.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, K.height)
    for b in range(model.nbody):
        if body_part[b] >= 0:
            model.body_gravcomp[b] = 1.0
    for jid in part_joint.values():
        dof = model.jnt_dofadr[jid]
        model.dof_damping[dof] = max(model.dof_damping[dof], OBJECT_DAMPING_MIN)
    data = mujoco.MjData(model)
    grasp_eq = {part: model.equality(name).id for part, name in spec_eq.items()}
    grip_eq = {part: model.equality(name).id for part, name in spec_grip.items()}
    for part in part_joint:
        if not model.jnt_limited[part_joint[part]] and model.jnt_type[part_joint[part]] == mujoco.mjtJoint.mjJNT_SLIDE:
            raise ObjectFormatError(f"{urdf or mjcf}: prismatic joint {model.joint(part_joint[part]).name!r} has no limits")
    mujoco.mj_forward(model, data)
    return Scene(model, data, arm, K, parts, body_part, part_joint, part_body, grasp_eq, grip_eq,
                 np.asarray(T_world_object, float), object_name)


def _scale_lengths(child: mujoco.MjSpec, scale: float) -> None:
    """Every length of an MJCF scaled (metres per unit): positions, geom and site sizes, mesh
    scales, slide ranges. The elements carry their default classes' values already."""

    def scaled(v):
        v = np.asarray(v, float)
        return np.where(np.isnan(v), v, v * scale)

    for element in [*child.bodies, *child.geoms, *child.sites, *child.joints, *child.cameras, *child.lights,
                    *child.frames]:
        element.pos = scaled(element.pos)
    for body in child.bodies:
        body.ipos = scaled(body.ipos)
    for element in [*child.geoms, *child.sites]:
        element.size = scaled(element.size)
        element.fromto = scaled(element.fromto)
    for joint in child.joints:
        if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
            joint.range = scaled(joint.range)
    for mesh in child.meshes:
        mesh.scale = scaled(mesh.scale)


def _attach_mjcf(spec: mujoco.MjSpec, path: Path, T_world_object: np.ndarray, scale: float = 1.0) -> None:
    validate_mjcf(path)  # strict XML and finite numbers before MuJoCo's parser sees it
    try:
        child = mujoco.MjSpec.from_file(str(path))
        child.compile()
        if child.worldbody.geoms or any(b.joints for b in child.worldbody.bodies):
            child = _world_as_base(child, path)
        if scale != 1.0:
            _scale_lengths(child, scale)
            child.compile()
    except ValueError as exc:
        raise ObjectFormatError(f"{path}: MJCF does not load: {exc}") from exc
    pos, quat = _pose_quat(T_world_object)
    frame = spec.worldbody.add_frame(pos=pos, quat=quat)
    bodies = [b for b in child.worldbody.bodies]
    if not bodies:
        raise ObjectFormatError(f"{path}: MJCF worldbody holds no body to articulate")
    if len(bodies) > 1:
        # Several top-level bodies: gather them under one fixed root so the object has one base.
        root = spec.worldbody.add_body(name=OBJECT_PREFIX + "root", pos=pos, quat=quat)
        root.mass, root.fullinertia, root.explicitinertial = 1e-3, [1e-6, 1e-6, 1e-6, 0, 0, 0], True
        frame = root.add_frame()
    for b in bodies:
        frame.attach_body(b, OBJECT_PREFIX, "")


WORLD_BASE = "world_base"
"""The body that holds an MJCF's world geoms when the world is its base."""


def _world_as_base(child: mujoco.MjSpec, path: Path) -> mujoco.MjSpec:
    """An MJCF whose base is the world itself (static geoms directly in the worldbody, parts jointed
    to the world), as one fixed body ``world_base`` holding those geoms and the top-level bodies.

    The model is re-read from its own resolved XML (includes inlined, default classes kept), with
    the mesh and texture folders made absolute so that its assets still load; the file is not
    changed.
    """
    base_dir = path.resolve().parent
    for attr in ("meshdir", "texturedir"):
        folder = getattr(child, attr)
        setattr(child, attr, str(base_dir / folder) if folder else str(base_dir))
    root = ET.fromstring(child.to_xml())
    world = root.find("worldbody")
    base = ET.Element("body", name=WORLD_BASE)
    for element in list(world):
        if element.tag in ("geom", "site", "body", "frame"):
            world.remove(element)
            base.append(element)
    world.append(base)
    rebuilt = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    rebuilt.compile()
    return rebuilt


def _parts(model: mujoco.MjModel, arm: ArmIndex, source) -> tuple[list[GTPart], np.ndarray, dict, dict]:
    """Group object bodies into rigid parts: a body with a joint starts a part."""
    body_part = np.full(model.nbody, -1, dtype=np.int64)
    parts: list[GTPart] = []
    part_joint: dict[int, int] = {}
    part_body: dict[int, int] = {}
    for b in range(1, model.nbody):
        if b in arm.bodies or not model.body(b).name.startswith(OBJECT_PREFIX):
            continue
        parent = model.body_parentid[b]
        njnt, jadr = model.body_jntnum[b], model.body_jntadr[b]
        name = model.body(b).name.removeprefix(OBJECT_PREFIX)
        if njnt > 1:
            raise ObjectFormatError(f"{source}: body {name!r} has {njnt} joints; expected one joint per part")
        if njnt == 1 and int(model.jnt_type[jadr]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ObjectFormatError(f"{source}: body {name!r} has a free or ball joint; expected hinge or slide "
                                    "(the object must be fixed to the world)")
        if parent == 0 or body_part[parent] < 0:
            if parts:  # a second object root
                raise ObjectFormatError(f"{source}: expected one object root body, found another: {name!r}")
            if njnt:
                raise ObjectFormatError(f"{source}: the root body {name!r} has a joint; expected a fixed base")
            parts.append(GTPart(0, name, [name]))
            body_part[b] = 0
            part_body[0] = b
        elif njnt == 1:
            pid = len(parts)
            parts.append(GTPart(pid, name, [name]))
            body_part[b] = pid
            part_joint[pid] = int(jadr)
            part_body[pid] = b
        else:
            pid = int(body_part[parent])
            parts[pid].links.append(name)
            body_part[b] = pid
    if not parts:
        raise ObjectFormatError(f"{source}: no object body found")
    if not part_joint:
        raise ObjectFormatError(f"{source}: the object has no movable joint (expected revolute, continuous or prismatic)")
    return parts, body_part, part_joint, part_body


def random_object_pose(extent: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A pose in front of the arm, front face (object +x) towards the robot, within reach.

    Args:
        extent: 2 x 3 object-frame bounds (rest state).
    """
    front_distance = rng.uniform(0.45, 0.55)  # m from the robot base to the object's front face
    yaw_noise = rng.uniform(-0.3, 0.3)
    lateral = rng.uniform(-0.08, 0.08)
    yaw = np.pi + yaw_noise
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    # Place so that the front face centre lands at the chosen distance along the robot's view line.
    front_local = np.array([extent[1, 0], (extent[0, 1] + extent[1, 1]) / 2, 0.0])
    target = np.array([front_distance * np.cos(lateral), front_distance * np.sin(lateral), 0.0])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = target - R @ front_local
    return T


def free_object_pose(extent: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A pose for an object the mobile robot must go to: 0.8-1.5 m beyond its outline ahead of
    where the robot starts (within 30 degrees of its heading), at any yaw, so any side may face it.

    Args:
        extent: 2 x 3 object-frame bounds (rest state).
    """
    radius = float(np.linalg.norm(extent[1, :2] - extent[0, :2]) / 2)
    distance = radius + rng.uniform(0.8, 1.5)
    bearing = rng.uniform(-np.pi / 6, np.pi / 6)
    yaw = rng.uniform(-np.pi, np.pi)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    centre_local = np.array([(extent[0, 0] + extent[1, 0]) / 2, (extent[0, 1] + extent[1, 1]) / 2, 0.0])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = distance * np.array([np.cos(bearing), np.sin(bearing), 0.0]) - R @ centre_local
    return T
