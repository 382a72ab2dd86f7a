"""One robot-object interaction: observe, grasp, pull compliantly, release, look around, observe.

Every motion is physical: the arm's joints are position servos tracking an IK solution of a
Cartesian target, the part moves only through the grasp constraint, and the wrist camera rides
on the gripper. During the pull the target is kept a few centimetres ahead of the gripper along
a pull direction that turns towards the direction the handle actually moves, so the handle
follows the joint's own path even when the proposed direction is off (admittance-style
compliance). The motion is capped by reading the true joint position: the paper's protocol of
moving a part by at most 40% of its range, used only to stop the arm, never by modeling.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import partial
from typing import ClassVar

import mujoco
import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial.transform import Rotation, Slerp

from siam.camera import opengl_to_opencv
from siam.config_check import check_config
from siam.errors import InvalidInputError, NothingLikelyMovableError, NotVisibleError, UnreachableError
from siam.geometry import motion_primitive
from siam.sim import placement
from siam.sim.render import DepthNoiseConfig, FrameRenderer, Sensor
from siam.sim.robot import HOME_Q, IKSolver, shoulder_position
from siam.sim.scene import Scene
from siam.sim.sensor import PoseError
from siam.types import EETrajectory, GraspProposal, RGBDFrame, unit

GRIPPER_CLOSED = 0.85  # drive joint angle with the fingers closed
PROTOCOL_MAX_FRACTION = 0.4
PULL_REACH_STEPS_M = (0.06, 0.12, 0.18, 0.24, 0.30, 0.36)  # the stretch of a pull a base pose is judged by
NO_VIEW = "no viewpoint the arm reaches sees the object whole"
FACE_GRASP_DEG = 30.0  # look again, facing the grasp, when the first view is further off it
CONFIDENT_SCORE = 0.6
"""A proposal scoring less (the learned prior's movable-times-graspable probability) makes the
robot look from the other sides too and act from the surest view: at the start without
``InteractionConfig.survey``, and after a failed grasp."""
CERTAIN_SCORE = 1.0
"""A proposal this sure (the oracle's) ends the survey of the sides: no side can be surer."""
TOP_DEG = 25.0
"""A grasp whose approach is within this of straight down holds a face turned up (a top); a lift
off a top, however sure, makes the robot look from the other sides before it acts (``lifts_a_top``)."""
STILL_DEPTH_M = 0.005  # a pixel whose depth changed more than this between two looks moved
STILL_SHARE = 0.002  # the scene is still when fewer pixels than this share moved
HELD_STILL_M = 0.0005  # the held point is still when it moved less than this in 0.1 s ...
HELD_STILL_PERIODS = 3  # ... in so many periods in a row
BASE_SPEED = 0.5  # m/s, planar
BASE_TURN = 0.8  # rad/s
LIFT_SPEED = 0.25  # m/s
# Arm postures IK starts from when the current one fails: reaching forward, low, high, over.
IK_SEEDS = (HOME_Q, np.array([0.0, -0.9, -0.6, 0.0, 1.2, 0.0]), np.array([0.0, 0.3, -1.2, 0.0, 0.9, 0.0]),
            np.array([0.0, -0.2, -1.8, 0.0, 2.0, 0.0]), np.array([0.0, 0.6, -0.6, 0.0, 1.5, 0.0]))


@dataclass(frozen=True)
class InteractionConfig:
    """How the arm interacts."""

    target_fraction: tuple[float, float] = (0.25, 0.37)
    """Range of the share of the joint range to move, drawn per run (at most the protocol's 0.4)."""
    pregrasp_distance: float = 0.10
    """Stand-off before the final approach (m)."""
    touch_tolerance: float = 0.02
    """The grasp engages when the fingertips are this close to the part (m)."""
    pull_lead: float = 0.03
    """How far the compliant target runs ahead of the gripper (m)."""
    pull_speed: float = 0.08
    """Target speed of the handle during the pull (m/s)."""
    pull_timeout: float = 8.0
    """The pull gives up after this long (s)."""
    control_hz: float = 100.0
    """Rate of the arm's position control loop (Hz)."""
    max_attempts: int = 3
    """Grasps before giving up. Each pulls the proposed way and, when the held point does not
    follow, the other way while still holding; then the next grasp candidate, none on a face
    already found rigid."""
    min_held_motion_m: float = 0.01
    """An attempt moved the part when the held point (the closed gripper) travelled this far (m):
    the robot's own sensing decides, not the simulator's joint state ..."""
    seen_motion_m: float = 0.03
    """... or, when it did not, when the wrist camera, back at the viewpoint, sees the depth of at
    least ``seen_motion_share`` of its pixels changed by more than this (m) from the pre frame (a
    door grasped beside its hinge swings while the held point travels millimetres) ..."""
    seen_motion_share: float = 0.01
    """... this share of the pixels with depth in both images."""
    reach_deeper_m: float = 0.015
    """When the gripper closes on nothing (the fingers close fully: the contact point the cloud
    gave lay in front of the surface, by the sensor's noise at range), it opens, reaches this much
    further along the approach and closes again ...  (m; 0: never)"""
    reach_deeper_times: int = 2
    """... at most this many times, before the attempt counts as one that held nothing."""
    survey: bool = False
    """A mobile robot looks from every side it reaches before its first grasp and acts from the
    surest proposal of all (seen from behind, a cabinet's top looks like a box's lid); off, it
    acts from the first side whose proposal scores at least 0.6 (``CONFIDENT_SCORE``) and is no
    lift off a top (``lifts_a_top``: that one only when no side is surer), the sides facing
    where it starts first. On, the first grasp succeeds more often on objects turned away from
    the robot, and on the others the surest of more proposals is more often a wrong one
    (docs/benchmarks.md, 2026-12-24, twelfth session)."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"control_hz", "max_attempts", "min_held_motion_m", "pull_speed",
                                                    "pull_timeout", "seen_motion_m"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"seen_motion_share"})

    def __post_init__(self) -> None:
        check_config(self)
        lo, hi = self.target_fraction
        if not 0 < lo <= hi <= PROTOCOL_MAX_FRACTION:
            raise InvalidInputError(f"target_fraction: expected 0 < lo <= hi <= {PROTOCOL_MAX_FRACTION}, got {self.target_fraction}")


@dataclass
class InteractionResult:
    pre: RGBDFrame
    post: RGBDFrame
    views: list[RGBDFrame]
    trajectory: EETrajectory
    grasped_part: int | None
    moved: bool
    reason: str
    states_before: dict[int, float]
    states_after: dict[int, float]
    qpos_pre: np.ndarray  # full simulation state at the pre frame, for ground truth
    attempts: list[dict] = field(default_factory=list)  # every attempt, as capture.json records it
    placements: list[dict] = field(default_factory=list)  # every base pose, as capture.json records it
    view_states: list[dict[int, float]] = field(default_factory=list)  # part id -> joint state, per view
    looks: list[RGBDFrame] = field(default_factory=list)  # the untouched object from other poses (Capture.looks)
    look_states: list[dict[int, float]] = field(default_factory=list)  # part id -> joint state, per look


def look_at_camera(eye: np.ndarray, target: np.ndarray, portrait: bool = False) -> np.ndarray:
    """``T_world_cam`` (OpenCV axes) at ``eye`` looking at ``target`` with image-up = world-up
    (``portrait``: image-left = world-up, the camera rolled a quarter turn for tall objects)."""
    z = unit(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = unit(x if np.linalg.norm(x) > 1e-6 else np.array([0.0, -1.0, 0.0]))
    y = np.cross(z, x)
    if portrait:
        x, y = y, -x
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def grasp_orientation(approach: np.ndarray, toward_robot: np.ndarray) -> np.ndarray:
    """Gripper orientation with +z along ``approach`` and the wrist camera (on -x) above the fingers."""
    z = unit(approach)
    up = np.array([0.0, 0.0, 1.0])
    ref = up if abs(z @ up) < 0.9 else unit(toward_robot)
    x = -(ref - (ref @ z) * z)
    x = unit(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


class _Runner:
    """The control loop: state, recording and motion primitives."""

    def __init__(self, scene: Scene, cfg: InteractionConfig) -> None:
        self.s, self.cfg = scene, cfg
        self.m, self.d = scene.model, scene.data
        self.ik = IKSolver(self.m, scene.arm)
        self.n_sub = max(1, int(round(1.0 / cfg.control_hz / self.m.opt.timestep)))
        self.q_cmd = self.d.qpos[scene.arm.qpos].copy()
        self.base_cmd = self.d.qpos[scene.arm.base_qpos].copy()
        self.ik.base_q = self.base_cmd.copy()
        self.grip_cmd = 0.0
        self.active_eq: int | None = None
        self.log: dict[str, list] = {k: [] for k in ("t", "pos", "quat", "gripper", "force")}
        self.snapshots: list[tuple[float, np.ndarray]] = []
        self.looks: list[tuple[float, int, RGBDFrame, dict[int, float]]] = []  # (time, attempts before, frame, states)
        self.attempts_started = 0

    # --- state ----------------------------------------------------------------------------
    def tcp_pose(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.d.site_xmat[self.s.arm.tcp_site].reshape(3, 3)
        T[:3, 3] = self.d.site_xpos[self.s.arm.tcp_site]
        return T

    def grasp_force(self) -> float:
        if self.active_eq is None:
            return 0.0
        d = self.d
        rows = (d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id[: d.nefc] == self.active_eq)
        return float(np.linalg.norm(d.efc_force[: d.nefc][rows]))

    def tick(self) -> None:
        arm = self.s.arm
        self.d.ctrl[arm.actuators] = self.q_cmd
        self.d.ctrl[arm.base_actuators] = self.base_cmd
        self.d.ctrl[arm.gripper_actuator] = self.grip_cmd
        for _ in range(self.n_sub):
            mujoco.mj_step(self.m, self.d)
        T = self.tcp_pose()
        self.log["t"].append(self.d.time)
        self.log["pos"].append(T[:3, 3])
        self.log["quat"].append(Rotation.from_matrix(T[:3, :3]).as_quat(scalar_first=True))
        self.log["gripper"].append(self.d.qpos[arm.gripper_qpos] / GRIPPER_CLOSED)
        self.log["force"].append(self.grasp_force())
        self.snapshots.append((self.d.time, self.d.qpos.copy()))

    # --- motions --------------------------------------------------------------------------
    def try_solve(self, T: np.ndarray, tol: float = 0.01, camera: bool = False) -> tuple[np.ndarray | None, float, float]:
        """Arm joints reaching ``T`` from where the base stands, or None; and the best errors.

        The fixed arm takes the first seed that reaches; the mobile one, which goes on to pull
        from there, the solution farthest from its joint limits."""
        best_err, best = np.inf, (np.inf, np.inf)
        found = []
        for seed in (self.q_cmd, *IK_SEEDS):
            q, ep, er = self.ik.solve(T, seed, camera=camera)
            if ep + 0.05 * er < best_err:
                best_err, best = ep + 0.05 * er, (ep, er)
            if ep < tol and er < np.radians(5):
                if not self.s.arm.mobile:
                    return q, ep, er
                found.append((self._limit_margin(q), q, ep, er))
        if found:
            _, q, ep, er = max(found, key=lambda f: f[0])
            return q, ep, er
        return None, *best

    def _limit_margin(self, q: np.ndarray) -> float:
        """The smallest distance of a limited arm joint from its limits (rad)."""
        lo, hi = self.s.arm.limits[:, 0], self.s.arm.limits[:, 1]
        limited = (hi - lo) < 2 * np.pi - 1e-6
        return float(np.min(np.minimum(q - lo, hi - q)[limited])) if limited.any() else np.inf

    def solve(self, T: np.ndarray, what: str, tol: float = 0.01, camera: bool = False) -> np.ndarray:
        q, ep, er = self.try_solve(T, tol, camera)
        if q is not None:
            return q
        radius = np.linalg.norm(T[:3, 3] - shoulder_position(self.ik.base_q))
        raise UnreachableError(
            f"the xArm6 cannot reach the {what} at {np.round(T[:3, 3], 3).tolist()} m "
            f"({radius:.2f} m from its shoulder; it reaches about 0.70 m): best IK leaves "
            f"{ep * 1000:.0f} mm and {np.degrees(er):.0f} deg of error"
        )

    def drive_base(self, goal: np.ndarray, footprint: placement.Footprint) -> None:
        """Drive the mobile base to ``goal`` (x, y, yaw, lift) around the object, the arm holding
        its joints; then the IK plans from where the base's odometry says it stands."""
        for waypoint in placement.drive_waypoints(self.base_cmd, goal, footprint):
            start = self.base_cmd.copy()
            delta = np.asarray(waypoint, float) - start
            delta[2] = (delta[2] + np.pi) % (2 * np.pi) - np.pi
            duration = max(np.linalg.norm(delta[:2]) / BASE_SPEED, abs(delta[2]) / BASE_TURN,
                           abs(delta[3]) / LIFT_SPEED, 0.3)
            n = max(1, int(duration * self.cfg.control_hz))
            for i in range(1, n + 1):
                tau = i / n
                self.base_cmd = start + _smoothstep(tau) * delta
                self.tick()
        self.hold(0.4)
        self.ik.base_q = self.d.qpos[self.s.arm.base_qpos].copy()

    def move_joints(self, q_goal: np.ndarray, duration: float) -> None:
        q_start = self.q_cmd.copy()
        n = max(1, int(duration * self.cfg.control_hz))
        for i in range(1, n + 1):
            tau = i / n
            s = _smoothstep(tau)
            self.q_cmd = q_start + s * (q_goal - q_start)
            self.tick()

    def move_cartesian(self, T_goal: np.ndarray, duration: float, what: str) -> None:
        T_start = self.ik.frame_pose(self.q_cmd)
        slerp = Slerp([0, 1], Rotation.from_matrix([T_start[:3, :3], T_goal[:3, :3]]))
        n = max(1, int(duration * self.cfg.control_hz))
        self.solve(T_goal, what)  # fail early with a clear message
        for i in range(1, n + 1):
            tau = i / n
            s = _smoothstep(tau)
            T = np.eye(4)
            T[:3, :3] = slerp(s).as_matrix()
            T[:3, 3] = T_start[:3, 3] + s * (T_goal[:3, 3] - T_start[:3, 3])
            q, _, _ = self.ik.solve(T, self.q_cmd, iters=30)
            self.q_cmd = q
            self.tick()

    def hold(self, duration: float) -> None:
        for _ in range(max(1, int(duration * self.cfg.control_hz))):
            self.tick()

    def set_gripper(self, closed: bool, duration: float = 0.4) -> None:
        self.grip_cmd = GRIPPER_CLOSED if closed else 0.0
        self.hold(duration)


def _smoothstep(tau: float) -> float:
    """The quintic ease 0 -> 1 over ``tau`` in [0, 1], zero speed and acceleration at both ends."""
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _surface_index(scene: Scene) -> dict[int, tuple[int, trimesh.Trimesh]]:
    """Per part: its root body and its surface mesh in that body's frame."""
    index = {}
    for part, mesh in scene.part_meshes().items():
        body = scene.part_body[part]
        R = scene.data.xmat[body].reshape(3, 3)
        index[part] = (body, trimesh.Trimesh((np.asarray(mesh.vertices) - scene.data.xpos[body]) @ R, mesh.faces,
                                             process=False))
    return index


def _touching(scene: Scene, index, p_world: np.ndarray) -> tuple[int | None, float]:
    """The part whose surface is nearest ``p_world``, and how far it is (m): exact closest points
    (surface samples were 2-5 cm apart on a full-size cabinet's panels and walls)."""
    best, best_d = None, np.inf
    for part, (body, mesh) in index.items():
        if len(mesh.faces) == 0:
            continue
        R = scene.data.xmat[body].reshape(3, 3)
        _, dist, _ = mesh.nearest.on_surface([(p_world - scene.data.xpos[body]) @ R])
        if dist[0] < best_d:
            best, best_d = part, float(dist[0])
    return best, best_d


def observation_camera(scene: Scene, ik_check) -> tuple[np.ndarray, np.ndarray]:
    """A wrist-camera pose that sees the whole object, and the arm joints that reach it.

    Tries a few elevations and distances around the object and keeps the first reachable one.
    """
    meshes = scene.part_meshes()
    pts = np.vstack([m.vertices for m in meshes.values()])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    toward = -center.copy()
    toward[2] = 0.0
    toward = unit(toward)
    tried = []
    for elev in (35.0, 45.0, 25.0, 55.0):
        e = np.radians(elev)
        direction = np.cos(e) * toward + np.sin(e) * np.array([0.0, 0.0, 1.0])
        dist = fit_distance(scene.K, corners, center, direction, margin=0.9)
        for scale in (1.0, 1.1, 1.25):
            eye = center + dist * scale * direction
            T_cam = look_at_camera(eye, center)
            ok, q = ik_check(T_cam)
            if ok:
                return T_cam, q
            tried.append(np.round(eye, 2).tolist())
    dist = fit_distance(scene.K, corners, center, toward, margin=0.9)
    raise UnreachableError(
        f"no observation pose reachable for {scene.object_name} ({' x '.join(f'{v:.2f}' for v in hi - lo)} m, "
        f"diagonal {np.linalg.norm(hi - lo):.2f} m): the wrist camera of the floor-mounted arm must stand "
        f"about {dist:.2f} m from the object centre {np.round(center, 2).tolist()} to see it whole; "
        f"tried eye positions {tried[:4]}..."
    )


def fit_distance(K, corners: np.ndarray, center: np.ndarray, direction: np.ndarray, margin: float,
                 portrait: bool = False) -> float:
    """Smallest distance along ``direction`` from which every corner projects inside ``margin``
    of the image (bisection; the visible fraction only grows with distance)."""

    def fits(dist: float) -> bool:
        T = look_at_camera(center + dist * direction, center, portrait)
        cam = (corners - T[:3, 3]) @ T[:3, :3]
        if np.any(cam[:, 2] <= 0.05):
            return False
        u = np.abs(cam[:, 0] / cam[:, 2] * K.fx)
        v = np.abs(cam[:, 1] / cam[:, 2] * K.fy)
        return bool(np.all(u <= margin * K.width / 2) and np.all(v <= margin * K.height / 2))

    lo, hi = 0.05, 5.0
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return hi


@dataclass(frozen=True)
class Recording:
    """What the wrist camera records: views along the interaction, the depth model (None:
    exact) and the error of the camera poses the robot reports (None: exact)."""

    views: int = 8
    noise: Sensor | None = DepthNoiseConfig()
    pose: PoseError | None = None

    def __post_init__(self) -> None:
        if self.views < 0:
            raise InvalidInputError(f"views: expected >= 0, got {self.views}")


def run_interaction(scene: Scene, grasp_fn, cfg: InteractionConfig, rng: np.random.Generator,
                    recording: Recording = Recording()) -> tuple[InteractionResult, GraspProposal]:
    """Run the whole interaction.

    Args:
        scene: the compiled world (object and arm).
        grasp_fn: ``(scene, pre_frame, rigid=()) -> GraspProposal``, called once the pre frame is
            taken and again for each later attempt; ``rigid`` holds the grasp points the robot found
            rigid so far (held, and it followed neither way), whose faces it should not propose again.
        cfg: interaction settings.
        rng: the only source of randomness (noise, target fraction).
        recording: views to record along the interaction, and the depth noise (None: exact).

    Returns:
        The recorded frames, trajectory and outcome, and the grasp that was executed.
    """
    run = _Runner(scene, cfg)
    renderer = FrameRenderer(scene)
    try:
        return _interact(run, renderer, scene, grasp_fn, cfg, rng, recording)
    finally:
        renderer.close()


def _interact(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, cfg, rng, rec: Recording):
    """The phases in order: observe (pre frame and grasp proposal), attempts (each: place the
    base, grasp, pull, and the other way when it did not follow, release), back to the observation
    pose, look around, wait until still, post frame, views.

    The order of the simulation steps and of the draws from ``rng`` is part of the result.
    """
    ik_check = partial(_camera_ik, run)
    placements: list[dict] = []
    view = _first_view(run, renderer, scene, grasp_fn, ik_check, rng, rec, placements, cfg.survey)
    attempts, tried = _attempts(run, renderer, scene, grasp_fn, ik_check, cfg, rng, rec, view, placements)
    d = scene.data
    if scene.arm.mobile:
        run.drive_base(view.base, view.footprint)
    _look_around(run, view.T_cam, view.q, ik_check)
    if scene.arm.mobile:
        placements.append(_placement_record("post", run.ik.base_q, waited_still_s=_wait_until_still(run, renderer)))
    t_end = d.time
    states_after = {p: scene.joint_state(p) for p in scene.part_joint}
    post = renderer.render(t_end - view.t_start, rng, rec.noise, rec.pose)
    # The views restore earlier states, then leave the simulation at the final state.
    views, view_states = _render_views(run, renderer, rec, rng, view.t_start, t_end)
    part = tried.touched if tried.touched else None  # the static base is no part that moves
    reason = _outcome(scene, part, tried.reason + ("; it held the static base" if tried.touched == 0 else ""),
                      view.states_before, states_after, len(attempts))
    traj = _trajectory(run.log, view.t_start)
    looks, look_states = _looks_before(run, view)
    result = InteractionResult(view.pre, post, views, traj, part, tried.moved, reason, view.states_before,
                               states_after, view.qpos_pre, attempts, placements, view_states, looks, look_states)
    return result, tried.grasp


SAME_LOOK_M, SAME_LOOK_DEG = 0.05, 5.0  # a look this close to the pre camera or an earlier look adds nothing


def _looks_before(run: _Runner, view: _View) -> tuple[list[RGBDFrame], list[dict[int, float]]]:
    """The frames the robot took looking round before the pre frame with no attempt in between (so
    of the untouched object), their times made relative to the pre frame (negative), one per
    camera pose (``SAME_LOOK_M``, ``SAME_LOOK_DEG``: the pre camera's own left out), with the
    joint states then."""
    kept: list[RGBDFrame] = []
    states: list[dict[int, float]] = []
    poses = [view.pre.T_world_cam]
    for time, before, frame, at in run.looks:
        if before != view.attempts_before or time >= view.t_start - 1e-9:
            continue
        T = frame.T_world_cam
        if any(np.linalg.norm(T[:3, 3] - P[:3, 3]) < SAME_LOOK_M
               and np.degrees(np.arccos(np.clip(T[:3, 2] @ P[:3, 2], -1.0, 1.0))) < SAME_LOOK_DEG for P in poses):
            continue
        poses.append(T)
        kept.append(replace(frame, t=time - view.t_start))
        states.append(at)
    return kept, states


@dataclass
class _View:
    """The view the recording starts from: where the robot stood and looked, its pre frame and the
    state then (the attempts start from it)."""

    T_cam: np.ndarray
    q: np.ndarray
    pre: RGBDFrame
    grasp: GraspProposal
    base: np.ndarray
    footprint: placement.Footprint | None
    box: _ObjectBox | None
    states_before: dict[int, float]
    qpos_pre: np.ndarray
    t_start: float
    attempts_before: int = 0  # attempts the robot had started when it took the pre frame
    sides: list[tuple] = field(default_factory=list)  # (score, azimuth, unit side) of the sides to look from later
    unlikely: list[tuple] = field(default_factory=list)  # (likeliest point's probability, unit side) of the sides
    # looked from after a failed grasp that showed nothing likely movable


def _first_view(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, rng, rec: Recording,
                placements: list[dict], survey: bool) -> _View:
    footprint = box = None
    sides: list[tuple] = []
    if scene.arm.mobile:
        vertices = np.vstack([m.vertices for m in scene.part_meshes().values()])
        footprint, box = placement.Footprint(vertices), _object_box(scene, vertices)
        T_cam, q, pre, grasp = _observe_mobile(run, renderer, scene, grasp_fn, ik_check, rng, rec, footprint, box,
                                               placements, sides, survey)
    else:
        T_cam, q = _go_to_observation(run, scene, ik_check)
        pre = renderer.render(0.0, rng, rec.noise, rec.pose)
        grasp = grasp_fn(scene, pre)
    return _View(T_cam, q, pre, grasp, run.base_cmd.copy(), footprint, box, _states(scene), scene.data.qpos.copy(),
                 scene.data.time, run.attempts_started, sides)


def _states(scene: Scene) -> dict[int, float]:
    return {p: scene.joint_state(p) for p in scene.part_joint}


def _attempts(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, cfg, rng, rec: Recording,
              view: _View, placements: list[dict]) -> tuple[list[dict], _Tried]:
    """Up to ``max_attempts`` grasps, until one moves the part. After a grasp the robot found
    rigid (held, and it followed neither way), the face it was on is ruled out; the next candidate
    is the best one left in the view, or, on a mobile robot, a view from another side that showed
    a surer proposal, or any side when none is left here; when no side offers a likely one, the
    likeliest candidate left in the view, however unlikely. ``view`` is updated in place when the
    robot looks again (the recording starts at that pre frame)."""
    attempts: list[dict] = []
    rigid: list[np.ndarray] = []
    grasp, action, tried = view.grasp, "proposed", None
    for k in range(cfg.max_attempts):
        if k > 0:
            grasp, action = _next_grasp(run, renderer, scene, grasp_fn, ik_check, rng, rec, view, placements,
                                        tuple(rigid), attempts)
            if grasp is None:
                break
        run.attempts_started += 1
        try:
            if scene.arm.mobile:
                _place_for_grasp(run, grasp, cfg, view.footprint)
                placements.append(_placement_record("attempt", run.ik.base_q, attempt=k + 1))
            tried = _attempt(run, scene, grasp, cfg, rng, view.states_before)
        except UnreachableError as exc:
            tried = _Tried(grasp, None, f"{UNREACHED}: {exc}", 0.0, 0, 0, cfg.min_held_motion_m)
        if tried.touched is not None and not tried.moved:
            tried = replace(tried, seen_share=_seen_motion(run, renderer, scene, view, cfg, rec))
        attempts.append(_attempt_record(k, action, grasp, tried, run, view.t_start))
        if tried.moved:
            break
        if tried.rigid:
            rigid.append(np.asarray(grasp.point, float).copy())
    return attempts, tried


def _next_grasp(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, rng, rec: Recording,
                view: _View, placements: list[dict], rigid: tuple[np.ndarray, ...], attempts: list[dict]):
    """(the next grasp, the action's name), or (None, why) when no view offers one.

    The best candidate left in this view, unless another side offers a surer one: a side looked
    from before whose proposal scored higher, or, when what is left here is less sure than
    ``CONFIDENT_SCORE`` (the grasps so far found the likeliest place static), the sides not looked
    from yet, until one offers a sure candidate; with none, the surest of all (here included), looked
    from again. Looking costs no attempt."""
    try:
        grasp = grasp_fn(scene, view.pre, rigid=rigid)
    except NotVisibleError as exc:
        grasp, here = None, str(exc)
    else:
        here = ""
    seen = _surer_side(run, renderer, scene, grasp_fn, ik_check, rng, rec, view, placements, rigid, grasp) \
        if scene.arm.mobile else None
    moved, action = seen is not None, "next candidate, seen from another side"
    if seen == []:  # it looked elsewhere, and no side offered a grasp
        seen = None
    if isinstance(seen, list):  # the robot stands elsewhere now: look from the surest side again
        seen = _look_again(run, renderer, scene, grasp_fn, ik_check, rng, rec, view, placements, rigid, seen)
        if isinstance(seen, str):  # none offers a grasp when looked from again, this view's side included
            here, seen, grasp = f"{here}; looked from again, no side offers one: {seen}".lstrip("; "), None, None
        action = "next candidate, the surest view looked from again"
    if seen is not None:
        seen = _facing(run, renderer, scene, grasp_fn, ik_check, rng, rec, view, placements, rigid, seen)
    if seen is not None:
        for record in attempts:
            record["earlier_view"] = True
        _take_view(run, scene, view, seen)
        return seen[3], action
    if moved:  # the recording restarted at its last look: act from a fresh frame of this view's side
        return _less_likely_here(run, renderer, scene, grasp_fn, ik_check, rng, rec, view, placements, rigid,
                                 attempts, here)
    if grasp is None and rigid:
        return _less_likely_grasp(scene, grasp_fn, view, rigid, attempts, here)
    if grasp is None:
        attempts[-1]["then"] = f"no candidate left: {here}"
    return grasp, "next candidate"


def _less_likely_here(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, rng, rec: Recording,
                      view: _View, placements: list[dict], rigid: tuple[np.ndarray, ...], attempts: list[dict],
                      here: str):
    """``_less_likely_grasp`` after looking from the other sides: this view's side looked from
    again, and the likeliest candidate there, however unlikely; when none is left there (every
    one on a face found rigid), the same on the sides that showed nothing likely after a failed
    grasp, the likeliest first (a door on the far side of a box whose top two grasps found rigid)."""
    others = sorted(view.unlikely, key=lambda u: -u[0])
    seen = _look_again(run, renderer, scene, partial(grasp_fn, min_movable=0.0), ik_check, rng, rec, view,
                       placements, rigid, [(-1.0, _side_of(view.T_cam, view.box)), *others])
    if isinstance(seen, str):
        attempts[-1]["then"] = f"no candidate left: {here}; none less likely either: {seen}"
        return None, "none left"
    _take_view(run, scene, view, seen)
    return seen[3], "next candidate, less likely (none likely left)"


def _surer_side(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, rng, rec: Recording,
                view: _View, placements: list[dict], rigid: tuple[np.ndarray, ...], grasp: GraspProposal | None):
    """Look from the sides of ``view.sides`` (best first) that may offer a grasp surer than
    ``grasp`` (any, when there is none). Returns the first fresh look whose grasp is surer and sure
    enough ((camera pose, arm joints, pre frame, grasp)); else, when the robot looked elsewhere,
    the sides to look from again, surest first ((score, unit side); this view's own among them;
    empty when no side offered a grasp); else None (it did not move). Sides looked from go back
    into ``view.sides`` with their new score."""
    here = grasp.score if grasp is not None else -np.inf
    explore = here < CONFIDENT_SCORE
    back, moved = [(here, _side_of(view.T_cam, view.box))] if grasp is not None else [], False
    for score, azimuth, side in list(view.sides):
        if (score < 0 and not explore) or 0 <= score <= here:
            continue
        view.sides.remove((score, azimuth, side))
        seen = _look_from(run, renderer, scene, view.box, np.asarray(side), view.footprint, ik_check,
                          partial(grasp_fn, rigid=rigid), rng, rec)
        moved = True
        why = ("no candidate left in view" if grasp is None else "after a failed grasp, the side whose proposal was "
               "surer" if score >= 0 else f"after a failed grasp, what is left in view is unsure ({here:.2f})")
        if isinstance(seen, _Unlikely):
            view.unlikely.append((seen.best, np.asarray(side)))
        if isinstance(seen, str):
            placements.append(_placement_record("observe", run.ik.base_q, azimuth_deg=azimuth, why=why, left=seen))
            continue
        placements.append(_placement_record("observe", run.ik.base_q, azimuth_deg=azimuth, why=why,
                                            score=seen[3].score, eye=np.round(seen[0][:3, 3], 4).tolist()))
        if seen[3].score > here and (not explore or seen[3].score >= CONFIDENT_SCORE):
            view.sides.sort(key=lambda s: -s[0])
            return seen
        view.sides.append((seen[3].score, azimuth, side))
        back.append((seen[3].score, np.asarray(side)))
    view.sides.sort(key=lambda s: -s[0])
    return sorted(back, key=lambda b: -b[0]) if moved else None


def _look_again(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, rng, rec: Recording,
                view: _View, placements: list[dict], rigid: tuple[np.ndarray, ...], back: list[tuple]):
    """The pre frame taken again from the surest of ``back`` ((score, unit side), surest first)
    that still offers a grasp after looking elsewhere (a fresh frame samples the cloud anew):
    (camera pose, arm joints, pre frame, grasp), or why none did."""
    left = []
    for score, side in back:
        seen = _look_from(run, renderer, scene, view.box, side, view.footprint, ik_check,
                          partial(grasp_fn, rigid=rigid), rng, rec)
        why = f"back to the surest view after looking from the others ({score:.2f} before)"
        if isinstance(seen, str):
            placements.append(_placement_record("observe", run.ik.base_q, why=why, left=seen))
            left.append(seen)
            continue
        placements.append(_placement_record("observe", run.ik.base_q, why=why, score=seen[3].score,
                                            eye=np.round(seen[0][:3, 3], 4).tolist()))
        for entry in [s for s in view.sides if np.allclose(s[2], side)]:
            view.sides.remove(entry)
        return seen
    return "; ".join(left)


def _facing(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, rng, rec: Recording, view: _View,
            placements: list[dict], rigid: tuple[np.ndarray, ...], seen):
    """``seen``, or the view facing its grasp when that is more than ``FACE_GRASP_DEG`` off (a part
    seen at a grazing angle gives the model a few dozen points); None when neither offers a grasp."""
    side = _side_of(seen[0], view.box)
    look = partial(_look_from, run, renderer, scene, view.box, footprint=view.footprint, ik_check=ik_check,
                   grasp_fn=partial(grasp_fn, rigid=rigid), rng=rng, rec=rec)
    return _face_the_grasp(seen, side, look, run, placements, [], float(np.degrees(np.arctan2(side[1], side[0]))))


def _side_of(T_cam: np.ndarray, box: _ObjectBox) -> np.ndarray:
    """The horizontal unit direction from the object's centre to the camera: the side it looks from."""
    eye = T_cam[:3, 3] - box.center
    return unit(np.array([eye[0], eye[1], 0.0]))


def _take_view(run: _Runner, scene: Scene, view: _View, seen) -> None:
    """The recording starts at ``seen``'s pre frame from now on."""
    view.T_cam, view.q, view.pre, view.grasp = seen
    view.base, view.states_before = run.base_cmd.copy(), _states(scene)
    view.qpos_pre, view.t_start = scene.data.qpos.copy(), scene.data.time
    view.attempts_before = run.attempts_started


def _less_likely_grasp(scene: Scene, grasp_fn, view: _View, rigid: tuple[np.ndarray, ...], attempts: list[dict],
                       here: str):
    """When every likely candidate lay on a face found rigid and no other side offers one: the
    likeliest candidate left in the view, whatever its movable-part probability (the grasps so far
    have shown the likely part static, so the prior was wrong there)."""
    try:
        return grasp_fn(scene, view.pre, rigid=rigid, min_movable=0.0), "next candidate, less likely (none likely left)"
    except NotVisibleError as exc:
        attempts[-1]["then"] = f"no candidate left: {here}; none less likely either: {exc}"
        return None, "none left"


UNREACHED = "the arm could not reach the grasp"
STALLED = "the held point stopped moving"


def _placement_record(phase: str, base_q: np.ndarray, **extra) -> dict:
    """One base pose as capture.json records it (world frame: x, y in m, yaw in rad, lift in m)."""
    x, y, yaw, lift = (float(v) for v in base_q)
    return {"phase": phase, "base": {"x": x, "y": y, "yaw": yaw, "lift": lift}, **extra}


def _observe_mobile(run: _Runner, renderer: FrameRenderer, scene: Scene, grasp_fn, ik_check, rng, rec: Recording,
                    footprint: placement.Footprint, box: _ObjectBox, placements: list[dict], sides: list,
                    survey: bool):
    """Drive to viewpoints around the object, nearest side first: with ``survey``, to every side
    (unless one offers a certain proposal, ``CERTAIN_SCORE``), and take the surest view again;
    without, until the grasp proposer finds a movable part to act on in the view with a score of
    at least ``CONFIDENT_SCORE``, surer than every side before and not a lift off a top
    (``lifts_a_top``; a less sure one, or a top, is kept while the other sides are tried, and the
    surest view is taken again at the end, the next surest when that one no longer offers a
    grasp). Then, when the proposed grasp faces away from that view by more than
    ``FACE_GRASP_DEG``, look again from the side it faces. The recording starts at the last
    view's pre frame, which the grasp is proposed from.

    ``sides`` receives the other sides to look from later, (score, azimuth, unit side), best
    first: those whose proposal was less sure (its score), then those not looked from (score -1).

    Returns:
        (camera pose, arm joints, pre frame, grasp proposal).
    """
    run.q_cmd = HOME_Q.copy()  # the robot starts in its home posture, before any recording
    scene.data.qpos[scene.arm.qpos] = HOME_Q
    mujoco.mj_forward(scene.model, scene.data)
    start_xy = run.base_cmd[:2].copy()
    look = partial(_look_from, run, renderer, scene, box, footprint=footprint, ik_check=ik_check, grasp_fn=grasp_fn,
                   rng=rng, rec=rec)
    left, unsure, unlikely = [], [], []
    enough = CERTAIN_SCORE if survey else CONFIDENT_SCORE
    for n, azimuth in enumerate(placement.VIEW_AZIMUTHS_DEG):
        side = placement.side_toward(box.center, start_xy, azimuth)
        sides[:] = _other_sides(unsure, placement.VIEW_AZIMUTHS_DEG[n + 1:], box, start_xy)
        seen = look(side)
        if isinstance(seen, _Unlikely):
            unlikely.append((seen.best, azimuth))
        if isinstance(seen, str):
            left.append(f"side {azimuth:+.0f} deg: {seen}")
            placements.append(_placement_record("observe", run.ik.base_q, azimuth_deg=azimuth, left=seen))
            continue
        placements.append(_placement_record("observe", run.ik.base_q, azimuth_deg=azimuth, score=seen[3].score,
                                            eye=np.round(seen[0][:3, 3], 4).tolist()))
        if seen[3].score < enough or lifts_a_top(seen[3]) or any(seen[3].score <= s for s, _ in unsure):
            unsure.append((seen[3].score, azimuth))
            continue
        final = _face_the_grasp(seen, side, look, run, placements, left, azimuth)
        if final is not None:
            return final
    final = _back_to_unsure(look, run, placements, left, unsure, box, start_xy, sides)
    if final is not None:
        return final
    if unlikely:  # no side shows a likely movable part: act on the likeliest one there is
        best, azimuth = max(unlikely)
        seen = look(placement.side_toward(box.center, start_xy, azimuth), grasp_fn=partial(grasp_fn, min_movable=0.0))
        if not isinstance(seen, str):
            placements.append(_placement_record("observe", run.ik.base_q, azimuth_deg=azimuth, score=seen[3].score,
                                                why=f"no side shows a likely movable part; the likeliest point of all "
                                                    f"sides is here ({best:.2f})",
                                                eye=np.round(seen[0][:3, 3], 4).tolist()))
            return seen
        left.append(f"side {azimuth:+.0f} deg, the likeliest: {seen}")
    _no_observation(scene, box, left)


def lifts_a_top(grasp: GraspProposal) -> bool:
    """Whether ``grasp`` lifts off a face turned up (approach within ``TOP_DEG`` of straight down,
    the lift primitive) and is less than certain. Every object has a top, and it is seen from every
    side; the learned prior rates a closed one 0.6-0.7 likely to lift, like a box's lid, whatever
    the object: on the external split's last run, 12 of the 13 attempts that lifted an object's top
    held a rigid one (the fronts faced away, and scored 0.64-0.82 from their own side), where the
    seen split's 5 box lids all lifted. A front and its handle are seen from their own side only.
    So the robot acts on such a proposal only when no other side offers a surer one."""
    approach = unit(np.asarray(grasp.approach, float))
    return (grasp.score < CERTAIN_SCORE and approach[2] < -np.cos(np.radians(TOP_DEG))
            and motion_primitive(grasp.pull, grasp.approach) == "lift")


def _back_to_unsure(look, run: _Runner, placements: list[dict], left: list[str], unsure: list[tuple[float, float]],
                    box: _ObjectBox, start_xy: np.ndarray, sides: list):
    """No side offered a sure proposal, or the robot looked from every side: look again from the
    side whose proposal was surest and act from there (facing its grasp); when that fresh frame
    no longer offers one, the next surest side, and so on. The view to act from, or None (why
    each side failed is in ``left``)."""
    for rank, (_, azimuth) in enumerate(sorted(unsure, reverse=True)):
        sides[:] = _other_sides([u for u in unsure if u[1] != azimuth], (), box, start_xy)
        side = placement.side_toward(box.center, start_xy, azimuth)
        why = "the surest proposal of all sides" if rank == 0 else f"the next surest proposal ({rank + 1} of {len(unsure)})"
        seen = look(side)
        if isinstance(seen, str):
            left.append(f"side {azimuth:+.0f} deg, looked at again: {seen}")
            placements.append(_placement_record("observe", run.ik.base_q, azimuth_deg=azimuth, why=why, left=seen))
            continue
        placements.append(_placement_record("observe", run.ik.base_q, azimuth_deg=azimuth, score=seen[3].score,
                                            why=why, eye=np.round(seen[0][:3, 3], 4).tolist()))
        final = _face_the_grasp(seen, side, look, run, placements, left, azimuth)
        if final is not None:
            return final
    return None


def _other_sides(unsure: list[tuple[float, float]], unseen, box: _ObjectBox, start_xy: np.ndarray) -> list:
    """(score, azimuth, unit side): the sides whose proposal was less sure, then those not looked from."""
    out = [(score, az, tuple(placement.side_toward(box.center, start_xy, az))) for score, az in unsure]
    out += [(-1.0, az, tuple(placement.side_toward(box.center, start_xy, az))) for az in unseen]
    return sorted(out, key=lambda s: -s[0])


def _face_the_grasp(seen, side: np.ndarray, look, run: _Runner, placements: list[dict], left: list[str],
                    azimuth: float):
    """The view to act from: ``seen``, or the one facing its grasp when that is more than
    ``FACE_GRASP_DEG`` off, whatever that view proposes (a lift off a top there was a rigid top
    once and a pot's lid once: docs/benchmarks.md, seventeenth session), or ``seen``'s side looked
    from again when that view proposes nothing; None when neither offers a grasp."""
    facing = -np.array([seen[3].approach[0], seen[3].approach[1], 0.0])
    if np.linalg.norm(facing) <= 0.5 or np.degrees(np.arccos(np.clip(unit(facing) @ side, -1, 1))) <= FACE_GRASP_DEG:
        return seen
    again = look(unit(facing))
    if not isinstance(again, str):
        placements.append(_placement_record("observe", run.ik.base_q, why="facing the proposed grasp",
                                            score=again[3].score, eye=np.round(again[0][:3, 3], 4).tolist()))
        return again
    placements.append(_placement_record("observe", run.ik.base_q, why="facing the proposed grasp", left=again))
    seen = look(side)
    if isinstance(seen, str):  # the first view, taken again, no longer offers the grasp
        left.append(f"side {azimuth:+.0f} deg, again: {seen}")
        return None
    return seen


def _no_observation(scene: Scene, box, left: list[str]) -> None:
    """Raise why no viewpoint served: none reached, or none showed a movable part."""
    size = f"{scene.object_name} ({' x '.join(f'{v:.2f}' for v in box.size)} m)"
    if all(why.endswith(NO_VIEW) for why in left):
        raise UnreachableError(
            f"no observation pose reachable for {size}: from none of {len(left)} sides around it (elevations "
            f"{', '.join(f'{e:.0f}' for e in placement.VIEW_ELEVATIONS_DEG)} deg, landscape and portrait, the lift "
            f"from {placement.LIFT_TRAVEL[0]:.2f} to {placement.LIFT_TRAVEL[1]:.2f} m) does the wrist camera see it "
            f"whole with every face it sees nearer than {placement.MAX_VIEW_RANGE_M} m")
    raise NotVisibleError(f"{size}: no viewpoint around it shows a movable part to act on; tried {len(left)} sides: "
                          + "; ".join(left))


def _look_from(run: _Runner, renderer: FrameRenderer, scene: Scene, box, side: np.ndarray, footprint, ik_check,
               grasp_fn, rng, rec: Recording):
    """Drive to a viewpoint on ``side``, take the pre frame there and ask for a grasp: (camera
    pose, arm joints, pre frame, grasp), or why not (a sentence)."""
    view = _reachable_view(run, scene, box, side, footprint, ik_check)
    if view is None:
        return NO_VIEW
    T_cam, q, base = view
    run.drive_base(base, footprint)
    run.move_joints(q, 1.5)
    run.hold(0.3)
    for key in run.log:  # the recording starts at the pre frame
        run.log[key].clear()
    run.snapshots.clear()
    pre = renderer.render(0.0, rng, rec.noise, rec.pose)
    run.looks.append((scene.data.time, run.attempts_started, pre, _states(scene)))
    try:
        return T_cam, q, pre, grasp_fn(scene, pre)
    except NothingLikelyMovableError as exc:
        return _Unlikely(str(exc), exc.best)
    except NotVisibleError as exc:
        return str(exc)


class _Unlikely(str):
    """Why a view was left: nothing in it likely enough movable; ``best`` the likeliest point's probability."""

    best: float

    def __new__(cls, text: str, best: float) -> _Unlikely:
        out = super().__new__(cls, text)
        out.best = best
        return out


_CORNER_SIGNS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


@dataclass(frozen=True)
class _ObjectBox:
    """The object's bounding box in its own frame (yaw-aligned), in the world: centre, axes
    (columns), half sizes, and the eight corners."""

    center: np.ndarray
    axes: np.ndarray
    half: np.ndarray

    @property
    def corners(self) -> np.ndarray:
        return self.center + (_CORNER_SIGNS * self.half) @ self.axes.T

    @property
    def size(self) -> np.ndarray:
        return 2 * self.half

    def farthest_visible(self, eye: np.ndarray) -> float:
        """Distance from ``eye`` to the farthest corner of the faces it sees (m)."""
        far = 0.0
        for k in range(3):
            for s in (-1.0, 1.0):
                normal = s * self.axes[:, k]
                if normal @ (eye - (self.center + normal * self.half[k])) > 0:
                    face = _CORNER_SIGNS[_CORNER_SIGNS[:, k] == s]
                    corners = self.center + (face * self.half) @ self.axes.T
                    far = max(far, float(np.max(np.linalg.norm(corners - eye, axis=1))))
        return far


def _object_box(scene: Scene, vertices: np.ndarray) -> _ObjectBox:
    """The box of the object's surface ``vertices`` (world frame) in the object's own frame."""
    R = scene.T_world_object[:3, :3]
    pts = (vertices - scene.T_world_object[:3, 3]) @ R
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return _ObjectBox(scene.T_world_object[:3, 3] + R @ ((lo + hi) / 2), R.copy(), (hi - lo) / 2)


def _reachable_view(run: _Runner, scene: Scene, box: _ObjectBox, side: np.ndarray, footprint, ik_check):
    """A camera pose from the horizontal direction ``side`` (from the object's centre) that sees
    the whole object with room around it for a part's motion (``placement.VIEW_MARGINS``) and
    every face it sees within the sensor's range; the base pose it is taken from, and the arm
    joints. None when no candidate is reachable."""
    center, corners = box.center, box.corners
    saved = run.ik.base_q.copy()
    try:
        for margin, elevation in ((m, e) for m in placement.VIEW_MARGINS for e in placement.VIEW_ELEVATIONS_DEG):
            direction = placement.view_direction(side, elevation)
            for portrait in (False, True):
                dist = max(fit_distance(scene.K, corners, center, direction, margin=margin, portrait=portrait),
                           placement.MIN_VIEW_DISTANCE_M)
                for scale in (1.0, 1.1, 1.25):
                    eye = center + dist * scale * direction
                    if box.farthest_visible(eye) > placement.MAX_VIEW_RANGE_M:
                        continue
                    base = placement.base_for_eye(eye, direction)
                    if footprint.clearance(base[:2])[0] < placement.MIN_CLEARANCE_M:
                        continue
                    run.ik.base_q = base
                    T_cam = look_at_camera(eye, center, portrait)
                    ok, q = ik_check(T_cam)
                    if ok:
                        return T_cam, q, base
        return None
    finally:
        run.ik.base_q = saved


def _grasp_poses(run: _Runner, grasp: GraspProposal, cfg: InteractionConfig) -> tuple[np.ndarray, np.ndarray]:
    """The pre-grasp stand-off and the grasp pose of the TCP, wrist camera above the fingers."""
    shoulder = shoulder_position(run.ik.base_q)
    toward_robot = unit(np.array([shoulder[0] - grasp.point[0], shoulder[1] - grasp.point[1], 0.0]))
    T_pre = np.eye(4)
    T_pre[:3, :3] = grasp_orientation(grasp.approach, toward_robot)
    T_pre[:3, 3] = grasp.point - grasp.approach * cfg.pregrasp_distance
    T_grasp = T_pre.copy()
    T_grasp[:3, 3] = grasp.point + grasp.approach * 0.004
    return T_pre, T_grasp


def _place_for_grasp(run: _Runner, grasp: GraspProposal, cfg: InteractionConfig, footprint) -> None:
    """Drive the base to where the arm reaches the pre-grasp and the grasp and then the longest
    stretches of a pull that starts along the proposed direction and may turn (``_pull_fan``);
    where it stands now, when nowhere reaches further."""
    saved = run.ik.base_q.copy()
    candidates = [saved, *placement.grasp_bases(grasp.point, grasp.approach, grasp.pull, saved[:2])]
    chosen, best = None, -1
    try:
        for base in candidates:
            if base is not saved and footprint.clearance(base[:2])[0] < 0.05:
                continue  # the base would stand over the object
            run.ik.base_q = base
            T_pre, T_grasp = _grasp_poses(run, grasp, cfg)
            q_pre = run.try_solve(T_pre)[0]  # as the approach will: pre-grasp first, then straight in
            q_grasp, ep, er = run.ik.solve(T_grasp, q_pre, iters=100) if q_pre is not None else (None, 1.0, 1.0)
            if q_grasp is None or ep > 0.01 or er > np.radians(5):
                continue
            reach = sum(_pull_reach(run, T_grasp, q_grasp, d) for d in _pull_fan(unit(grasp.pull)))
            if reach > best:
                chosen, best = base, reach
            if reach == 5 * len(PULL_REACH_STEPS_M):
                break
    finally:
        run.ik.base_q = saved
    if chosen is None:
        raise UnreachableError(
            f"no base pose lets the xArm6 reach the grasp at {np.round(grasp.point, 3).tolist()} m "
            f"(approach {np.round(grasp.approach, 2).tolist()}): tried {len(candidates)} base poses "
            f"{min(placement.GRASP_STANDOFFS_M):.2f}-{max(placement.GRASP_STANDOFFS_M):.2f} m from it, "
            f"the lift from {placement.LIFT_TRAVEL[0]:.2f} to {placement.LIFT_TRAVEL[1]:.2f} m")
    if chosen is not saved:
        run.drive_base(chosen, footprint)


def _pull_fan(pull: np.ndarray, bend_deg: float = 40.0) -> list[np.ndarray]:
    """The pull direction and four bent ``bend_deg`` away from it (up, down and to either side):
    a pull that turns, as a hinged part's path does, stays within them."""
    up = np.array([0.0, 0.0, 1.0]) if abs(pull[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = unit(up - (up @ pull) * pull)
    e2 = np.cross(pull, e1)
    c, s = np.cos(np.radians(bend_deg)), np.sin(np.radians(bend_deg))
    return [pull, *(c * pull + s * e for e in (e1, -e1, e2, -e2))]


def _pull_reach(run: _Runner, T_grasp: np.ndarray, q: np.ndarray, direction: np.ndarray) -> int:
    """How many of ``PULL_REACH_STEPS_M`` along ``direction`` the TCP reaches from the grasp,
    following the arm's joints from one to the next as a pull does."""
    for k, dist in enumerate(PULL_REACH_STEPS_M):
        T = T_grasp.copy()
        T[:3, 3] += direction * dist
        q, ep, er = run.ik.solve(T, q, iters=60)
        if ep > 0.01 or er > np.radians(5):
            return k
    return len(PULL_REACH_STEPS_M)


def _wait_until_still(run: _Runner, renderer: FrameRenderer, period: float = 0.3, max_s: float = 6.0) -> float:
    """Hold the observation pose until the wrist camera's depth stops changing (a part swinging
    on after release), at most ``max_s``; returns how long it waited (s)."""
    previous, waited = renderer.depth(), 0.0
    while waited < max_s:
        run.hold(period)
        waited += period
        current = renderer.depth()
        valid = (previous > 0) & (current > 0)
        changed = float(np.mean(np.abs(current - previous)[valid] > STILL_DEPTH_M)) if valid.any() else 0.0
        previous = current
        if changed < STILL_SHARE:
            break
    return round(waited, 3)


def _seen_motion(run: _Runner, renderer: FrameRenderer, scene: Scene, view: _View, cfg: InteractionConfig,
                 rec: Recording) -> float:
    """Back at the viewpoint of the pre frame, the share of the wrist camera's pixels whose depth
    changed by more than ``seen_motion_m`` since it (``depth_changed_share``): the robot's own
    evidence of a motion the held point did not show. The camera's noise is drawn from a
    generator of its own, so the run's other draws are the same whether or not it looks."""
    if scene.arm.mobile:
        run.drive_base(view.base, view.footprint)
    run.move_joints(view.q, 1.2)
    run.hold(0.6)
    look_rng = np.random.default_rng(int(run.d.time * 1000))
    now = renderer.render(run.d.time - view.t_start, look_rng, rec.noise, None)
    return depth_changed_share(view.pre.depth, now.depth, cfg.seen_motion_m)


SEEN_NOISE_REF_M = 1.5  # the camera's motion tolerance holds to this depth and grows with its square beyond


def depth_changed_share(before: np.ndarray, after: np.ndarray, tolerance_m: float, window: int = 5) -> float:
    """Share of the pixels with depth in both images whose depth ``after`` lies more than
    ``tolerance_m`` outside the range of ``before`` in the ``window`` x ``window`` pixels around
    it (0: no depth): a camera back at a pose a little off, or an edge's flying pixels, do not
    count as motion. Beyond ``SEEN_NOISE_REF_M`` the tolerance grows with the square of the depth,
    as a depth camera's noise does (the far floor at 3 m flickers by centimetres)."""
    valid_before = before > 0
    lo = ndimage.minimum_filter(np.where(valid_before, before, np.inf), size=window)
    hi = ndimage.maximum_filter(np.where(valid_before, before, -np.inf), size=window)
    both = (after > 0) & np.isfinite(lo)
    if not both.any():
        return 0.0
    tol = tolerance_m * np.maximum(1.0, (np.where(both, hi, 0.0) / SEEN_NOISE_REF_M) ** 2)
    changed = both & ((after < lo - tol) | (after > hi + tol))
    return float(changed.sum() / both.sum())


@contextmanager
def _rigid_grip(run: _Runner, scene: Scene, part: int):
    """The part welded to the hand at the pose the two have now, for as long as the robot holds
    still: the grasp's ball joint lets a door held beside its hinge swing on about the fingers
    (4 rad/s at the end of a pull, 14 mm from the axis), which closed fingers do not."""
    m, d = run.m, run.d
    eq = scene.grip_eq[part]
    b1, b2 = m.eq_obj1id[eq], m.eq_obj2id[eq]
    R1 = d.xmat[b1].reshape(3, 3)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (R1.T @ d.xmat[b2].reshape(3, 3)).ravel())
    m.eq_data[eq] = 0.0  # the weld point: the part body's origin
    m.eq_data[eq, 3:6] = R1.T @ (d.xpos[b2] - d.xpos[b1])  # the part's pose in the hand's frame now
    m.eq_data[eq, 6:10] = quat
    m.eq_data[eq, 10] = 1.0  # torques weigh as forces
    d.eq_active[eq] = 1
    try:
        yield
    finally:
        d.eq_active[eq] = 0


def _hold_until_still(run: _Runner, period: float = 0.1, min_s: float = 0.3, max_s: float = 3.0) -> None:
    """Keep holding after a pull until the held point (the robot's own TCP, from its joints) has
    moved less than ``HELD_STILL_M`` in each of ``HELD_STILL_PERIODS`` periods in a row, at least
    ``min_s`` and at most ``max_s``: a heavy door stopped by a stiff arm springs back, and let go
    while it does, it swings shut; a drawer stopped by the arm's servos rocks it for a while (one
    quiet period can be the turn of a swing)."""
    run.hold(min_s)
    waited, before, quiet = min_s, run.tcp_pose()[:3, 3], 0
    while waited < max_s:
        run.hold(period)
        waited += period
        now = run.tcp_pose()[:3, 3]
        quiet = quiet + 1 if np.linalg.norm(now - before) < HELD_STILL_M else 0
        if quiet >= HELD_STILL_PERIODS:
            return
        before = now


@dataclass
class _Tried:
    """One attempt as the robot saw it."""

    grasp: GraspProposal  # as executed: its direction the last one pulled
    touched: int | None  # the part held (the simulator's; 0 the static base), None: nothing held
    reason: str  # why the last pull stopped
    held_m: float  # how far the held point travelled in the last pull (m)
    directions: int  # directions pulled while holding (1, or 2 when the first did not follow)
    stalls: int  # pulls that ended because the held point stopped moving
    min_held_m: float  # the robot's own threshold of a held point that moved (m)
    seen_share: float | None = None  # share of the wrist camera's pixels seen moved after it (None: not looked)
    min_seen_share: float = 1.0  # the robot's own threshold of that share
    deeper_m: float = 0.0  # how much further than the contact point the gripper reached after closing on nothing

    @property
    def moved(self) -> bool:
        return self.held_m >= self.min_held_m or (self.seen_share or 0.0) >= self.min_seen_share

    @property
    def rigid(self) -> bool:
        """Held, and it stalled both ways: the robot's own evidence that the face is static (or
        locked; the robot cannot tell, and neither is worth another pull)."""
        return self.touched is not None and not self.moved and self.stalls == 2


def _attempt(run: _Runner, scene: Scene, grasp: GraspProposal, cfg: InteractionConfig, rng,
             states_before: dict[int, float]) -> _Tried:
    """Grasp, pull along ``grasp.pull`` and, when the held point does not follow, the other way
    while still holding; let go and back away. The protocol's cap counts from the part's state in
    the pre frame (``states_before``), so a motion the robot did not notice is not added to."""
    _reach_and_close(run, grasp, cfg)
    touched, reason = _engage(run, scene, cfg)
    deeper = 0
    while touched is None and deeper < cfg.reach_deeper_times and cfg.reach_deeper_m > 0 and _reach_deeper(run, grasp, cfg):
        deeper += 1
        touched, reason = _engage(run, scene, cfg)
    held_m, executed, directions, stalls = 0.0, grasp, 0, 0
    if touched is not None:
        for pull in (grasp.pull, -grasp.pull):
            executed, directions = replace(grasp, pull=pull), directions + 1
            first = len(run.log["pos"])
            reason = _pull(run, scene, touched, executed, cfg, rng, states_before.get(touched))
            stalls += reason.startswith(STALLED)
            run.q_cmd = scene.data.qpos[scene.arm.qpos].copy()  # stop where the arm is, the grip rigid
            with _rigid_grip(run, scene, touched):
                _hold_until_still(run)
            path = np.asarray(run.log["pos"][first:])
            held_m = float(np.linalg.norm(path[-1] - path[0])) if len(path) else 0.0
            if held_m >= cfg.min_held_motion_m:
                break
        scene.data.eq_active[scene.grasp_eq[touched]] = 0
        run.active_eq = None
    _open_and_retreat(run, grasp)
    return _Tried(executed, touched, reason, held_m, directions, stalls, cfg.min_held_motion_m,
                  min_seen_share=cfg.seen_motion_share, deeper_m=deeper * cfg.reach_deeper_m)


def _attempt_record(k: int, action: str, proposed: GraspProposal, tried: _Tried, run: _Runner, t_start: float) -> dict:
    """One attempt as capture.json records it (times from the pre frame, s): the grasp as proposed
    (``proposed_*``, ``approach``) and the last direction pulled (``primitive``, ``direction``)."""
    grasp = tried.grasp
    return {"attempt": k + 1, "action": action, "grasp_source": grasp.source.value, "score": float(grasp.score),
            "proposed_primitive": motion_primitive(proposed.pull, proposed.approach),
            "proposed_direction": unit(proposed.pull).tolist(), "approach": unit(proposed.approach).tolist(),
            "primitive": motion_primitive(grasp.pull, grasp.approach),
            "grasp_point": grasp.point.tolist(), "direction": unit(grasp.pull).tolist(), "part": grasp.part,
            "held": tried.touched is not None, "directions_pulled": tried.directions, "rigid": tried.rigid,
            "stopped": tried.reason, "held_point_moved_m": tried.held_m, "t_end_s": float(run.d.time - t_start),
            **({"reached_deeper_m": round(tried.deeper_m, 4)} if tried.deeper_m else {}),
            **({} if tried.seen_share is None else {"seen_moved_share": round(tried.seen_share, 5)})}


def _camera_ik(run: _Runner, T_cam_cv: np.ndarray) -> tuple[bool, np.ndarray | None]:
    """Whether the wrist camera can take the pose ``T_cam_cv`` (OpenCV axes), and the joints that do."""
    T_gl = opengl_to_opencv(T_cam_cv)  # the conversion is its own inverse
    for seed in IK_SEEDS:
        q, ep, er = run.ik.solve(T_gl, seed, camera=True, iters=300)
        if ep < 0.005 and er < np.radians(2):
            return True, q
    return False, None


def _go_to_observation(run: _Runner, scene: Scene, ik_check) -> tuple[np.ndarray, np.ndarray]:
    """Put the arm at the observation pose, let it settle, and start the recording there."""
    m, d, arm = scene.model, scene.data, scene.arm
    T_cam_obs, q_obs = observation_camera(scene, ik_check)
    d.qpos[arm.qpos] = q_obs
    run.q_cmd = q_obs.copy()
    mujoco.mj_forward(m, d)
    run.hold(0.2)
    for key in run.log:  # the recording starts at the pre frame
        run.log[key].clear()
    run.snapshots.clear()
    return T_cam_obs, q_obs


def _reach_and_close(run: _Runner, grasp: GraspProposal, cfg: InteractionConfig) -> None:
    """Move to the pre-grasp stand-off, approach the grasp point in a straight line, close the gripper."""
    T_pre, T_grasp = _grasp_poses(run, grasp, cfg)
    q_pre = run.solve(T_pre, "pre-grasp pose")
    run.solve(T_grasp, "grasp pose")
    run.move_joints(q_pre, 1.5)
    run.move_cartesian(T_grasp, 1.0, "grasp pose")
    run.set_gripper(True, 0.4)


def _reach_deeper(run: _Runner, grasp: GraspProposal, cfg: InteractionConfig) -> bool:
    """Open the gripper, move the fingertips ``cfg.reach_deeper_m`` further along the approach and
    close it again; False (the gripper left open) when the arm cannot reach there."""
    run.set_gripper(False, 0.3)
    T = run.ik.frame_pose(run.q_cmd)
    T[:3, 3] = run.tcp_pose()[:3, 3] + unit(grasp.approach) * cfg.reach_deeper_m
    try:
        run.move_cartesian(T, 0.5, "deeper grasp pose")
    except UnreachableError:
        return False
    run.set_gripper(True, 0.4)
    return True


def _engage(run: _Runner, scene: Scene, cfg: InteractionConfig) -> tuple[int | None, str]:
    """The part the closed gripper holds (0: the static base, which the robot cannot tell from a
    part that will not move; None, and why, if it closed on nothing), tied to the hand by its grasp
    constraint."""
    m, d, arm = scene.model, scene.data, scene.arm
    index = _surface_index(scene)
    tcp = run.tcp_pose()[:3, 3]
    touched, gap = _touching(scene, index, tcp)
    if touched is None or gap > cfg.touch_tolerance:
        return None, f"the gripper closed {gap * 100:.1f} cm from the nearest object surface; nothing was grasped"
    eq = scene.grasp_eq[touched]
    body = scene.part_body[touched]
    # Anchor the ball joint where the fingertips are now, in both bodies' frames.
    ee = arm.ee_body
    m.eq_data[eq, 0:3] = (tcp - d.xpos[ee]) @ d.xmat[ee].reshape(3, 3)
    m.eq_data[eq, 3:6] = (tcp - d.xpos[body]) @ d.xmat[body].reshape(3, 3)
    d.eq_active[eq] = 1
    run.active_eq = eq
    return touched, ""


def _open_and_retreat(run: _Runner, grasp: GraspProposal) -> None:
    """Open the gripper and back away along the approach direction (where the arm can)."""
    run.set_gripper(False, 0.4)
    T_back = run.ik.frame_pose(run.q_cmd)
    T_back[:3, 3] = run.tcp_pose()[:3, 3] - grasp.approach * 0.12
    try:
        run.move_cartesian(T_back, 0.8, "retreat pose")
    except UnreachableError:
        pass  # the joint-space moves below take the arm away anyway


def _look_around(run: _Runner, T_cam_obs: np.ndarray, q_obs: np.ndarray, ik_check) -> None:
    """Look at the object from two more viewpoints (multi-view for reconstruction), then return and settle."""
    center = T_cam_obs[:3, 3] + T_cam_obs[:3, 2] * 0.5
    for yaw in (np.radians(18), -np.radians(18)):
        Rz = Rotation.from_rotvec([0, 0, yaw]).as_matrix()
        eye = center + Rz @ (T_cam_obs[:3, 3] - center)
        ok, q_view = ik_check(look_at_camera(eye, center))
        if ok:
            run.move_joints(q_view, 1.0)
    run.move_joints(q_obs, 1.2)
    run.hold(0.6)


def _outcome(scene: Scene, grasped: int | None, reason: str, states_before: dict[int, float],
             states_after: dict[int, float], n_attempts: int) -> str:
    """Why the last attempt stopped, with how far the part moved (the simulator's report; whether
    it moved is the robot's own judgement, from the held point)."""
    if n_attempts > 1:
        reason = f"attempt {n_attempts}: {reason}"
    if grasped is None:
        return reason
    m = scene.model
    j = scene.part_joint[grasped]
    rng_j = m.jnt_range[j][1] - m.jnt_range[j][0] if m.jnt_limited[j] else 2 * np.pi
    moved_by = states_after[grasped] - states_before[grasped]
    unit_name = "rad" if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE else "m"
    return f"{reason}; the part moved {moved_by:+.4f} {unit_name} ({abs(moved_by) / rng_j:.0%} of its range)"


def _trajectory(log: dict[str, list], t_start: float) -> EETrajectory:
    """The recorded end-effector trajectory, with time from the pre frame."""
    return EETrajectory(
        t=np.asarray(log["t"]) - t_start if log["t"] else np.zeros(0),
        positions=np.asarray(log["pos"]).reshape(-1, 3),
        quaternions=np.asarray(log["quat"]).reshape(-1, 4),
        gripper=np.asarray(log["gripper"], float),
        force=np.asarray(log["force"], float),
    )


def _pull(run: _Runner, scene: Scene, part: int, grasp: GraspProposal, cfg: InteractionConfig, rng,
          q_pre: float | None = None) -> str:
    """Pull compliantly until the part has moved the drawn fraction of its range from ``q_pre``
    (its state in the pre frame; now when None); say why it stopped."""
    m = scene.model
    j = scene.part_joint.get(part)  # None: the static base
    lo, hi = (m.jnt_range[j] if j is not None and m.jnt_limited[j] else (-np.pi, np.pi))
    span = hi - lo
    state = (lambda: scene.joint_state(part)) if j is not None else (lambda: 0.0)
    q0 = state() if q_pre is None else q_pre
    fraction = rng.uniform(*cfg.target_fraction)
    goal = fraction * span
    direction = unit(grasp.pull)
    R_hold = run.ik.frame_pose(run.q_cmd)[:3, :3]
    anchor = run.tcp_pose()[:3, 3]  # where the last direction estimate started
    best_progress, last_gain_t = 0.0, scene.data.time
    t_begin = scene.data.time
    held0, best_held = run.tcp_pose()[:3, 3], 0.0
    lead = 0.0
    while True:
        # The simulator's joint state only stops the pull at the drawn share of the range (the
        # protocol's cap); whether the part still follows is the robot's judgement: the held point.
        progress = abs(state() - q0)
        if progress >= goal and j is not None:
            return f"pulled until the part had moved {fraction:.0%} of its range (protocol cap {PROTOCOL_MAX_FRACTION:.0%})"
        best_progress = max(best_progress, progress)
        held = float(np.linalg.norm(run.tcp_pose()[:3, 3] - held0))
        if held > best_held + 1e-3:
            best_held, last_gain_t = held, scene.data.time
        if scene.data.time - last_gain_t > 1.5:
            return f"{STALLED} after {best_held * 100:.1f} cm"
        if scene.data.time - t_begin > cfg.pull_timeout:
            return f"the pull timed out after {cfg.pull_timeout:.0f} s at {best_progress / span:.0%} of its range"
        tcp = run.tcp_pose()[:3, 3]
        step = tcp - anchor
        if np.linalg.norm(step) > 0.01 and step @ direction > 0:
            # Turn the pull towards where the handle actually went over the last centimetre:
            # the joint's own path. Chords, not velocities, so servo jitter cannot flip it.
            direction = unit(0.5 * direction + 0.5 * unit(step))
            anchor = tcp
        lead = min(cfg.pull_lead, lead + cfg.pull_speed / cfg.control_hz)
        T = np.eye(4)
        T[:3, :3] = R_hold
        T[:3, 3] = tcp + direction * lead
        q, ep, _ = run.ik.solve(T, run.q_cmd, iters=30)
        if ep > 0.02:
            return f"the arm reached the edge of its workspace after {best_progress / span:.0%} of the range"
        run.q_cmd = q
        run.tick()


def _render_views(run: _Runner, renderer: FrameRenderer, cfg: Recording, rng, t_start, t_end
                  ) -> tuple[list[RGBDFrame], list[dict[int, float]]]:
    """Render ``cfg.views`` frames evenly spaced in time over the interaction by restoring the
    recorded states (rendering depends only on positions), then restore the final state; with
    each view, the joint state of every part in it (for the ground truth)."""
    if cfg.views == 0 or not run.snapshots:
        return [], []
    d, m = run.d, run.m
    final_qpos = d.qpos.copy()
    times = np.array([t for t, _ in run.snapshots])
    frames, states = [], []
    for k in range(cfg.views):
        t = t_start + (k + 0.5) / cfg.views * (t_end - t_start)
        i = int(np.clip(np.searchsorted(times, t), 0, len(times) - 1))
        d.qpos[:] = run.snapshots[i][1]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        frames.append(renderer.render(times[i] - t_start, rng, cfg.noise, cfg.pose))
        states.append({part: run.s.joint_state(part) for part in run.s.part_joint})
    d.qpos[:] = final_qpos
    mujoco.mj_forward(m, d)
    return frames, states
