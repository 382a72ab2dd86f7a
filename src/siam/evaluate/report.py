"""Per-object evaluation of a model against simulation ground truth (the ``metrics.json`` file).

Ground-truth instances are the movable parts with at least ``MIN_INSTANCE_POINTS`` points in the
sampled pre-interaction cloud, the cloud that segmentation and kinematics work on (the joints are
expressed in the pre-interaction configuration, so that is where the parts are scored).

* ``ap50_all``: every proposal against every movable part.
* ``ap50_moved``: the proposals that move (most of their points follow the estimated motion)
  against the parts the interaction moved: the one it held, and any other whose joint moved at
  least ``MOVED_SHARE`` of its range with it (a double door's second leaf, one handle opening
  both).
* joints: each moved part is matched to the moving proposal of highest IoU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from siam.evaluate import metrics as M
from siam.evaluate import visibility as V
from siam.evaluate.scores import (
    FlowScores,
    JointScore,
    ObjectMetrics,
    SegmentationScores,
    ShapeScores,
    SurfaceScores,
    VisibleSplit,
    finite_or_none,
)
from siam.truth import true_instances
from siam.types import GroundTruth, JointEstimate, JointType, PartProposals


@dataclass(frozen=True)
class ObjectEval:
    """What AP needs from one object, kept so that a benchmark can pool objects per category."""

    predictions_all: list[tuple[np.ndarray, str, float]]
    predictions_moved: list[tuple[np.ndarray, str, float]]
    gt_all: list[tuple[np.ndarray, str]]
    gt_moved: list[tuple[np.ndarray, str]]
    metrics: ObjectMetrics

    def to_json(self) -> dict:
        """A JSON document whose masks are numpy bool arrays (K x N); :meth:`from_json` reads it back."""
        n = next((len(m) for group in (self.predictions_all, self.gt_all) for m, *_ in group), 0)

        def masks(items):
            return np.array([m for m, *_ in items], bool).reshape(len(items), n)

        def preds(items):
            return {"masks": masks(items), "semantic": [s for _, s, _ in items], "scores": [float(c) for *_, c in items]}

        def gts(items):
            return {"masks": masks(items), "semantic": [s for _, s in items]}

        return {"n_points": n, "predictions_all": preds(self.predictions_all),
                "predictions_moved": preds(self.predictions_moved), "gt_all": gts(self.gt_all),
                "gt_moved": gts(self.gt_moved), "metrics": self.metrics.to_json()}

    @classmethod
    def from_json(cls, doc: dict) -> ObjectEval:
        def preds(d):
            return [(np.asarray(m, bool), s, float(c)) for m, s, c in zip(d["masks"], d["semantic"], d["scores"])]

        def gts(d):
            return [(np.asarray(m, bool), s) for m, s in zip(d["masks"], d["semantic"])]

        return cls(preds(doc["predictions_all"]), preds(doc["predictions_moved"]), gts(doc["gt_all"]),
                   gts(doc["gt_moved"]), ObjectMetrics.from_json(doc["metrics"]))


def evaluate_object(labels: np.ndarray, gt: GroundTruth, proposals: PartProposals, moving: np.ndarray,
                    joints: dict[int, JointEstimate], flow_pred: np.ndarray, flow_true: np.ndarray,
                    timing_s: dict[str, float]) -> ObjectEval:
    """Score one modelled object.

    Args:
        labels: N ground-truth part ids of the sampled pre cloud.
        proposals: K part proposals over the same N points.
        moving: K bool, the proposal follows the observed motion.
        joints: proposal index -> estimated joint (moving proposals only).
        flow_pred, flow_true: N x 3 estimated and true scene flow.
    """
    inst = true_instances(labels, gt)
    moved = moved_parts(gt)
    gt_all = [(m, t.value) for _, m, t in inst]
    gt_moved = [(m, t.value) for part, m, t in inst if part in moved]
    preds = [(proposals.masks[k], proposals.semantic[k].value, float(proposals.scores[k])) for k in range(len(proposals.scores))]
    preds_moved = [p for p, mv in zip(preds, moving) if mv]
    ap_all = M.average_precision([preds], [gt_all], classes=["revolute", "prismatic"])
    ap_moved = M.average_precision([preds_moved], [gt_moved], classes=["revolute", "prismatic"])

    joint_rows = [_joint_score(labels, gt, part, proposals, joints) for part in moved]
    true_moving = np.linalg.norm(flow_true, axis=1) > 1e-9
    fm_moving = M.flow_metrics(flow_pred, flow_true, true_moving)
    fm_all = M.flow_metrics(flow_pred, flow_true)
    seg = SegmentationScores(ap_moved["mean"], ap_all["mean"], ap_all["per_class"], len(gt_all), len(preds))
    flow = FlowScores(fm_moving["epe3d_m"], fm_moving["acc_0.05"], fm_moving["acc_0.1"], fm_all["epe3d_m"],
                      fm_all["acc_0.05"], fm_all["acc_0.1"], fm_moving["n"])
    metrics = ObjectMetrics.from_json(ObjectMetrics(seg, joint_rows, flow, dict(timing_s)).to_json())  # finite or None
    return ObjectEval(preds, preds_moved, gt_all, gt_moved, metrics)


MOVED_SHARE = 0.05
"""A part the robot did not hold moved with the one it did when its joint moved this share of its
range (a full turn for a continuous joint): the interaction's own success threshold."""


