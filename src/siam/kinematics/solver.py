"""Joint type, axis and state of one part from its points and scene flow (paper Eq. 5-12).

A closed-form start (a rigid fit of the part's motion, read as a screw) is refined by minimising
the paper's energies with L-BFGS:

* revolute: ``E = E_V + E_C + E_K`` (Eq. 5-9, weights Eq. 7), over axis direction ``n``, a point
  ``p`` on the axis and the angle ``Δθ``;
* prismatic: ``E = E_G + E_K`` (Eq. 10-11), over ``n`` and ``Δd``.

Two departures from the paper, both for numerical sanity: ``E_K`` is divided by the mean flow
length so that it is dimensionless like the other terms (in metres it would be ~1000x smaller and
ignored), and ``E_C`` leaves out points that barely move (their distance ratio is 0/0 noise).
Each term can be switched off (the paper's Table 3 ablation). No learned weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from siam.config_check import check_config
from siam.errors import EstimationError
from siam.geometry import apply, axis_angle_error_deg, joint_transform, kabsch, line_distance
from siam.registration import pin_to_grasp, trimmed_icp
from siam.types import JointEstimate, JointType, SolverStatus, unit


@dataclass(frozen=True)
class KinematicsConfig:
    """Kinematic induction; the ``use_*`` switches are the energy ablation."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"ec_points", "max_iterations", "refine_max_residual_m", "refine_trim"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"min_moving_share", "refine_trim"})

    min_moving_share: float = 0.5
    """A proposal moves when this share of its points follow the estimated motion."""
    merge_parts: bool = True
    """Proposals that move by one joint are one part, and one proposal everywhere (model.json,
    scores, figures); off, they stay separate proposals of one part (the earlier output)."""
    sibling_fronts: bool = True
    """A still proposal on the moved front's plane, of its height and a whole number of its width,
    is that many fronts like it: split into them, each of the moved part's joint type (flush
    drawers side by side that the network took as one). See
    :func:`siam.kinematics.parts.sibling_fronts`."""
    use_ev: bool = True
    """Revolute: flow perpendicular to the axis (Eq. 6-7)."""
    use_ec: bool = True
    """Revolute: distance-to-axis ratios match flow-length ratios (Eq. 8)."""
    use_ek_revolute: bool = True
    """Revolute: rotating the points reproduces the flow (Eq. 9)."""
    use_eg: bool = True
    """Prismatic: flow parallel to the axis (Eq. 10)."""
    use_ek_prismatic: bool = True
    """Prismatic: translating the points reproduces the flow (Eq. 11)."""
    rigid_init: bool = True
    """Start from the rigid fit; off, start from a generic guess (ablation only)."""
    refine_dense: bool = True
    """After the energies, align the part's dense pre-interaction points to the dense
    post-interaction cloud (trimmed ICP from the estimate) and keep the joint that fits better."""
    refine_trim: float = 0.6
    """Share of closest correspondences the refinement fits (the rest: occluded or revealed)."""
    refine_max_turn_deg: float = 5.0
    """The refinement may turn the axis at most this much (degrees) and change the state by at
    most half; beyond, ICP found another fit and the energies' estimate stands."""
    refine_max_shift_m: float = 0.03
    """The refinement may move a revolute axis at most this much (m), as for the turn."""
    refine_max_residual_m: float = 0.015
    """The refinement is kept only when its trimmed fit comes within this (m, the mean distance of
    the closest ``refine_trim`` share): a fit that misses the post cloud by more found nothing there
    to fit (an oven door turned down out of the camera's view: 28 mm, where a fit of a seen part
    misses by 3-10 mm), and the energies' estimate stands."""
    min_rotation_deg: float = 4.0
    """A rigid fit rotating more than this is revolute, else prismatic."""
    min_flow: float = 0.002
    """Points moving less than this (m) are left out of the ratio term E_C."""
    ec_points: int = 256
    """Points sampled for the O(N^2) term E_C."""
    max_iterations: int = 100
    """Iterations of the optimiser (L-BFGS) per joint hypothesis."""
    ec_seed: int = 0
    """Seed of the point subset for E_C."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class Screw:
    """A rigid motion read as a joint: the closed-form initial guess."""

    type: JointType
    axis: np.ndarray
    origin: np.ndarray | None
    delta: float
    rotation_deg: float


def rigid_fit(points: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Least-squares rigid 4x4 motion taking ``points`` to ``points + flow`` (Kabsch)."""
    return kabsch(points, points + flow)


