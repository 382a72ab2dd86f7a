"""The xArm6 with its gripper and a wrist RGB-D camera, on a mobile base, and a damped
least-squares IK.

The mobile base is what mobile manipulators have: planar motion (x, y, yaw) and a torso lift
that carries the arm up and down a column, each a position-controlled joint. The base moves only
between phases of an interaction (observe, grasp, observe), never while the gripper holds a
part. Its joints' positions are the base's odometry: every camera pose is in the one fixed world
frame they are measured in. ``fixed`` mounts the arm on the floor at the world origin instead,
the tabletop world of earlier versions.

The arm is UFACTORY's xArm6 as shipped in ``pybullet_data/xarm/xarm6_with_gripper.urdf``
(from UFACTORY's xarm_ros, BSD-3-Clause). It is loaded from the pybullet package at run time and
never copied into this repository.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from siam.sim.urdf_loader import LoadedTree, add_urdf

PREFIX = "robot/"
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 7))
GRIPPER_DRIVE = "drive_joint"
EE_LINK = "xarm_gripper_base_link"
TCP_OFFSET = np.array([0.0, 0.0, 0.172])  # grasp point between the fingertips, gripper base frame
# Wrist camera mounted on the gripper base, behind and above the fingers, looking along the
# approach axis (+z of the gripper). OpenCV axes of the camera in the gripper frame:
# x_cam = +y_ee, y_cam = -x_ee, z_cam = +z_ee.
CAMERA_POS = np.array([-0.085, 0.0, 0.06])
R_EE_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
ARM_KP = np.array([800.0, 800.0, 600.0, 200.0, 200.0, 100.0])
ARM_KV = np.array([80.0, 80.0, 60.0, 20.0, 20.0, 10.0])
HOME_Q = np.array([0.0, -0.6, -0.9, 0.0, 1.5, 0.0])

BASE_JOINTS = ("base_x", "base_y", "base_yaw", "lift")
MOUNT_Z = 0.10  # height of the arm's base link above the floor with the lift down (m)
LIFT_RANGE = (0.0, 1.2)  # torso lift travel (m): the arm's base link from 0.10 to 1.30 m
SHOULDER_Z = 0.267  # the xArm6's shoulder above its base link (m)
BASE_KP = np.array([20000.0, 20000.0, 8000.0, 20000.0])
BASE_KV = np.array([3000.0, 3000.0, 1200.0, 3000.0])
ROBOTS = ("mobile", "fixed")


def xarm_urdf_path() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "xarm" / "xarm6_with_gripper.urdf"


def _xarm_files(fname: str) -> str:
    root = xarm_urdf_path().parent
    return str(root / fname[len("package://"):]) if fname.startswith("package://") else str(root / fname)


def _add_mobile_base(spec: mujoco.MjSpec) -> mujoco.MjsBody:
    """The base (planar x, y, yaw) and the torso lift, with position servos; returns the lift's
    carriage, which the arm is mounted on. The chassis stands behind the arm, so the wrist
    camera looking ahead does not see it."""
    base = spec.worldbody.add_body(name=PREFIX + "mobile_base", gravcomp=1.0)
    base.mass, base.fullinertia, base.explicitinertial = 40.0, [2.0, 2.0, 2.0, 0, 0, 0], True
    for name, axis in (("base_x", [1, 0, 0]), ("base_y", [0, 1, 0])):
        base.add_joint(name=PREFIX + name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, armature=1.0)
    base.add_joint(name=PREFIX + "base_yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], armature=1.0)
    grey = [0.25, 0.27, 0.3, 1.0]
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[-0.36, 0, 0.16], size=[0.26, 0.24, 0.14], rgba=grey,
                  contype=0, conaffinity=0, group=1)
    base.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[-0.12, 0, 0.72], size=[0.03, 0.07, 0.72], rgba=grey,
                  contype=0, conaffinity=0, group=1)
    carriage = base.add_body(name=PREFIX + "torso", pos=[0, 0, MOUNT_Z], gravcomp=1.0)
    carriage.mass, carriage.fullinertia, carriage.explicitinertial = 8.0, [0.2, 0.2, 0.2, 0, 0, 0], True
    carriage.add_joint(name=PREFIX + "lift", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], range=list(LIFT_RANGE),
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE, armature=1.0)
    carriage.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[-0.06, 0, -0.02], size=[0.05, 0.08, 0.02], rgba=grey,
                      contype=0, conaffinity=0, group=1)
    for name, kp, kv in zip(BASE_JOINTS, BASE_KP, BASE_KV):
        act = spec.add_actuator(name=PREFIX + name, target=PREFIX + name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)
    return carriage


def add_xarm(spec: mujoco.MjSpec, fovy_deg: float, robot: str = "mobile") -> LoadedTree:
    """Add the xArm6 (on the mobile base, or ``fixed`` at the world origin) with position servos,
    a TCP site and the wrist camera."""
    if robot not in ROBOTS:
        raise ValueError(f"robot: expected one of {ROBOTS}, got {robot!r}")
    mount = _add_mobile_base(spec) if robot == "mobile" else spec.worldbody
    tree = add_urdf(spec, mount, xarm_urdf_path(), PREFIX, np.eye(4), filename_handler=_xarm_files,
                    joint_damping_min=1.0, gravcomp=True, default_rgba=(0.9, 0.9, 0.9, 1.0))
    ee = spec.body(PREFIX + EE_LINK)
    ee.add_site(name=PREFIX + "tcp", pos=TCP_OFFSET, size=[0.005, 0, 0], group=4)
    # MuJoCo cameras look along their -z with +y up (OpenGL); convert from the OpenCV mount.
    R_ee_camgl = R_EE_CAM @ np.diag([1.0, -1.0, -1.0])
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R_ee_camgl.ravel())
    ee.add_camera(name=PREFIX + "wrist", pos=CAMERA_POS, quat=q, fovy=fovy_deg)
    for name, kp, kv in zip(ARM_JOINTS, ARM_KP, ARM_KV):
        act = spec.add_actuator(name=PREFIX + name, target=PREFIX + name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)
        act.forcerange = [-80, 80]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip = spec.add_actuator(name=PREFIX + GRIPPER_DRIVE, target=PREFIX + GRIPPER_DRIVE, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    grip.set_to_position(kp=20.0, kv=1.0)
    return tree


@dataclass
class ArmIndex:
    """Indices of the arm in a compiled model."""

    qpos: np.ndarray
    dof: np.ndarray
    actuators: np.ndarray
    gripper_actuator: int
    gripper_qpos: int
    tcp_site: int
    camera: int
    ee_body: int
    bodies: set[int]
    limits: np.ndarray  # 6 x 2
    base_qpos: np.ndarray  # x, y, yaw, lift of the mobile base (empty: the arm is fixed)
    base_actuators: np.ndarray

    @property
    def mobile(self) -> bool:
        return len(self.base_qpos) > 0

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ArmIndex:
        jids = [model.joint(PREFIX + n).id for n in ARM_JOINTS]
        arm_base = model.body(PREFIX + "link_base").id
        mobile = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PREFIX + "mobile_base")
        root = mobile if mobile >= 0 else arm_base
        bodies = {b for b in range(model.nbody) if _descends(model, b, root)}
        base_j = [model.joint(PREFIX + n).id for n in BASE_JOINTS] if mobile >= 0 else []
        return cls(
            qpos=np.array([model.jnt_qposadr[j] for j in jids]),
            dof=np.array([model.jnt_dofadr[j] for j in jids]),
            actuators=np.array([model.actuator(PREFIX + n).id for n in ARM_JOINTS]),
            gripper_actuator=model.actuator(PREFIX + GRIPPER_DRIVE).id,
            gripper_qpos=int(model.jnt_qposadr[model.joint(PREFIX + GRIPPER_DRIVE).id]),
            tcp_site=model.site(PREFIX + "tcp").id,
            camera=model.camera(PREFIX + "wrist").id,
            ee_body=model.body(PREFIX + EE_LINK).id,
            bodies=bodies,
            limits=np.array([model.jnt_range[j] for j in jids]),
            base_qpos=np.array([model.jnt_qposadr[j] for j in base_j], dtype=np.int64),
            base_actuators=np.array([model.actuator(PREFIX + n).id for n in BASE_JOINTS] if base_j else [],
                                    dtype=np.int64),
        )


def _descends(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False


class IKSolver:
    """Damped least-squares inverse kinematics on a private ``MjData`` (never the simulation's)."""

    def __init__(self, model: mujoco.MjModel, arm: ArmIndex) -> None:
        self.model, self.arm = model, arm
        self.data = mujoco.MjData(model)
        self.base_q = np.zeros(len(arm.base_qpos))  # where the base stands (its odometry)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def frame_pose(self, q: np.ndarray, site: int | None = None, camera: bool = False) -> np.ndarray:
        """World pose of the TCP site (or the camera, MuJoCo/OpenGL axes) for arm joints ``q``."""
        self.data.qpos[self.arm.qpos] = q
        self.data.qpos[self.arm.base_qpos] = self.base_q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)  # the Jacobians need cdof
        T = np.eye(4)
        if camera:
            mujoco.mj_camlight(self.model, self.data)
            T[:3, :3] = self.data.cam_xmat[self.arm.camera].reshape(3, 3)
            T[:3, 3] = self.data.cam_xpos[self.arm.camera]
        else:
            s = self.arm.tcp_site if site is None else site
            T[:3, :3] = self.data.site_xmat[s].reshape(3, 3)
            T[:3, 3] = self.data.site_xpos[s]
        return T

    def solve(self, T_target: np.ndarray, q0: np.ndarray, camera: bool = False, iters: int = 200,
              tol_pos: float = 1e-4, tol_rot: float = 1e-3, rot_weight: float = 0.3) -> tuple[np.ndarray, float, float]:
        """Joint angles placing the TCP (or the camera) at ``T_target``.

        Returns:
            (q, position error in m, rotation error in rad) of the best iterate.
        """
        q = np.clip(np.array(q0, float), self.arm.limits[:, 0], self.arm.limits[:, 1])
        best = (q.copy(), np.inf, np.inf)
        for _ in range(iters):
            T = self.frame_pose(q, camera=camera)
            e_pos = T_target[:3, 3] - T[:3, 3]
            # Rotation error as the axis-angle of R_target R^T, in the world frame.
            R_err = T_target[:3, :3] @ T[:3, :3].T
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, R_err.ravel())
            e_rot = np.zeros(3)
            mujoco.mju_quat2Vel(e_rot, quat, 1.0)
            err_p, err_r = float(np.linalg.norm(e_pos)), float(np.linalg.norm(e_rot))
            if err_p + 0.1 * err_r < best[1] + 0.1 * best[2]:
                best = (q.copy(), err_p, err_r)
            if err_p < tol_pos and err_r < tol_rot:
                break
            if camera:
                mujoco.mj_jacBody(self.model, self.data, self._jacp, self._jacr, self.arm.ee_body)
                # The camera is rigidly attached to the gripper body: shift the translational Jacobian.
                offset = T[:3, 3] - self.data.xpos[self.arm.ee_body]
                jacp = self._jacp - np.cross(offset, self._jacr.T).T
            else:
                mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.arm.tcp_site)
                jacp = self._jacp
            J = np.vstack([jacp[:, self.arm.dof], rot_weight * self._jacr[:, self.arm.dof]])
            e = np.concatenate([e_pos, rot_weight * e_rot])
            lam = 1e-2
            dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), e)
            step = np.max(np.abs(dq))
            if step > 0.3:
                dq *= 0.3 / step
            q = np.clip(q + dq, self.arm.limits[:, 0], self.arm.limits[:, 1])
        return best


def base_pose_facing(target: np.ndarray, facing: np.ndarray, standoff: float, shoulder_above: float,
                     lateral: float = 0.0) -> np.ndarray:
    """Base joints (x, y, yaw, lift) that put the shoulder ``standoff`` metres behind ``target``
    along the horizontal ``facing`` direction (shifted ``lateral`` metres to its left), facing it,
    at ``shoulder_above`` metres above the target's height (clipped to the lift's travel)."""
    f = np.array([facing[0], facing[1], 0.0])
    f /= np.linalg.norm(f)
    left = np.array([-f[1], f[0], 0.0])
    xy = np.asarray(target, float) - f * standoff + left * lateral
    lift = np.clip(target[2] + shoulder_above - SHOULDER_Z - MOUNT_Z, *LIFT_RANGE)
    return np.array([xy[0], xy[1], np.arctan2(f[1], f[0]), lift])


def shoulder_position(base_q: np.ndarray) -> np.ndarray:
    """World position of the arm's shoulder for base joints ``base_q`` (empty: the fixed arm)."""
    if len(base_q) == 0:
        return np.array([0.0, 0.0, SHOULDER_Z])
    return np.array([base_q[0], base_q[1], MOUNT_Z + base_q[3] + SHOULDER_Z])