def moved_parts(gt: GroundTruth) -> list[int]:
    """The parts the interaction moved: the one held first, then the others that moved with it
    (``MOVED_SHARE``), by id; none when it moved nothing."""
    if gt.moved_part is None:
        return []
    def share(j) -> float:
        span = min(j.upper - j.lower, 2 * np.pi) if j.type is not JointType.PRISMATIC else j.upper - j.lower
        return abs(j.state_after - j.state_before) / span if span > 0 else 0.0
    return [gt.moved_part] + sorted(j.part for j in gt.joints if j.part != gt.moved_part and share(j) >= MOVED_SHARE)


def _joint_score(labels: np.ndarray, gt: GroundTruth, part: int, proposals: PartProposals,
                 joints: dict[int, JointEstimate]) -> JointScore:
    """The joint of moved ``part`` against the moving proposal of highest IoU with it."""
    j = gt.joint_of(part)
    m_gt = labels == part
    best, best_iou = None, 0.0
    for k in joints:
        iou = M.mask_iou(proposals.masks[k], m_gt)
        if iou > best_iou:
            best, best_iou = k, iou
    name = gt.parts[part].name
    if best is None:
        return JointScore(name, j.type.value, best_iou, None, False, None, None, None)
    e = joints[best]
    distance = (M.line_distance(e.origin, e.axis, j.origin, j.axis)
                if e.type is JointType.REVOLUTE and j.type is JointType.REVOLUTE else None)
    state = M.joint_state_error(j.type, e.axis, e.delta, j.axis, j.delta) if e.type is j.type else None
    return JointScore(name, j.type.value, best_iou, e.type.value, e.type is j.type,
                      M.axis_angle_error_deg(e.axis, j.axis), distance, state,
                      "deg" if j.type is JointType.REVOLUTE else "m")


SHAPE_SAMPLES = 10_000
"""Surface samples per mesh for the Chamfer distance (DESIGN.md)."""


def _surface(mesh, seed: int) -> np.ndarray:
    import trimesh

    return trimesh.sample.sample_surface(mesh, SHAPE_SAMPLES, seed=seed)[0]


def evaluate_shape(parts: dict[str, object], whole, part_labels: dict[str, int], point_gt: np.ndarray,
                   point_part: np.ndarray, gt: GroundTruth, seed: int = 0,
                   frames: tuple[list, int] | None = None) -> ShapeScores:
    """Chamfer distances of the reconstruction against the ground-truth meshes (pre configuration),
    and, given the capture's frames, the same split into the surface they saw and the rest; each
    both sample to sample (DESIGN.md) and sample to surface (:class:`SurfaceScores`).

    Each reconstructed moving part is compared with the ground-truth part most of its points lie
    on; the base with every ground-truth part no moving part took (a door that did not move is
    part of the base until an interaction shows otherwise).

    Args:
        parts: link name -> closed mesh (world); ``"base"`` is the static base.
        whole: the whole fused mesh.
        part_labels: link name -> the label its points carry in ``point_part``.
        point_gt: N ground-truth part ids of the sampled pre cloud.
        point_part: N part labels of the same points (0 = base).
        frames: (frames with their joint states, views left out), from
            :func:`siam.evaluate.visibility.frames_with_states`.
    """
    matched = _matched_parts(part_labels, point_gt, point_part)
    taken = set(matched.values()) - {0}
    truth = {link: {pid: gt.meshes[pid]} for link, pid in matched.items() if pid in gt.meshes and pid != 0}
    base_gt = {pid: m for pid, m in gt.meshes.items() if pid not in taken}
    if base_gt:
        truth["base"] = base_gt
    gt_whole = V.sample_surface(gt.meshes, SHAPE_SAMPLES, seed + 1)
    diagonal = float(np.linalg.norm(np.ptp(np.vstack([m.bounds for m in gt.meshes.values()]), axis=0)))
    whole_a = _surface(whole, seed)
    chamfer_parts, unit_parts, samples = {}, {}, {}
    for link, mesh in parts.items():
        if link in truth:
            a, b = _surface(mesh, seed), V.sample_surface(truth[link], SHAPE_SAMPLES, seed + 1)
            samples[link] = (a, b)
            chamfer_parts[link] = M.chamfer_distance_mm(a, b.points)
            unit_parts[link] = M.chamfer_l2_unit_x1000(a, b.points, diagonal)
    clean = finite_or_none
    seen = None if frames is None else _seen_masks(gt_whole, samples, gt, frames[0])
    visible = None if seen is None else _visible_split(whole_a, gt_whole, samples, seen, frames, diagonal)
    surface = _surface_scores(parts, whole, whole_a, gt_whole, gt.meshes, truth, samples, seen)
    names = {p.id: p.name for p in gt.parts}
    return ShapeScores(clean(M.chamfer_distance_mm(whole_a, gt_whole.points)), clean(chamfer_parts),
                       clean(M.chamfer_l2_unit_x1000(whole_a, gt_whole.points, diagonal)), clean(unit_parts),
                       {link: bool(m.is_watertight and m.is_winding_consistent) for link, m in parts.items()},
                       {link: names[pid] for link, pid in matched.items()} | {"base": "base + parts no moving part took"},
                       visible, surface)


