"""The perceive stage: a capture -> object clouds, scene flow and part proposals (a
:class:`siam.artifacts.Perception`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from siam.artifacts import Perception
from siam.config_check import check_config
from siam.errors import InvalidInputError, NoMotionError
from siam.outputs import config_doc
from siam.perceive.cloud import CloudConfig, ObjectCloud, object_cloud
from siam.perceive.flow import FlowConfig, FlowEstimate, estimate_flow
from siam.perceive.segment import (
    FragmentsConfig,
    ProposalConfig,
    Segmenter,
    join_front_fragments,
    motion_groups,
    split_by_motion,
)
from siam.truth import true_flow, true_instances
from siam.types import Capture, GroundTruth, PartProposals, SceneFlow, SolverStatus

SHIPPED_WEIGHTS = Path(__file__).resolve().parent.parent / "weights" / "segmenter.pt"
"""The segmenter weights the package ships (``siam/weights/segmenter.pt``)."""


@dataclass(frozen=True)
class SegmentConfig:
    """Motion-geometry part segmentation: the network and its proposals."""

    weights: Path | None = None
    """Segmenter weights written by ``siam train segmenter`` (default: the ones the package
    ships, siam/weights/segmenter.pt)."""
    split_by_motion: bool = True
    """Split a proposal whose points partly moved and partly did not (one rigid part cannot)."""
    motion_proposals: bool = True
    """Points that followed the observed motion and that no proposal holds become proposals of
    their own, one per connected group (the network missed the part the robot moved)."""
    join_fragments: bool = True
    """Proposals that did not move and are fragments of one flat front, linked along its plane
    through points no proposal holds, are one proposal (``--segment.fragments.*``)."""
    fragments: FragmentsConfig = FragmentsConfig()
    proposals: ProposalConfig = ProposalConfig()

    def __post_init__(self) -> None:
        check_config(self)

    @property
    def weights_file(self) -> Path:
        return SHIPPED_WEIGHTS if self.weights is None else Path(self.weights)


@dataclass(frozen=True)
class PerceiveConfig:
    """Everything the perceive stage is told."""

    cloud: CloudConfig = CloudConfig()
    flow: FlowConfig = FlowConfig()
    segment: SegmentConfig = SegmentConfig()
    gt_flow: bool = False
    """Stage isolation: the simulator's true flow instead of the estimated one (needs gt/)."""
    gt_segmentation: bool = False
    """Stage isolation: the true part masks instead of the network's proposals (needs gt/)."""


_SEGMENTERS: dict[tuple[Path, ProposalConfig], Segmenter] = {}


def _segmenter(cfg: SegmentConfig) -> Segmenter:
    key = (cfg.weights_file.resolve(), cfg.proposals)
    if key not in _SEGMENTERS:
        _SEGMENTERS[key] = Segmenter.load(key[0], cfg.proposals)
    return _SEGMENTERS[key]


