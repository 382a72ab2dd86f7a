"""Simulation check of an exported model: load it in MuJoCo and PyBullet, let it settle under
gravity, sweep every joint across its limits, and replay the observed post-interaction view.

Each engine runs the same checks through a small adapter (:class:`_Sim`), so the two engines
differ only in how they load, step and report link poses. Nothing is written to the model folder.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pickle
import select
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Protocol

import numpy as np
import trimesh
import tyro

from siam.camera import DEPTH_NOISE_REFERENCE_Z2
from siam.config_check import config_problems, flag
from siam.errors import InvalidInputError, ObjectFormatError, UnknownNameError, format_problems
from siam.geometry import apply
from siam.mjcf import mujoco_spec
from siam.outputs import write_json
from siam.raycast import camera_rays, mesh_scene
from siam.types import CameraIntrinsics
from siam.urdf_io import load_urdf

REPLAY_NAME = "replay.json"
REPLAY_POINTS_NAME = "replay_points.npy"
REPLAY_FORMAT = "siam-replay"
REPLAY_FORMAT_VERSION = 1
MOVABLE = ("revolute", "prismatic")


# --- replay data ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ReplaySpec:
    """What the camera saw after the interaction, to be re-rendered from the model."""

    K: CameraIntrinsics
    T_world_cam: np.ndarray
    """4x4, OpenCV camera of the post-interaction frame to world."""
    T_world_base: np.ndarray
    """4x4, the URDF's base link frame in the world."""
    joint_states: dict[str, float]
    """URDF joint name -> joint state at the post-interaction frame (rad or m)."""
    observed: np.ndarray
    """M x 3 observed post-interaction object points, world frame, metres."""
    depth_noise_z2: float | None = None
    """The depth noise ``siam model`` measured in the capture (sigma / depth^2, m per m^2), or None."""


def write_replay(folder: Path, spec: ReplaySpec) -> None:
    """Write ``folder/replay.json`` and ``folder/replay_points.npy`` (names relative to ``folder``)."""
    folder = Path(folder)
    problems = _replay_problems(spec.K, spec.T_world_cam, spec.T_world_base, spec.joint_states, spec.observed)
    if spec.observed is None:
        problems.append("observed: expected M x 3 points, got None")
    if problems:
        raise InvalidInputError(format_problems("write_replay", problems))
    np.save(folder / REPLAY_POINTS_NAME, np.asarray(spec.observed, dtype=np.float64))
    doc = {
        "format": REPLAY_FORMAT,
        "format_version": REPLAY_FORMAT_VERSION,
        "intrinsics": spec.K.to_dict(),
        "T_world_cam": np.asarray(spec.T_world_cam, float).tolist(),
        "T_world_base": np.asarray(spec.T_world_base, float).tolist(),
        "joint_states": {k: float(v) for k, v in spec.joint_states.items()},
        "observed_points": REPLAY_POINTS_NAME,
    }
    if spec.depth_noise_z2 is not None:
        doc["depth_noise_z2"] = float(spec.depth_noise_z2)
    write_json(folder / REPLAY_NAME, doc)


def read_replay(folder: Path) -> ReplaySpec | None:
    """The replay spec of a model folder, or None when ``replay.json`` is absent.

    Raises:
        InvalidInputError: ``replay.json`` or its points file is malformed (every problem named).
    """
    path = Path(folder) / REPLAY_NAME
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"{path}: expected JSON, got a file that does not parse: {exc}") from exc
    if not isinstance(doc, dict):
        raise InvalidInputError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    problems = []
    if doc.get("format") != REPLAY_FORMAT or doc.get("format_version") != REPLAY_FORMAT_VERSION:
        problems.append(f"format: expected {REPLAY_FORMAT!r} version {REPLAY_FORMAT_VERSION}, "
                        f"got {doc.get('format')!r} version {doc.get('format_version')!r}")
    K = _parse(problems, "intrinsics", "width, height, fx, fy, cx, cy",
               lambda: CameraIntrinsics(**doc["intrinsics"]), doc.get("intrinsics"))
    T_world_cam = _parse(problems, "T_world_cam", "a 4x4 list of numbers",
                         lambda: np.array(doc["T_world_cam"], dtype=np.float64), doc.get("T_world_cam"))
    T_world_base = _parse(problems, "T_world_base", "a 4x4 list of numbers",
                          lambda: np.array(doc["T_world_base"], dtype=np.float64), doc.get("T_world_base"))
    states = doc.get("joint_states")
    if not isinstance(states, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                               for v in states.values()):
        problems.append(f"joint_states: expected an object of joint name -> number, got {states!r}")
        states = None
    observed = None
    fname = doc.get("observed_points")
    if not isinstance(fname, str) or Path(fname).is_absolute() \
            or not (path.parent / fname).resolve().is_relative_to(path.parent.resolve()):
        problems.append(f"observed_points: expected a file name relative to {path.parent}, got {fname!r}")
    else:
        observed = _parse(problems, "observed_points", f"a readable .npy file, {fname!r}",
                          lambda: np.load(path.parent / fname, allow_pickle=False), fname)
    problems += _replay_problems(K, T_world_cam, T_world_base, states, observed)
    noise = doc.get("depth_noise_z2")  # optional: older models have none
    if noise is not None and (isinstance(noise, bool) or not isinstance(noise, (int, float)) or not 0 <= noise < 1):
        problems.append(f"depth_noise_z2: expected a number in [0, 1) (m per m^2), got {noise!r}")
    if problems:
        raise InvalidInputError(format_problems(str(path), problems))
    return ReplaySpec(K=K, T_world_cam=T_world_cam, T_world_base=T_world_base,
                      joint_states={k: float(v) for k, v in states.items()}, observed=observed.astype(np.float64),
                      depth_noise_z2=None if noise is None else float(noise))