def _faces(mesh) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _concatenated(meshes: dict[int, object]) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    return _faces(trimesh.util.concatenate(list(meshes.values())))


def _surface_scores(parts: dict[str, object], whole, whole_a: np.ndarray, gt_whole: V.SurfaceSamples,
                    gt_meshes: dict[int, object], truth: dict[str, dict], samples: dict,
                    seen: tuple[np.ndarray, dict] | None) -> SurfaceScores:
    """The sample-to-surface Chamfer distances, whole and per part, and split by what was seen
    (each mesh pair's distances computed once)."""
    gt_mesh, whole_mesh = _concatenated(gt_meshes), _faces(whole)
    truth_mesh = {link: _concatenated(truth[link]) for link in samples}
    if seen is None:
        split, split_parts = {}, {}
        whole_mm = M.surface_chamfer_mm(whole_a, whole_mesh, gt_whole.points, gt_mesh)
        parts_mm = {link: M.surface_chamfer_mm(a, _faces(parts[link]), b.points, truth_mesh[link])
                    for link, (a, b) in samples.items()}
    else:
        split = V.split_surface_chamfer(whole_a, whole_mesh, gt_whole.points, gt_mesh, seen[0])
        split_parts = {link: V.split_surface_chamfer(a, _faces(parts[link]), b.points, truth_mesh[link], seen[1][link])
                       for link, (a, b) in samples.items()}
        whole_mm, parts_mm = split["all"], {link: v["all"] for link, v in split_parts.items()}
    clean = finite_or_none
    return SurfaceScores(clean(whole_mm), clean(parts_mm), clean(split.get("visible")), clean(split.get("hidden")),
                         clean({link: v["visible"] for link, v in split_parts.items()}),
                         clean(split.get("visible_truth_to_model")), clean(split.get("visible_model_to_truth")))


def _matched_parts(part_labels: dict[str, int], point_gt: np.ndarray, point_part: np.ndarray) -> dict[str, int]:
    """Moving link -> the ground-truth part most of its points lie on."""
    matched: dict[str, int] = {}
    for link, lab in part_labels.items():
        if link == "base":
            continue
        ids = point_gt[(point_part == lab) & (point_gt >= 0)]
        if len(ids):
            matched[link] = int(np.bincount(ids).argmax())
    return matched


def _seen_masks(gt_whole: V.SurfaceSamples, samples: dict, gt: GroundTruth, known: list
                ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Which ground-truth samples some frame saw: of the whole, and of each link's truth."""
    return V.seen_mask(gt_whole, gt, known), {link: V.seen_mask(b, gt, known) for link, (_, b) in samples.items()}


def _visible_split(whole_a: np.ndarray, gt_whole: V.SurfaceSamples, samples: dict, seen: tuple[np.ndarray, dict],
                   frames: tuple[list, int], diagonal: float) -> VisibleSplit:
    known, left_out = frames
    whole = V.split_chamfer(whole_a, gt_whole.points, seen[0], diagonal)
    parts = {link: V.split_chamfer(a, b.points, seen[1][link], diagonal) for link, (a, b) in samples.items()}
    clean = finite_or_none
    return VisibleSplit(clean(whole["visible"][0]), clean(whole["hidden"][0]),
                        clean({k: v["visible"][0] for k, v in parts.items()}),
                        clean({k: v["hidden"][0] for k, v in parts.items()}),
                        clean(whole["visible"][1]), clean(whole["hidden"][1]), float(seen[0].mean()), len(known), left_out)