def run(capture: Capture, gt: GroundTruth | None, cfg: PerceiveConfig, what: str = "capture") -> Perception:
    """Object clouds, scene flow and part proposals of one capture.

    Args:
        capture: the capture (its trajectory seeds the motion when ``cfg.flow.use_trajectory``).
        gt: the capture's ground truth; read only for the stage-isolation switches.
        what: how errors name the capture (its folder).

    Raises:
        InvalidInputError: too few object points, bad depth, isolation switches without ``gt``.
        NoMotionError: nothing moved between the pre and post frames.
    """
    if (cfg.gt_flow or cfg.gt_segmentation) and gt is None:
        raise InvalidInputError(f"{what}: --gt-flow / --gt-segmentation need the capture's gt/ folder, which is missing")
    timing: dict[str, float] = {}
    t = time.perf_counter()
    pre = object_cloud(capture.pre, cfg.cloud, what=f"{what}/pre")
    post = object_cloud(capture.post, cfg.cloud, what=f"{what}/post")
    timing["cloud"] = time.perf_counter() - t

    t = time.perf_counter()
    points, labels = pre.sampled.points, pre.sampled.labels
    est = estimate_flow(pre, post, capture.pre, capture.post, capture.trajectory, cfg.flow)
    if cfg.gt_flow:
        flow = true_flow(points, labels, gt)
        point_moving = np.linalg.norm(flow, axis=1) > 1e-9
    else:
        _require_motion(est, pre, post, cfg.flow, what)
        flow, point_moving = est.flow.flow, est.moving
    motion_of = est.motion_of if not cfg.gt_flow and est.motion_of is not None else point_moving
    timing["flow"] = time.perf_counter() - t

    t = time.perf_counter()
    proposals = _propose(cfg, points, flow, motion_of, labels, gt)
    timing["segmentation"] = time.perf_counter() - t
    summary = {"source": "ground truth" if cfg.gt_flow else "estimated", "hypothesis": est.hypothesis,
               "support": est.support, "n_changed_points": est.n_changed, "T_motion": est.T_motion.tolist(),
               "n_moving_points": int(point_moving.sum()),
               "coupled_motion": None if est.coupled is None or cfg.gt_flow else est.coupled.tolist()}
    source = "ground truth" if cfg.gt_segmentation else str(cfg.segment.weights_file)
    return Perception(points, labels, flow, point_moving, proposals, pre.dense.points, post.dense.points,
                      cfg.cloud.cut, summary, source, timing, config_doc(cfg))


def _require_motion(est: FlowEstimate, pre: ObjectCloud, post: ObjectCloud, cfg: FlowConfig, what: str) -> None:
    if est.status is SolverStatus.FAILED:
        raise NoMotionError(
            f"{what}: nothing moved between pre and post: {est.n_changed} of {len(pre.dense.points)} pre object "
            f"points vanished and {est.n_arrived} of {len(post.dense.points)} post points appeared (free space "
            f"beyond {cfg.static_threshold * 1000:.0f} mm; at least {cfg.min_changed_points} "
            f"needed on either side), around {np.round(est.changed_centroid, 3).tolist()} in the world frame")


def _propose(cfg: PerceiveConfig, points: np.ndarray, flow: np.ndarray, motion_of: np.ndarray,
             labels: np.ndarray | None, gt: GroundTruth | None) -> PartProposals:
    """Part proposals: the network's (split where a proposal mixes points that followed different
    motions, ``motion_of``: N bool or int), or the true ones."""
    if cfg.gt_segmentation:
        inst = true_instances(labels, gt)
        return PartProposals(np.stack([m for _, m, _ in inst]) if inst else np.zeros((0, len(points)), bool),
                             [jt for _, _, jt in inst], np.ones(len(inst)))
    segmenter = _segmenter(cfg.segment)
    scene = SceneFlow(points=points, flow=flow)
    proposals, semantic = segmenter.predict(scene)
    if cfg.segment.split_by_motion:
        proposals = split_by_motion(proposals, motion_of, segmenter.cfg.proposals.min_proposal_points)
    groups = motion_groups(proposals, points, motion_of, semantic, segmenter.cfg.proposals) \
        if cfg.segment.motion_proposals else []
    if groups:
        masks = np.stack([m for m, _ in groups])
        proposals = PartProposals(np.concatenate([proposals.masks, masks]), [*proposals.semantic, *(t for _, t in groups)],
                                  np.concatenate([proposals.scores, segmenter.score(scene, masks)]))
    if cfg.segment.join_fragments and len(proposals.scores):
        proposals = join_front_fragments(proposals, points, motion_of, cfg.segment.fragments)
    return proposals


def without_trajectory(cfg: PerceiveConfig) -> PerceiveConfig:
    """The same configuration for a capture modelled from its clouds alone."""
    return replace(cfg, flow=replace(cfg.flow, use_trajectory=False))