def _parse(problems: list[str], name: str, expected: str, read, got):
    """``read()``, or None with a problem noted when it fails."""
    try:
        return read()
    except (KeyError, TypeError, ValueError, OSError, InvalidInputError) as exc:
        problems.append(f"{name}: expected {expected}, got {got!r} ({type(exc).__name__}: {exc})")
        return None


def _replay_problems(K, T_world_cam, T_world_base, joint_states, observed) -> list[str]:
    """What is wrong with the replay fields; a None field was already reported and is skipped."""
    problems = []
    if K is not None and not isinstance(K, CameraIntrinsics):
        problems.append(f"K: expected CameraIntrinsics, got {type(K).__name__}")
    for name, T in (("T_world_cam", T_world_cam), ("T_world_base", T_world_base)):
        if T is None:
            continue
        T = np.asarray(T)
        rigid = T.shape == (4, 4) and np.all(np.isfinite(T)) and np.allclose(T[3], [0, 0, 0, 1]) \
            and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5) and np.linalg.det(T[:3, :3]) > 0
        if not rigid:
            problems.append(f"{name}: expected a rigid 4x4 transform, got {T.tolist()}")
    if joint_states is not None and not (isinstance(joint_states, dict) and all(
            isinstance(k, str) and np.isfinite(v) for k, v in joint_states.items())):
        problems.append(f"joint_states: expected joint name -> finite number, got {joint_states!r}")
    if observed is not None:
        obs = np.asarray(observed)
        if obs.ndim != 2 or obs.shape[1] != 3 or len(obs) == 0 or obs.dtype.kind != "f" or not np.all(np.isfinite(obs)):
            problems.append(f"observed: expected M x 3 finite float points (M > 0), got shape {obs.shape}, dtype {obs.dtype}")
    return problems


# --- configuration and report ---------------------------------------------------------------


@dataclass(frozen=True)
class VerifyConfig:
    """Check that an exported URDF loads and behaves in MuJoCo and PyBullet."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"timestep_s", "gravity_s", "sweep_s", "max_speed",
                                                    "engine_timeout_s"})

    urdf: tyro.conf.Positional[Path]
    """The model's URDF (``MODEL/object.urdf``)."""
    gravity_s: float = 1.0
    """Simulated seconds the model settles under gravity with its joints free."""
    sweep_s: float = 3.0
    """Simulated seconds to drive each joint from its lower to its upper limit and back."""
    replay_tolerance_mm: float = 15.0
    """Pass threshold of the replay Chamfer distance, millimetres, for a sensor as noisy as the one
    the tolerances were set for (sigma = 2 mm x depth^2)."""
    noise_aware: bool = True
    """Where ``replay.json`` says the capture's depth was noisier, allow for it: the tolerance grows
    by the mean distance that noise adds, 0.8 x (sigma - the reference) at the observed points."""
    engines: tuple[str, ...] = ("mujoco", "pybullet")
    """Simulators to check in."""
    timestep_s: float = 0.002
    """Simulation time step, seconds."""
    limit_tolerance: float = 0.05
    """Share of a joint's range it may pass either limit by under gravity."""
    reach_tolerance: float = 0.05
    """Share of a joint's range within which a swept joint must reach each limit."""
    max_speed: float = 50.0
    """Joint speeds above this under gravity mean the model blew up, rad/s or m/s."""
    crop_margin_m: float = 0.05
    """The replay compares points inside the observed cloud's bounding box grown by this, metres."""
    engine_timeout_s: float = 600.0
    """Wall-clock seconds one engine's checks may take, from when its process has started (the
    start-up has its own 300 s); past them the engine counts as hung and its check fails."""

    def __post_init__(self) -> None:
        _check_config(self)


@dataclass(frozen=True)
class CheckRow:
    """One check in one engine."""

    engine: str
    check: str
    passed: bool
    value: float | None
    unit: str
    detail: str


@dataclass(frozen=True)
class VerifyReport:
    """Every check that ran; the model passes when each row does (skipped rows pass)."""

    rows: list[CheckRow]

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.rows)

    def table(self) -> str:
        """An aligned text table of the rows and an overall verdict line."""
        header = ("engine", "check", "result", "value", "unit", "detail")
        body = [(r.engine, r.check, "pass" if r.passed else "FAIL",
                 "-" if r.value is None else f"{r.value:.4g}", r.unit, r.detail) for r in self.rows]
        widths = [max(len(row[i]) for row in [header, *body]) for i in range(len(header) - 1)]
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(row[:-1], widths)) + "  " + row[-1]
                 for row in [header, *body]]
        lines.insert(1, "  ".join("-" * w for w in widths) + "  " + "-" * len(header[-1]))
        n_failed = sum(not r.passed for r in self.rows)
        lines.append(f"{'PASSED' if self.passed else 'FAILED'}: {len(self.rows) - n_failed} of {len(self.rows)} checks passed")
        return "\n".join(lines)


