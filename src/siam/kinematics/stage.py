"""The kinematics stage: a :class:`siam.artifacts.Perception` -> the moving parts and their joints
(a :class:`siam.artifacts.KinematicModel`)."""

from __future__ import annotations

import time
from dataclasses import replace

from siam.artifacts import KinematicModel, Perception
from siam.kinematics.induce import GraspHint, induce_kinematics
from siam.kinematics.parts import merge_groups, sibling_fronts
from siam.kinematics.solver import KinematicsConfig
from siam.outputs import config_doc


def run(perception: Perception, grasp: GraspHint, cfg: KinematicsConfig) -> KinematicModel:
    """Which proposals moved, the joint of each (paper Eq. 5-12, refined on the dense clouds when
    the flow was estimated), and their grouping into parts (proposals moving by one joint are one
    part)."""
    t = time.perf_counter()
    dense = None if perception.flow_summary["source"] == "ground truth" else (perception.dense_pre,
                                                                               perception.dense_post)
    kin = induce_kinematics(perception.points, perception.flow, perception.point_moving, perception.proposals, cfg,
                            dense, grasp)
    if cfg.merge_parts:
        kin = _one_proposal_per_part(kin)
    if cfg.sibling_fronts:
        proposals, network_semantic, moving = sibling_fronts(kin.proposals, kin.network_semantic, kin.moving,
                                                             kin.joints, perception.points, perception.dense_pre)
        kin = replace(kin, proposals=proposals, network_semantic=network_semantic, moving=moving)
    return replace(kin, timing_s={"kinematics": time.perf_counter() - t}, config=config_of(grasp, cfg))


def _one_proposal_per_part(kin: KinematicModel) -> KinematicModel:
    """The proposals of each part merged into one, everything indexed by proposal renumbered."""
    proposals, semantic, moving, joints, new, merged = merge_groups(kin.proposals, kin.network_semantic, kin.moving,
                                                                    kin.joints, kin.groups)
    return replace(kin, proposals=proposals, network_semantic=semantic, moving=moving, joints=joints,
                   failures={new[k]: v for k, v in kin.failures.items() if k in new},
                   refinements={new[k]: v for k, v in kin.refinements.items() if k in new},
                   groups={part: sorted({new[k] for k in members if k in new}) for part, members in kin.groups.items()},
                   merged_from=merged)


def config_of(grasp: GraspHint, cfg: KinematicsConfig) -> dict:
    """What the stage's result depends on besides its input artifact, as its artifact records it."""
    return {"kinematics": config_doc(cfg), "grasp_pin_m": grasp.pin, "grasp_pin_limit_m": grasp.pin_limit,
            "grasp_anchor": "from the trajectory" if grasp.anchor is not None else "none"}