def screw_from_motion(T: np.ndarray, centroid: np.ndarray, min_rotation_deg: float) -> Screw:
    """Read a rigid motion as a revolute joint (axis through the point nearest ``centroid``) or,
    when it barely rotates, as a prismatic one along the displacement of ``centroid``."""
    rotvec = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    angle = float(np.linalg.norm(rotvec))
    t = T[:3, 3]
    if np.degrees(angle) >= min_rotation_deg:
        n = rotvec / angle
        # Points c on the axis satisfy (I - R) c = t - (n.t) n; the pseudo-inverse gives the one
        # nearest the origin, then slide it along n to sit beside the part.
        c = np.linalg.pinv(np.eye(3) - T[:3, :3]) @ (t - np.dot(n, t) * n)
        c = c + np.dot(centroid - c, n) * n
        return Screw(JointType.REVOLUTE, n, c, angle, np.degrees(angle))
    # The travel is how far the part's own points go: the small rotation left in the motion
    # turns it about the world origin, which puts t metres away from that for an object 2 m out.
    t = T[:3, :3] @ centroid + t - centroid
    d = float(np.linalg.norm(t))
    n = t / d if d > 0 else np.array([1.0, 0.0, 0.0])
    return Screw(JointType.PRISMATIC, n, None, d, np.degrees(angle))