# --- the model as read from its URDF --------------------------------------------------------


@dataclass(frozen=True)
class _Joint:
    name: str
    type: str  # "revolute" | "prismatic"
    lower: float
    upper: float

    @property
    def range(self) -> float:
        return self.upper - self.lower

    @property
    def unit(self) -> str:
        return "rad" if self.type == "revolute" else "m"


@dataclass(frozen=True)
class _Model:
    urdf: Path
    xml: bytes  # the URDF as read, for engines that load from memory
    mesh_paths: dict[str, Path]  # URDF mesh filename -> resolved file
    joints: list[_Joint]  # movable joints, URDF order
    visuals: dict[str, list[trimesh.Trimesh]]  # link -> visual meshes in the link frame
    root: str  # the root link


def _read_model(path: Path) -> _Model:
    """Parse and check the URDF at ``path`` (:func:`siam.urdf_io.validate_urdf`: strict XML, one
    tree, finite numbers, positive masses and inertias, meshes inside its folder) and require
    movable joints with limits.

    Raises:
        ObjectFormatError: ``path`` is no file, it does not parse or validate (every problem
            named), or it has no revolute or prismatic joint with limits ``lower < upper``.
    """
    path = Path(path)
    tree, urdf = load_urdf(path, meshes="inside")
    mesh_paths = dict(tree.mesh_files)
    robot = urdf.robot
    joints, problems = [], []
    for j in robot.joints:
        if j.type not in MOVABLE:
            continue
        lim = j.limit
        if lim is None or lim.lower is None or lim.upper is None or not lim.lower < lim.upper:
            got = "none" if lim is None else f"[{lim.lower}, {lim.upper}]"
            problems.append(f"joint {j.name!r}: expected <limit lower < upper>, got {got}")
            continue
        joints.append(_Joint(j.name, j.type, float(lim.lower), float(lim.upper)))
    if not joints and not problems:
        types = sorted({j.type for j in robot.joints}) or ["no joints"]
        problems.append(f"expected at least one movable (revolute or prismatic) joint, got {', '.join(types)}")
    if problems:
        raise ObjectFormatError(format_problems(str(path), problems))
    visuals = {link.name: [_visual_mesh(v, mesh_paths, path) for v in link.visuals if v.geometry is not None]
               for link in robot.links}
    return _Model(urdf=path, xml=path.read_bytes(), mesh_paths=mesh_paths, joints=joints,
                  visuals={k: [m for m in v if m is not None] for k, v in visuals.items()}, root=tree.root)


def _visual_mesh(visual, mesh_paths: dict[str, Path], urdf_path: Path) -> trimesh.Trimesh | None:
    """One visual geometry as a mesh in its link's frame (primitives included)."""
    g = visual.geometry
    if g.mesh is not None:
        try:
            mesh = trimesh.load(mesh_paths[g.mesh.filename], force="mesh", process=False)
        except Exception as exc:  # trimesh raises many kinds for unreadable files
            raise ObjectFormatError(f"{urdf_path}: mesh {g.mesh.filename!r} cannot be read: {exc}") from exc
        if g.mesh.scale is not None:
            mesh.apply_scale(np.broadcast_to(np.asarray(g.mesh.scale, float), (3,)))
    elif g.box is not None:
        mesh = trimesh.creation.box(extents=g.box.size)
    elif g.cylinder is not None:
        mesh = trimesh.creation.cylinder(radius=g.cylinder.radius, height=g.cylinder.length)
    elif g.sphere is not None:
        mesh = trimesh.creation.icosphere(radius=g.sphere.radius)
    else:
        return None
    if visual.origin is not None:
        mesh.apply_transform(visual.origin)
    return mesh


# --- engines --------------------------------------------------------------------------------


class _Sim(Protocol):
    """What the checks need from a simulator; joints are addressed in ``model.joints`` order."""

    dt: float

    def reset(self, q: np.ndarray) -> None:
        """Set joint positions, zero velocities."""

    def step(self, targets: np.ndarray | None) -> None:
        """Advance one step, joints free (None) or driven to position ``targets``."""

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions and velocities."""

    def link_poses(self) -> dict[str, np.ndarray]:
        """Link name -> 4x4 pose of the URDF link frame in the engine's world."""

    def close(self) -> None:
        """Free the engine's resources."""


