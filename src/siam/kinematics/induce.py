"""Kinematic induction over part proposals: which proposals moved, the joint of each (paper
Eq. 5-12), and one dense refinement per part."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from siam.artifacts import KinematicModel
from siam.errors import EstimationError
from siam.kinematics.parts import part_labels
from siam.kinematics.solver import KinematicsConfig, estimate_joint, refine_joint
from siam.types import JointEstimate, PartProposals

HELD_RADIUS_M = 0.05  # the gripper held the part whose sampled points lie this near where it closed
MIN_DENSE_POINTS = 20  # fewer dense points than this: the part's joint is not refined


@dataclass(frozen=True)
class GraspHint:
    """What the grasp says about the motion (``siam.registration``): where the gripper took the
    part and let go (None: unknown), and the pin's tolerance and limit (m)."""

    anchor: tuple[np.ndarray, np.ndarray] | None
    pin: float
    pin_limit: float


def induce_kinematics(points: np.ndarray, flow: np.ndarray, point_moving: np.ndarray, proposals: PartProposals,
                      cfg: KinematicsConfig, dense: tuple[np.ndarray, np.ndarray] | None, grasp: GraspHint) -> KinematicModel:
    """Decide which proposals moved, estimate their joints, and refine each part's joint.

    Args:
        points, flow: N x 3 sampled pre cloud and its flow (world, m).
        point_moving: N bool, the point follows the estimated motion.
        proposals: the segmentation's part proposals over ``points``.
        dense: the dense pre and post clouds, for the dense refinement (None: no refinement).
        grasp: the grasp anchor and pin, applied to the part the gripper held.
    """
    moving = np.array([point_moving[m].mean() >= cfg.min_moving_share for m in proposals.masks], bool)
    joints: dict[int, JointEstimate] = {}
    failures: dict[int, str] = {}
    refinements: dict[int, dict] = {}
    for k in np.nonzero(moving)[0]:
        m = proposals.masks[k]
        try:
            joints[int(k)] = estimate_joint(points[m], flow[m], cfg)
        except EstimationError as exc:
            failures[int(k)] = str(exc)
    if cfg.refine_dense and dense is not None and joints:
        _refine_parts(points, proposals, joints, refinements, dense, grasp, cfg)
    # A moving proposal's type is decided by its motion (the paper classifies in kinematic
    # induction); the network's label stays for proposals that did not move.
    network_semantic = list(proposals.semantic)
    typed = PartProposals(proposals.masks, [joints[k].type if k in joints else sem
                                            for k, sem in enumerate(network_semantic)], proposals.scores)
    labels, part_joints, groups = part_labels(typed.masks, joints)
    return KinematicModel(typed, network_semantic, moving, joints, failures, refinements, labels, part_joints, groups)


def _refine_parts(points: np.ndarray, proposals: PartProposals, joints: dict[int, JointEstimate],
                  refinements: dict[int, dict], dense: tuple[np.ndarray, np.ndarray], grasp: GraspHint,
                  cfg: KinematicsConfig) -> None:
    """Proposals moving by one joint are one part: refine that joint once, on all their dense
    points (``joints`` and ``refinements`` are updated in place)."""
    pre_dense, post_dense = dense
    sampled = cKDTree(points)
    owner = sampled.query(pre_dense)[1]  # a dense point goes where its nearest sample does
    _, part_joints, groups = part_labels(proposals.masks, joints)
    anchor = grasp.anchor
    gap, held_point = sampled.query(anchor[0]) if anchor is not None else (np.inf, -1)
    for part, members in groups.items():
        part_dense = pre_dense[proposals.masks[members].any(axis=0)[owner]]
        if len(part_dense) >= MIN_DENSE_POINTS:
            held = gap < HELD_RADIUS_M and bool(proposals.masks[members, held_point].any())
            refined, info = refine_joint(part_joints[part], part_dense, post_dense, cfg,
                                         anchor=anchor if held else None, pin=grasp.pin, pin_limit=grasp.pin_limit)
            for k in members:
                joints[k], refinements[k] = refined, info