def _rotate(P: torch.Tensor, n: torch.Tensor, p: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """Rodrigues rotation of points P about the line (p, n) by theta (n unit)."""
    v = P - p
    cos, sin = torch.cos(theta), torch.sin(theta)
    return p + v * cos + torch.cross(n.expand_as(v), v, dim=1) * sin + n * (v @ n)[:, None] * (1 - cos)


def revolute_energy(P: torch.Tensor, F: torch.Tensor, n_raw: torch.Tensor, p: torch.Tensor, theta: torch.Tensor,
                    cfg: KinematicsConfig, ec_idx: torch.Tensor) -> torch.Tensor:
    """E = E_V + E_C + E_K for a revolute joint (paper Eq. 5-9)."""
    n = n_raw / torch.linalg.norm(n_raw)
    f_len = torch.linalg.norm(F, dim=1)
    energy = P.new_zeros(())
    if cfg.use_ev:
        w = f_len / f_len.sum()  # Eq. 7
        energy = energy + (w * torch.abs(F @ n) / f_len.clamp_min(1e-9)).sum()  # Eq. 6
    if cfg.use_ec and len(ec_idx) >= 2:
        Pe, fe = P[ec_idx], f_len[ec_idx]
        v = Pe - p
        dist = torch.linalg.norm(v - (v @ n)[:, None] * n, dim=1).clamp_min(1e-4)
        energy = energy + torch.abs(dist[:, None] / dist[None, :] - fe[:, None] / fe[None, :]).mean()  # Eq. 8
    if cfg.use_ek_revolute:
        ek = torch.linalg.norm(P + F - _rotate(P, n, p, theta), dim=1).mean()  # Eq. 9
        energy = energy + ek / f_len.mean().clamp_min(1e-9)
    return energy


def prismatic_energy(P: torch.Tensor, F: torch.Tensor, n_raw: torch.Tensor, d: torch.Tensor,
                     cfg: KinematicsConfig) -> torch.Tensor:
    """E = E_G + E_K for a prismatic joint (paper Eq. 10-12)."""
    n_len = torch.linalg.norm(n_raw)
    n = n_raw / n_len
    f_len = torch.linalg.norm(F, dim=1)
    energy = P.new_zeros(())
    if cfg.use_eg:  # Eq. 10, per point and per metre of flow so that it is dimensionless
        energy = energy + torch.abs(F @ n_raw - n_len * f_len).mean() / (n_len * f_len.mean().clamp_min(1e-9))
    if cfg.use_ek_prismatic:
        ek = torch.linalg.norm(F - n * d, dim=1).mean()  # Eq. 11: (P + F) - (P + n d)
        energy = energy + ek / f_len.mean().clamp_min(1e-9)
    return energy


def _minimise(params: list[torch.Tensor], closure_energy, max_iterations: int) -> tuple[float, SolverStatus, int]:
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=max_iterations, tolerance_grad=1e-9, tolerance_change=1e-12,
                            line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        e = closure_energy()
        e.backward()
        return e

    opt.step(closure)
    n_iter = int(opt.state[opt._params[0]].get("n_iter", 0))
    with torch.no_grad():
        final = float(closure_energy())
    if not np.isfinite(final):
        return final, SolverStatus.FAILED, n_iter
    return final, SolverStatus.MAX_ITERATIONS if n_iter >= max_iterations else SolverStatus.CONVERGED, n_iter


def _initial_screw(points: np.ndarray, flow: np.ndarray, f_len: np.ndarray, centroid: np.ndarray,
                   joint_type: JointType | None, cfg: KinematicsConfig) -> Screw:
    """Where the energy minimisation starts: the rigid fit's screw (of ``joint_type`` when
    forced), or a generic guess without ``cfg.rigid_init`` (the ablation)."""
    T_rigid = rigid_fit(points, flow)
    screw = screw_from_motion(T_rigid, centroid, cfg.min_rotation_deg)
    jtype = joint_type or screw.type
    if not cfg.rigid_init:  # generic start: the mean flow direction, the axis through the centroid
        mean_dir = unit(flow.mean(axis=0))
        any_perp = unit(np.cross(mean_dir, [0.0, 0.0, 1.0]) if abs(mean_dir[2]) < 0.9 else np.cross(mean_dir, [1.0, 0.0, 0.0]))
        return Screw(jtype, mean_dir if jtype is JointType.PRISMATIC else any_perp, centroid.copy(),
                     float(f_len.mean()) if jtype is JointType.PRISMATIC else 0.1, 0.0)
    if jtype is not screw.type:  # forced to the other type: start from the rigid fit's pieces
        rotvec = Rotation.from_matrix(T_rigid[:3, :3]).as_rotvec()
        if jtype is JointType.PRISMATIC:
            return Screw(jtype, unit(flow.mean(axis=0)), None, float(f_len.mean()), 0.0)
        axis = unit(rotvec) if np.linalg.norm(rotvec) > 1e-6 else np.array([0.0, 0.0, 1.0])
        return Screw(jtype, axis, centroid.copy(), max(float(np.linalg.norm(rotvec)), 1e-3), 0.0)
    return screw


def estimate_joint(points: np.ndarray, flow: np.ndarray, cfg: KinematicsConfig = KinematicsConfig(),
                   joint_type: JointType | None = None) -> JointEstimate:
    """Estimate the joint of one part from its points (pre state, world) and their scene flow.

    Args:
        points: N x 3 part points, metres.
        flow: N x 3 displacement of each point.
        joint_type: force a type; None classifies from the rigid fit's rotation.

    Returns:
        A :class:`JointEstimate`; ``residual`` is the mean distance (m) between ``points + flow``
        and the points moved by the estimated joint. ``delta`` is >= 0 (the axis points the way
        the part moved).

    Raises:
        EstimationError: too few points, or the part did not move.
    """
    points = np.asarray(points, np.float64)
    flow = np.asarray(flow, np.float64)
    if len(points) < 6:
        raise EstimationError(f"estimate_joint: expected at least 6 part points, got {len(points)}")
    f_len = np.linalg.norm(flow, axis=1)
    if f_len.max() < cfg.min_flow:
        raise EstimationError(f"estimate_joint: the part did not move (largest flow {f_len.max() * 1000:.1f} mm)")
    centroid = points.mean(axis=0)
    # Points of the part that show no motion carry no evidence about the joint (a segmentation or
    # flow slip); they would bend the rigid fit towards a rotation, so the fit leaves them out.
    informative = f_len > cfg.min_flow
    if informative.sum() < 6:
        raise EstimationError(f"estimate_joint: only {int(informative.sum())} part points move more than "
                              f"{cfg.min_flow * 1000:.0f} mm; expected at least 6")
    points, flow, f_len = points[informative], flow[informative], f_len[informative]
    screw = _initial_screw(points, flow, f_len, centroid, joint_type, cfg)
    jtype = screw.type

    torch.manual_seed(cfg.ec_seed)
    P = torch.as_tensor(points)
    F = torch.as_tensor(flow)
    moving = np.nonzero(f_len > cfg.min_flow)[0]
    rng = np.random.default_rng(cfg.ec_seed)
    ec_idx = torch.as_tensor(rng.choice(moving, min(cfg.ec_points, len(moving)), replace=False))
    n = torch.tensor(screw.axis, dtype=torch.float64, requires_grad=True)
    if jtype is JointType.REVOLUTE:
        origin0 = screw.origin if screw.origin is not None else centroid
        p = torch.tensor(origin0, dtype=torch.float64, requires_grad=True)
        theta = torch.tensor(float(screw.delta), dtype=torch.float64, requires_grad=True)
        energy, status, _ = _minimise([n, p, theta], lambda: revolute_energy(P, F, n, p, theta, cfg, ec_idx),
                                      cfg.max_iterations)
        axis = n.detach().numpy() / np.linalg.norm(n.detach().numpy())
        origin = p.detach().numpy()
        delta = float(theta.detach())
        if not np.all(np.isfinite(axis)) or not np.all(np.isfinite(origin)) or not np.isfinite(delta):
            raise EstimationError("estimate_joint: the revolute fit diverged (non-finite parameters)")
        # The point on the axis nearest the part keeps origins comparable between runs.
        origin = origin + np.dot(centroid - origin, axis) * axis
        if delta < 0:
            axis, delta = -axis, -delta
        with torch.no_grad():
            moved = _rotate(P, torch.as_tensor(axis), torch.as_tensor(origin), torch.tensor(delta)).numpy()
    else:
        d = torch.tensor(float(screw.delta), dtype=torch.float64, requires_grad=True)
        energy, status, _ = _minimise([n, d], lambda: prismatic_energy(P, F, n, d, cfg), cfg.max_iterations)
        axis = n.detach().numpy() / np.linalg.norm(n.detach().numpy())
        delta = float(d.detach())
        origin = None
        if not np.all(np.isfinite(axis)) or not np.isfinite(delta):
            raise EstimationError("estimate_joint: the prismatic fit diverged (non-finite parameters)")
        if delta < 0:
            axis, delta = -axis, -delta
        moved = points + axis * delta
    residual = float(np.linalg.norm(points + flow - moved, axis=1).mean())
    return JointEstimate(type=jtype, axis=axis, origin=origin, delta=delta, residual=residual, status=status)


def refine_joint(joint: JointEstimate, part_points: np.ndarray, post_points: np.ndarray,
                 cfg: KinematicsConfig = KinematicsConfig(), iterations: int = 30,
                 anchor: tuple[np.ndarray, np.ndarray] | None = None, pin: float = 0.0,
                 pin_limit: float = np.inf) -> tuple[JointEstimate, dict]:
    """Refine a joint against the dense clouds: trimmed ICP of the part's pre-interaction points
    onto the post-interaction cloud, started from the joint's motion, read back as a joint of the
    same type (revolute: axis, origin and angle; prismatic: the travel along the estimated axis).
    The refined joint is kept only when its trimmed fit is better, and close
    (``refine_max_residual_m``). With an ``anchor`` (the grasped
    point's start and end) the fit's translation is pinned to it when it misses by more than
    ``pin`` and at most ``pin_limit`` metres (``pin_to_grasp``): the rotation comes from the
    surfaces, the translation from the held point.

    Returns:
        the joint to use, and what the refinement found (residuals before and after, kept or not).
    """
    tree = cKDTree(post_points)
    k = max(3, int(cfg.refine_trim * len(part_points)))

    def residual(T: np.ndarray) -> float:
        d, _ = tree.query(apply(T, part_points), workers=-1)
        return float(np.mean(np.partition(d, k - 1)[:k]))

    T0 = joint_transform(joint.type, joint.axis, joint.origin, joint.delta)
    T_fit = trimmed_icp(part_points, tree, post_points, T0, iterations, cfg.refine_trim)
    before, after = residual(T0), residual(T_fit)
    T = pin_to_grasp(T_fit, anchor, pin, pin_limit)
    centroid = part_points.mean(axis=0)
    if joint.type is JointType.REVOLUTE:
        screw = screw_from_motion(T, centroid, 0.0)
        axis, origin, delta = screw.axis, screw.origin, screw.delta
        if screw.type is not JointType.REVOLUTE or axis @ joint.axis < 0.9:
            return joint, {"kept": False, "reason": "the fit stopped rotating about the estimated axis"}
    else:
        # A drawer front is a plane ICP can slide along, sideways: only the travel is refined,
        # read from how far the fit carries the part's own points (a fit that also turns a
        # little, about the world origin metres away, has a translation far from that).
        axis, origin = joint.axis, None
        delta = float((apply(T, centroid[None])[0] - centroid) @ axis)
    turn = axis_angle_error_deg(axis, joint.axis)
    shift = line_distance(origin, axis, joint.origin, joint.axis) if origin is not None else 0.0
    if turn > cfg.refine_max_turn_deg or shift > cfg.refine_max_shift_m or abs(delta - joint.delta) > 0.5 * joint.delta:
        # ICP slid into another basin (a flap sliding along its own plane): the estimate stands.
        return joint, {"kept": False, "reason": f"the fit moved too far from the estimate (axis {turn:.1f} deg, "
                       f"{shift * 1000:.0f} mm, state {joint.delta:.4f} -> {delta:.4f})"}
    refined = JointEstimate(joint.type, axis, origin, delta, joint.residual, joint.status)
    kept = after < before and after <= cfg.refine_max_residual_m
    return (refined if kept else joint), {"kept": kept, "residual_before_m": before, "residual_after_m": after,
                                          "pinned_to_grasp": T is not T_fit}