class _MujocoSim:
    """MuJoCo's own URDF import: root link welded to the world, convex collision pieces."""

    def __init__(self, model: _Model, cfg: VerifyConfig) -> None:
        import mujoco

        self._mj = mujoco
        # Absolute paths: the model folder stays untouched and MuJoCo reads the files in place.
        spec = mujoco_spec(model.xml, lambda name: model.mesh_paths[name])
        spec.option.timestep = cfg.timestep_s
        self.m = spec.compile()
        self.d = mujoco.MjData(self.m)
        self.dt = cfg.timestep_s
        ids = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, j.name) for j in model.joints]
        if min(ids) < 0:
            missing = [j.name for j, i in zip(model.joints, ids) if i < 0]
            raise ObjectFormatError(f"{model.urdf}: MuJoCo did not import joints {missing}")
        self._qadr = self.m.jnt_qposadr[ids]
        self._dadr = self.m.jnt_dofadr[ids]
        self._gains: np.ndarray | None = None

    def reset(self, q: np.ndarray) -> None:
        mj = self._mj
        mj.mj_resetData(self.m, self.d)
        self.d.qpos[self._qadr] = q
        mj.mj_forward(self.m, self.d)
        # The joint-space inertia at the start scales the PD gains, so one natural frequency
        # fits a light door and a heavy drawer alike.
        M = np.zeros((self.m.nv, self.m.nv))
        mj.mj_fullM(self.m, self.d, M)
        self._gains = np.diag(M)[self._dadr].copy()

    def step(self, targets: np.ndarray | None) -> None:
        self.d.qfrc_applied[:] = 0.0
        if targets is not None:
            q, qd = self.state()
            # Inertia-scaled PD plus what gravity, Coriolis and the joint's own damping take away:
            # the drive tests the model's range, not its damping (a light lid with the exported
            # damping would lag a 3 s sweep).
            self.d.qfrc_applied[self._dadr] = self._gains * _pd(q, qd, targets) \
                + self.d.qfrc_bias[self._dadr] - self.d.qfrc_passive[self._dadr]
        self._mj.mj_step(self.m, self.d)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.d.qpos[self._qadr].copy(), self.d.qvel[self._dadr].copy()

    def link_poses(self) -> dict[str, np.ndarray]:
        self._mj.mj_kinematics(self.m, self.d)
        poses = {}
        for b in range(1, self.m.nbody):
            T = np.eye(4)
            T[:3, :3] = self.d.xmat[b].reshape(3, 3)
            T[:3, 3] = self.d.xpos[b]
            poses[self.m.body(b).name] = T
        return poses

    def close(self) -> None:
        pass


class _PybulletSim:
    """PyBullet DIRECT client, fixed base, self-collision between links (parent included)."""

    def __init__(self, model: _Model, cfg: VerifyConfig) -> None:
        import pybullet as p

        self._p = p
        self._client = p.connect(p.DIRECT)
        try:
            c = self._client
            p.setGravity(0, 0, -9.81, physicsClientId=c)
            p.setTimeStep(cfg.timestep_s, physicsClientId=c)
            # Links of one body ignore each other unless asked; a drawer must meet its carcass
            # in PyBullet as it does in MuJoCo, where the welded root collides with every link.
            flags = p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_SELF_COLLISION | p.URDF_USE_SELF_COLLISION_INCLUDE_PARENT
            self._body = p.loadURDF(str(model.urdf.resolve()), useFixedBase=True, flags=flags, physicsClientId=c)
            if self._body < 0:
                raise ObjectFormatError(f"{model.urdf}: PyBullet could not load the URDF")
            info = [p.getJointInfo(self._body, i, physicsClientId=c) for i in range(p.getNumJoints(self._body, physicsClientId=c))]
            index = {row[1].decode(): row[0] for row in info}
            missing = [j.name for j in model.joints if j.name not in index]
            if missing:
                raise ObjectFormatError(f"{model.urdf}: PyBullet did not import joints {missing}")
            self._idx = [index[j.name] for j in model.joints]
            self._links = {row[12].decode(): row[0] for row in info}
            self._root = p.getBodyInfo(self._body, physicsClientId=c)[0].decode()
            self.dt = cfg.timestep_s
        except BaseException:
            p.disconnect(self._client)
            raise

    def reset(self, q: np.ndarray) -> None:
        p, c = self._p, self._client
        for i, qi in zip(self._idx, q):
            p.resetJointState(self._body, i, float(qi), 0.0, physicsClientId=c)

    def step(self, targets: np.ndarray | None) -> None:
        p, c = self._p, self._client
        if targets is None:
            # The default motor holds every joint still; force 0 releases it.
            p.setJointMotorControlArray(self._body, self._idx, p.VELOCITY_CONTROL, forces=[0.0] * len(self._idx),
                                        physicsClientId=c)
        else:
            p.setJointMotorControlArray(self._body, self._idx, p.POSITION_CONTROL, targetPositions=list(targets),
                                        forces=[_PYBULLET_MAX_FORCE] * len(self._idx), physicsClientId=c)
        p.stepSimulation(physicsClientId=c)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        states = self._p.getJointStates(self._body, self._idx, physicsClientId=self._client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def link_poses(self) -> dict[str, np.ndarray]:
        p, c = self._p, self._client
        # The base pose PyBullet reports is that of its inertial frame; undo the offset.
        pos, quat = p.getBasePositionAndOrientation(self._body, physicsClientId=c)
        ipos, iquat = p.getDynamicsInfo(self._body, -1, physicsClientId=c)[3:5]
        poses = {self._root: _pose(pos, quat) @ np.linalg.inv(_pose(ipos, iquat))}
        for name, i in self._links.items():
            state = p.getLinkState(self._body, i, computeForwardKinematics=True, physicsClientId=c)
            poses[name] = _pose(state[4], state[5])  # URDF link frame, not the inertial frame
        return poses

    def close(self) -> None:
        self._p.disconnect(self._client)


ENGINES: dict[str, type] = {"mujoco": _MujocoSim, "pybullet": _PybulletSim}

_PD_HZ = 4.0  # natural frequency of the sweep's PD drive, well under the 1/(2 dt) step rate
# PyBullet's position motor force bound, N or N m: the sweep tests the model's range and
# contacts, not its actuators, so the bound is far above what a door or drawer needs.
_PYBULLET_MAX_FORCE = 1e4


def _pd(q: np.ndarray, qd: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Critically damped PD acceleration towards ``targets``."""
    w = 2 * math.pi * _PD_HZ
    return w * w * (targets - q) - 2 * w * qd


def _pose(pos, quat_xyzw) -> np.ndarray:
    x, y, z, w = quat_xyzw
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.quaternion_matrix([w, x, y, z])[:3, :3]
    T[:3, 3] = pos
    return T


@contextlib.contextmanager
def _quiet_fds():
    """Silence C-level stdout and stderr (PyBullet prints its build time and loader chatter)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


# --- checks ---------------------------------------------------------------------------------


def verify(cfg: VerifyConfig) -> VerifyReport:
    """Load ``cfg.urdf`` in each engine and run its checks, one row each:

    - ``load``: the engine imports the URDF (MuJoCo: root link welded to the world; PyBullet:
      fixed base, links colliding with each other and with their parent, like MuJoCo's).
    - ``gravity <joint>``: ``gravity_s`` from joint position 0 with the joints free; states stay
      finite, within the limits +- ``limit_tolerance`` of the range, and under ``max_speed``.
    - ``sweep <joint>``: a PD drive takes the joint lower -> upper -> lower in ``sweep_s`` (the
      others held at 0); it must come within ``reach_tolerance`` of the range of both limits.
    - ``replay``: with a ``replay.json`` next to the URDF, the symmetric Chamfer distance (mm)
      between the observed post-interaction points and a ray-cast of the model posed at the
      observed joint states, both cropped to the observed box + ``crop_margin_m``; it passes
      at most ``replay_tolerance_mm``. Without the file the row says it was skipped (and passes).

    The URDF is validated (:func:`siam.urdf_io.validate_urdf`) before any engine sees it, and
    each engine runs in its own process (:func:`run_isolated`): an engine that crashes (a
    segfault, an abort) fails the check it died in instead of taking this process with it.

    Returns:
        One row per check, joint and engine; a failing check is a row, not an exception.

    Raises:
        InvalidInputError: ``replay.json`` is malformed.
        ObjectFormatError: the URDF is no file, does not parse or validate, references a mesh
            outside its folder or a missing one, or has no movable joint.
    """
    model = _read_model(cfg.urdf)
    replay = read_replay(model.urdf.parent)
    if replay is not None:
        names = {j.name for j in model.joints}
        extra = sorted(set(replay.joint_states) - names)
        if extra:
            raise InvalidInputError(f"{model.urdf.parent / REPLAY_NAME}: joint_states: expected joints of "
                                    f"{sorted(names)}, got unknown {extra}")
    rows: list[CheckRow] = []
    for engine in cfg.engines:
        rows += run_isolated(engine, _check_engine, engine, model, replay, cfg, timeout_s=cfg.engine_timeout_s)
    return VerifyReport(rows=rows)


# Steps one check may take: a time step far below the durations would run for days.
_MAX_STEPS = 10_000_000


def _check_config(cfg: VerifyConfig) -> None:
    """Raise naming every ``cfg`` field out of range (as its ``--flag``), expected and got.

    Raises:
        UnknownNameError: an engine is not one of ``ENGINES`` (with any other problems).
        InvalidInputError: a number is not finite or out of range (``siam.config_check``), or a
            check would take more than ``_MAX_STEPS`` steps (every problem named in one error).
    """
    problems = config_problems(cfg)
    dt = cfg.timestep_s
    for field in ("gravity_s", "sweep_s"):
        duration = getattr(cfg, field)
        if all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in (dt, duration)) \
                and duration / dt > _MAX_STEPS:
            problems.append(f"{flag(field)}: expected at most {_MAX_STEPS:.0e} time steps of "
                            f"--timestep-s {dt:g}, got {duration / dt:.3g}")
    engines, unknown = cfg.engines, []
    if isinstance(engines, str) or not isinstance(engines, (tuple, list)) or not engines:
        problems.append(f"--engines: expected one or more of {sorted(ENGINES)}, got {engines!r}")
    elif unknown := [e for e in engines if e not in ENGINES]:
        problems.append(f"--engines: expected names from {sorted(ENGINES)}, got {unknown}")
    elif len(set(engines)) != len(engines):
        problems.append(f"--engines: expected distinct names, got {list(engines)}")
    if problems:
        raise (UnknownNameError if unknown else InvalidInputError)(format_problems("verify", problems))


# --- engine isolation -----------------------------------------------------------------------


class _Channel(Protocol):
    """Where an engine's checks report: the check about to run, then each finished row."""

    def start(self, check: str) -> None: ...

    def add(self, row: CheckRow) -> None: ...


class _PipeChannel:
    """The child's end: each report is one pickle, flushed, so the parent has it before a crash."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def start(self, check: str) -> None:
        self.send(("start", check))

    def add(self, row: CheckRow) -> None:
        self.send(("row", row))

    def send(self, message: tuple) -> None:
        pickle.dump(message, self._stream)
        self._stream.flush()


class _ChildTraceback(Exception):
    """The traceback text of an exception raised in an engine process."""


# The child is a fresh interpreter (``python -c``), not a fork: a fork would inherit this
# process's threads and GL state, and multiprocessing's spawn would re-run the caller's script.
_CHILD_CODE = "from siam.export.verify import _child_main; _child_main()"
# Seconds an engine process may take to start (the interpreter and the imports ``target``
# needs) before the limit of ``run_isolated``'s ``timeout_s`` begins.
STARTUP_LIMIT_S = 300.0


def run_isolated(engine: str, target: Callable[..., None], *args, timeout_s: float | None = None) -> list[CheckRow]:
    """Run ``target(channel, *args)`` in a new Python process and return the rows it reported.

    ``target`` (a module-level function) reports through ``channel.start(check)`` before each
    check and ``channel.add(row)`` after it. The child inherits the environment (``MUJOCO_GL``
    and the rest) and ``sys.path``. When it dies before finishing, the rows it finished are
    kept and the check it was in fails: ``CheckRow(engine, check, False, None, "", "engine
    process died with signal 11 (SIGSEGV)")`` (or the exit status).

    Args:
        engine: the engine name the rows are for.
        target: a function picklable by reference, called as ``target(channel, *args)``.
        *args: picklable arguments.
        timeout_s: wall-clock seconds ``target`` may take; past them the child is killed and the
            check it was in fails ("did not finish within ... s"). They count from the moment the
            child has imported ``target`` and starts it: the interpreter's start-up, which a busy
            machine slows to many seconds, has its own limit (``STARTUP_LIMIT_S``, or
            ``timeout_s`` when longer). None: no limit.

    Returns:
        The rows, in the order reported.

    Raises:
        Exception: what ``target`` raised in the child, chained to the child's traceback text.
    """
    # sys.path first, as its own pickle: the child needs it to import ``target``'s module.
    payload = pickle.dumps(list(sys.path)) + pickle.dumps((target, args), protocol=pickle.HIGHEST_PROTOCOL)
    read_fd, write_fd = os.pipe()
    # Unbuffered: select() must see every report the child wrote, none held in a read-ahead buffer.
    with os.fdopen(read_fd, "rb", buffering=0) as reports:
        try:
            child = subprocess.Popen([sys.executable, "-c", _CHILD_CODE, str(write_fd)], stdin=subprocess.PIPE,
                                     pass_fds=(write_fd,))
        finally:
            os.close(write_fd)  # the parent keeps no write end, so a dead child reads as end of file
        try:
            with contextlib.suppress(BrokenPipeError):  # a child that died before reading it
                child.stdin.write(payload)
                child.stdin.close()
            reader = _Reports(reports, timeout_s)
            reader.read_all()
            if reader.hung:
                child.kill()
            child.wait()
        finally:
            if child.poll() is None:  # interrupted: take the engine down with us
                child.kill()
                child.wait()
    return reader.rows_for(engine, child.returncode)


class _Reports:
    """The parent's end: reads the child's reports until it finishes, dies or runs out of time."""

    def __init__(self, stream, timeout_s: float | None) -> None:
        self._stream, self._timeout_s = stream, timeout_s
        self.rows: list[CheckRow] = []
        self.check, self.outcome, self.hung, self.ready = "load", None, False, False
        self._startup_s = None if timeout_s is None else max(timeout_s, STARTUP_LIMIT_S)
        self._deadline = None if timeout_s is None else time.monotonic() + self._startup_s

    def read_all(self) -> None:
        while self.outcome is None:
            wait = None if self._deadline is None else max(0.0, self._deadline - time.monotonic())
            if wait is not None and not select.select([self._stream], [], [], wait)[0]:
                self.hung = True
                return
            try:
                kind, item = pickle.load(self._stream)
            except (EOFError, pickle.UnpicklingError):
                return
            if kind == "ready":  # start-up is over: the target's own limit begins
                self.ready = True
                self._deadline = None if self._timeout_s is None else time.monotonic() + self._timeout_s
            elif kind == "start":
                self.check = item
            elif kind == "row":
                self.rows.append(item)
            else:
                self.outcome = (kind, item)

    def rows_for(self, engine: str, returncode: int) -> list[CheckRow]:
        """The rows reported, plus a failed row for the check the child was in when it ended
        unfinished; re-raises what the target raised."""
        if self.outcome is not None and self.outcome[0] == "error":
            exc, text = self.outcome[1]
            raise exc from _ChildTraceback(text)
        if self.hung and self.ready:
            detail = f"engine process did not finish within {self._timeout_s:g} s (killed)"
        elif self.hung:
            detail = f"engine process did not start within {self._startup_s:g} s (killed)"
        elif self.outcome is None:
            detail = _death(returncode)
        else:
            return self.rows
        return [*self.rows, CheckRow(engine, self.check, False, None, "", detail)]


def _death(returncode: int) -> str:
    """How a child process that did not finish ended."""
    if returncode >= 0:
        return f"engine process exited with status {returncode} before finishing"
    try:
        return f"engine process died with signal {-returncode} ({signal.Signals(-returncode).name})"
    except ValueError:  # a signal number Python has no name for
        return f"engine process died with signal {-returncode}"


def _child_main() -> None:
    """Entry point of an engine process: read sys.path and ``(target, args)`` from stdin, run
    ``target``, report to the file descriptor named by ``sys.argv[1]``."""
    stdin = sys.stdin.buffer
    sys.path[:] = [*pickle.load(stdin), *(p for p in sys.path if p)]
    with os.fdopen(int(sys.argv[1]), "wb") as stream:
        channel = _PipeChannel(stream)
        target, args = pickle.load(stdin)
        channel.send(("ready", None))
        try:
            target(channel, *args)
        except BaseException as exc:  # everything goes back to the parent, which re-raises it
            text = traceback.format_exc()
            try:
                pickle.dumps(exc)
            except Exception:  # an exception that does not pickle goes back as its text
                exc = RuntimeError(f"{type(exc).__name__}: {exc}")
            channel.send(("error", (exc, text)))
        else:
            channel.send(("done", None))


def _check_engine(channel: _Channel, engine: str, model: _Model, replay: ReplaySpec | None,
                  cfg: VerifyConfig) -> None:
    """Every check of one engine, reported through ``channel`` as it runs."""
    channel.start("load")
    try:
        with _quiet_fds() if engine == "pybullet" else contextlib.nullcontext():
            sim = ENGINES[engine](model, cfg)
    except Exception as exc:  # any engine error while loading is the failed load check
        channel.add(CheckRow(engine, "load", False, None, "", f"{type(exc).__name__}: {exc}"))
        return
    try:
        n = len(model.joints)
        channel.add(CheckRow(engine, "load", True, None, "", f"{n} movable joint{'' if n == 1 else 's'}"))
        channel.start("gravity")
        for row in _check_gravity(engine, sim, model, cfg):
            channel.add(row)
        for row in _check_sweep(engine, sim, model, cfg, started=channel.start):
            channel.add(row)
        channel.start("replay")
        channel.add(_check_replay(engine, sim, model, replay, cfg))
    finally:
        sim.close()


def _home(model: _Model) -> np.ndarray:
    """Joint position 0 (the exported pre-interaction state), clipped into the limits."""
    return np.array([min(max(0.0, j.lower), j.upper) for j in model.joints])


def _check_gravity(engine: str, sim: _Sim, model: _Model, cfg: VerifyConfig) -> list[CheckRow]:
    """From joint position 0 with every joint free: positions and speeds stay finite, within the
    limits (+- limit_tolerance of the range) and under max_speed."""
    sim.reset(_home(model))
    n = len(model.joints)
    q_lo, q_hi, speed = np.full(n, np.inf), np.full(n, -np.inf), np.zeros(n)
    finite = True
    for _ in range(max(1, round(cfg.gravity_s / sim.dt))):
        sim.step(None)
        q, qd = sim.state()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            finite = False
            break
        q_lo, q_hi, speed = np.minimum(q_lo, q), np.maximum(q_hi, q), np.maximum(speed, np.abs(qd))
    rows = []
    for k, j in enumerate(model.joints):
        tol = cfg.limit_tolerance * j.range
        inside = q_lo[k] >= j.lower - tol and q_hi[k] <= j.upper + tol
        ok = finite and inside and speed[k] < cfg.max_speed
        detail = (f"non-finite state within {cfg.gravity_s} s" if not finite else
                  f"q in [{q_lo[k]:.4g}, {q_hi[k]:.4g}] {j.unit}, limits [{j.lower:.4g}, {j.upper:.4g}] +- {tol:.3g}")
        rows.append(CheckRow(engine, f"gravity {j.name}", ok, float(speed[k]) if finite else None,
                             f"max {j.unit}/s", detail))
    return rows


def _sweep_targets(start: float, j: _Joint, sweep_s: float, dt: float) -> tuple[np.ndarray, int]:
    """Targets start -> lower -> upper (hold) -> lower (hold), and the step where the return
    to the lower limit begins. Holds take 15% of ``sweep_s`` each; moves share the rest."""
    hold = 0.15 * sweep_s
    legs = [abs(j.lower - start), j.range, j.range]
    move = (sweep_s - 2 * hold) / sum(legs)
    knots_t = np.cumsum([0, legs[0] * move, legs[1] * move, hold, legs[2] * move, hold])
    knots_q = [start, j.lower, j.upper, j.upper, j.lower, j.lower]
    t = np.arange(1, max(2, round(sweep_s / dt)) + 1) * dt
    return np.interp(t, knots_t, knots_q), int(np.searchsorted(t, knots_t[3]))


def _check_sweep(engine: str, sim: _Sim, model: _Model, cfg: VerifyConfig,
                 started=lambda check: None) -> list[CheckRow]:
    """Drive each joint lower -> upper -> lower (the others held at 0) with a PD drive; it must
    come within reach_tolerance of the range to both limits and stay finite. ``started(check)``
    hears of each joint's check before it runs."""
    rows = []
    home = _home(model)
    for k, j in enumerate(model.joints):
        started(f"sweep {j.name}")
        sim.reset(home)
        path, turn = _sweep_targets(home[k], j, cfg.sweep_s, sim.dt)
        reached_hi, reached_lo, finite = -np.inf, np.inf, True
        targets = home.copy()
        for step, target in enumerate(path):
            targets[k] = target
            sim.step(targets)
            q, qd = sim.state()
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                finite = False
                break
            if step < turn:
                reached_hi = max(reached_hi, q[k])
            else:
                reached_lo = min(reached_lo, q[k])
        short = max(j.upper - reached_hi, reached_lo - j.lower, 0.0) / j.range
        ok = finite and short <= cfg.reach_tolerance
        detail = ("non-finite state during the sweep" if not finite else
                  f"reached [{reached_lo:.4g}, {reached_hi:.4g}] of [{j.lower:.4g}, {j.upper:.4g}] {j.unit}")
        rows.append(CheckRow(engine, f"sweep {j.name}", ok, 100.0 * short if finite else None,
                             "% range short", detail))
    return rows


def _check_replay(engine: str, sim: _Sim, model: _Model, replay: ReplaySpec | None, cfg: VerifyConfig) -> CheckRow:
    """Pose the model at the post-interaction joint states, ray-cast the capture camera and
    compare with the observed points: symmetric Chamfer distance in mm (mean of the two mean
    nearest-neighbour distances), both clouds cropped to the observed bounding box + margin (not
    below the observed cloud's lowest point)."""
    if replay is None:
        return CheckRow(engine, "replay", True, None, "mm", f"skipped: no {REPLAY_NAME} next to the URDF")
    q = _home(model)
    for k, j in enumerate(model.joints):
        q[k] = replay.joint_states.get(j.name, q[k])
    sim.reset(q)
    poses = sim.link_poses()
    T_engine_root = poses[model.root]
    meshes = []
    for link, visuals in model.visuals.items():
        # Engines place the root anywhere they like; the URDF base frame is the root link frame.
        T_world_link = replay.T_world_base @ np.linalg.inv(T_engine_root) @ poses[link]
        for mesh in visuals:
            meshes.append(mesh.copy().apply_transform(T_world_link))
    rendered = _raycast_points(meshes, replay.K, replay.T_world_cam)
    lo = replay.observed.min(axis=0) - cfg.crop_margin_m
    hi = replay.observed.max(axis=0) + cfg.crop_margin_m
    # The observed cloud stops at the floor band its cut removed (a box's bottom, a plinth);
    # the model is compared above the same height, not below it.
    lo[2] = replay.observed[:, 2].min()
    rendered = rendered[np.all((rendered >= lo) & (rendered <= hi), axis=1)]
    if len(rendered) == 0:
        return CheckRow(engine, "replay", False, None, "mm", "the model casts no points near the observed cloud")
    from scipy.spatial import cKDTree

    to_model = cKDTree(rendered).query(replay.observed)[0].mean()
    to_observed = cKDTree(replay.observed).query(rendered)[0].mean()
    chamfer_mm = 1000.0 * (to_model + to_observed) / 2
    tolerance, why = _replay_tolerance(replay, cfg)
    return CheckRow(engine, "replay", bool(chamfer_mm <= tolerance), float(chamfer_mm), "mm",
                    f"observed->model {1000 * to_model:.1f} mm, model->observed {1000 * to_observed:.1f} mm, "
                    f"{len(replay.observed)} vs {len(rendered)} points, tolerance {tolerance:.1f} mm{why}")


def _replay_tolerance(replay: ReplaySpec, cfg: VerifyConfig) -> tuple[float, str]:
    """The replay's pass threshold (mm) for the capture's depth noise, and what it allowed for."""
    extra = 0.0 if replay.depth_noise_z2 is None or not cfg.noise_aware else \
        max(0.0, replay.depth_noise_z2 - DEPTH_NOISE_REFERENCE_Z2)
    if extra == 0.0:
        return cfg.replay_tolerance_mm, ""
    cam = apply(np.linalg.inv(replay.T_world_cam), replay.observed)
    added_mm = 1000.0 * 0.8 * extra * float(np.mean(cam[:, 2] ** 2))  # E|N(0, s)| = 0.8 s
    return cfg.replay_tolerance_mm + added_mm, (f" ({cfg.replay_tolerance_mm:g} + {added_mm:.1f} for depth noise of "
                                                f"{1000 * replay.depth_noise_z2:.2f} mm x depth^2)")


def _raycast_points(meshes: list[trimesh.Trimesh], K: CameraIntrinsics, T_world_cam: np.ndarray) -> np.ndarray:
    """World points the camera (OpenCV: x right, y down, z forward) sees on ``meshes``."""
    import open3d as o3d

    scene = mesh_scene(meshes)
    v, u = np.mgrid[0:K.height, 0:K.width]
    # Pixel centres at integer coordinates, as the capture's back-projection assumes.
    origins, dirs = camera_rays(K, T_world_cam, u, v)
    rays = o3d.core.Tensor(np.hstack([origins, dirs]).astype(np.float32))
    t_hit = scene.cast_rays(rays)["t_hit"].numpy().astype(np.float64)
    hit = np.isfinite(t_hit)
    return origins[hit] + t_hit[hit, None] * dirs[hit]
