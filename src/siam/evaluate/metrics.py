"""Every evaluation metric, defined once (DESIGN.md, "Metrics"). Inputs are metres and radians.

Definitions:

- Axis angle error: the angle between two directions, ``min(θ, 180° − θ)`` in degrees, so an axis
  and its negation agree. The cosine is clipped into [-1, 1] before ``arccos``.
- Axis distance error (revolute joints): the distance in metres between two 3D lines; when the
  lines are parallel, the distance of a point of the second line from the first.
- Joint state error: ``|Δθ − Δθ*|`` in degrees (revolute) or ``|Δd − Δd*|`` in metres
  (prismatic), after flipping the sign of the prediction when its axis opposes the ground truth.
- Mask IoU: ``|A ∩ B| / |A ∪ B|`` of two boolean masks; 0 when the union is empty.
- Part segmentation AP: instance average precision at a mask-IoU threshold (AP50 at 0.5), per
  class, pooled over a set of objects (ScanNet / PASCAL VOC style): predictions ranked by score,
  each greedily matched to the best unmatched ground-truth instance of its class in its object,
  AP the area under the all-point-interpolated precision envelope (VOC 2010+); the mean is over
  the classes that have ground truth.
- Scene flow: EPE3D, the mean L2 error in metres, and Acc@0.05 / Acc@0.1, the fraction of points
  whose error is below the threshold in metres *or* relative to the true flow's length
  (FlowNet3D convention).
- Chamfer distance: the mean nearest-neighbour L2 distance in each direction, averaged over the
  two directions, in millimetres. Labelled variant for comparison with other papers: both sets
  divided by the ground-truth bounding-box diagonal, mean *squared* nearest-neighbour distance in
  each direction, summed over the two directions, times 1000.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
from scipy.spatial import cKDTree

from siam.errors import ContractError, format_problems

# The two axis metrics are defined with the geometry every stage shares; they are this module's
# metrics all the same (the benchmark reports them from here).
from siam.geometry import axis_angle_error_deg, line_distance, unit_vector  # noqa: F401
from siam.types import JointType

Prediction = tuple[np.ndarray, Hashable, float]  # (mask N bool, class, score)
GroundTruthInstance = tuple[np.ndarray, Hashable]  # (mask N bool, class)


def _points(name: str, v: np.ndarray) -> np.ndarray:
    """``v`` as a non-empty N x 3 float64 array."""
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ContractError(f"{name}: expected a non-empty N x 3 array, got shape {v.shape}")
    return v


# --- joints -----------------------------------------------------------------------------------


def joint_state_error(
    joint_type: JointType,
    pred_axis: np.ndarray,
    pred_delta: float,
    gt_axis: np.ndarray,
    gt_delta: float,
) -> float:
    """Joint state error ``|Δ − Δ*|`` after aligning the predicted axis with the ground truth.

    A state change about ``-axis`` is the negated change about ``axis``, so the prediction's sign
    flips when its axis points against the ground truth.

    Args:
        joint_type: REVOLUTE (deltas in radians) or PRISMATIC (deltas in metres).
        pred_axis: predicted axis (3, need not be unit).
        pred_delta: predicted state change along ``pred_axis``.
        gt_axis: ground-truth axis (3, need not be unit).
        gt_delta: ground-truth state change along ``gt_axis``.

    Returns:
        The error in degrees (revolute) or metres (prismatic).

    Raises:
        ContractError: ``joint_type`` is not a JointType.
    """
    if not isinstance(joint_type, JointType):
        raise ContractError(f"joint_type: expected a JointType, got {joint_type!r}")
    aligned = -pred_delta if unit_vector("pred_axis", pred_axis) @ unit_vector("gt_axis", gt_axis) < 0 else pred_delta
    error = abs(float(aligned) - float(gt_delta))
    return float(np.degrees(error)) if joint_type is JointType.REVOLUTE else error


# --- segmentation -----------------------------------------------------------------------------


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks of the same shape; 0.0 for an empty union.

    Raises:
        ContractError: a mask is not boolean, or the shapes differ.
    """
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != bool or b.dtype != bool:
        raise ContractError(f"mask_iou: expected bool masks, got {a.dtype} and {b.dtype}")
    if a.shape != b.shape:
        raise ContractError(f"mask_iou: expected masks of one shape, got {a.shape} and {b.shape}")
    union = int(np.count_nonzero(a | b))
    return int(np.count_nonzero(a & b)) / union if union else 0.0


def _check_ap_inputs(
    predictions: Sequence[Sequence[Prediction]], ground_truths: Sequence[Sequence[GroundTruthInstance]]
) -> None:
    """Collect every shape problem of the AP inputs and raise them together."""
    if len(predictions) != len(ground_truths):
        raise ContractError(
            f"average_precision: expected one ground-truth list per object ({len(predictions)}), "
            f"got {len(ground_truths)}"
        )
    problems = []
    for i, (preds, gts) in enumerate(zip(predictions, ground_truths)):
        named = [(f"ground truth {j}", gt[0]) for j, gt in enumerate(gts)]
        named += [(f"prediction {j}", pred[0]) for j, pred in enumerate(preds)]
        if not named:
            continue
        first_name, first = named[0]
        for name, mask in named:
            if not isinstance(mask, np.ndarray) or mask.dtype != bool or mask.ndim != 1:
                got = f"{mask.dtype} shape {mask.shape}" if isinstance(mask, np.ndarray) else type(mask).__name__
                problems.append(f"object {i}, {name}: expected a 1-D bool mask, got {got}")
            elif mask.shape != first.shape:
                problems.append(
                    f"object {i}, {name}: expected the mask shape of {first_name} {first.shape}, got {mask.shape}"
                )
    if problems:
        raise ContractError(format_problems("average_precision", problems))


def _voc_ap(recall: np.ndarray, precision: np.ndarray) -> float:
    """Area under the all-point-interpolated precision envelope (PASCAL VOC 2010+)."""
    recall = np.concatenate([[0.0], recall, [1.0]])
    precision = np.concatenate([[0.0], precision, [0.0]])
    # The envelope: at each recall, the best precision reached at that recall or beyond.
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.flatnonzero(recall[1:] != recall[:-1])
    return float(np.sum((recall[steps + 1] - recall[steps]) * precision[steps + 1]))


def _class_ap(
    cls: Hashable,
    predictions: Sequence[Sequence[Prediction]],
    ground_truths: Sequence[Sequence[GroundTruthInstance]],
    iou_threshold: float,
) -> float:
    """AP of one class pooled over all objects; NaN without ground truth, 0 without predictions."""
    gt_masks = [[mask for mask, c in gts if c == cls] for gts in ground_truths]
    n_gt = sum(len(masks) for masks in gt_masks)
    if n_gt == 0:
        return float("nan")
    candidates = [
        (score, obj, mask) for obj, preds in enumerate(predictions) for mask, c, score in preds if c == cls
    ]
    if not candidates:
        return 0.0
    candidates.sort(key=lambda candidate: -candidate[0])  # stable: ties keep their input order
    matched = [np.zeros(len(masks), dtype=bool) for masks in gt_masks]
    is_tp = np.zeros(len(candidates), dtype=bool)
    for k, (_, obj, mask) in enumerate(candidates):
        ious = np.array([mask_iou(mask, gt) for gt in gt_masks[obj]])
        ious[matched[obj]] = -1.0  # a ground-truth instance is found at most once
        if len(ious) and ious.max() >= iou_threshold:
            matched[obj][int(np.argmax(ious))] = True
            is_tp[k] = True
    n_tp = np.cumsum(is_tp)
    n_fp = np.cumsum(~is_tp)
    return _voc_ap(n_tp / n_gt, n_tp / (n_tp + n_fp))


def average_precision(
    predictions: Sequence[Sequence[Prediction]],
    ground_truths: Sequence[Sequence[GroundTruthInstance]],
    iou_threshold: float = 0.5,
    classes: Sequence[Hashable] | None = None,
) -> dict:
    """Instance-segmentation AP per class, pooled over a set of objects (ScanNet / VOC style).

    Per class, the predictions of every object are ranked by score (stable for ties); each is a
    true positive when the unmatched ground-truth instance of its class in its object with the
    highest IoU reaches ``iou_threshold`` (that instance is then matched), else a false positive.
    AP is the area under the all-point-interpolated precision envelope of the resulting
    precision/recall curve.

    Args:
        predictions: one list per object of ``(mask, cls, score)``; masks are 1-D bool arrays.
        ground_truths: one list per object (same length) of ``(mask, cls)``; all masks of one
            object share their length N.
        iou_threshold: the mask IoU a match needs (0.5 gives AP50).
        classes: the classes to report; by default every class seen in either input, in order of
            first appearance (ground truth first).

    Returns:
        ``{"per_class": {cls: ap}, "mean": float}``. A class without ground truth gets NaN and is
        left out of the mean; a class with ground truth but no predictions gets 0. The mean is NaN
        when no class has ground truth.

    Raises:
        ContractError: the two lists differ in length, or the masks of one object are not 1-D bool
            arrays of one shape.
    """
    _check_ap_inputs(predictions, ground_truths)
    if classes is None:
        seen = [c for gts in ground_truths for _, c in gts] + [c for preds in predictions for _, c, _ in preds]
        classes = list(dict.fromkeys(seen))
    per_class = {cls: _class_ap(cls, predictions, ground_truths, iou_threshold) for cls in classes}
    scored = [ap for ap in per_class.values() if not np.isnan(ap)]
    return {"per_class": per_class, "mean": float(np.mean(scored)) if scored else float("nan")}


# --- scene flow -------------------------------------------------------------------------------


def flow_metrics(pred: np.ndarray, true: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """EPE3D and accuracy of a predicted scene flow over the points in ``mask``.

    Acc follows the FlowNet3D convention: a point counts when its error is below the threshold
    either absolutely (metres) or relative to the length of its true flow.

    Args:
        pred: predicted flow (N x 3, metres).
        true: true flow (N x 3, metres).
        mask: N bool, the points to evaluate; all points when None.

    Returns:
        ``{"epe3d_m": mean L2 error, "acc_0.05": fraction, "acc_0.1": fraction, "n": points}``;
        the values are NaN and ``n`` is 0 when the mask selects nothing.

    Raises:
        ContractError: the shapes disagree.
    """
    pred = np.asarray(pred, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    if pred.ndim != 2 or pred.shape[1] != 3 or pred.shape != true.shape:
        raise ContractError(f"flow_metrics: expected pred and true of one N x 3 shape, got {pred.shape} and {true.shape}")
    if mask is None:
        mask = np.ones(len(pred), dtype=bool)
    elif mask.shape != (len(pred),) or mask.dtype != bool:
        raise ContractError(f"flow_metrics: expected a bool mask of shape ({len(pred)},), got {mask.dtype} {mask.shape}")
    n = int(np.count_nonzero(mask))
    if n == 0:
        return {"epe3d_m": float("nan"), "acc_0.05": float("nan"), "acc_0.1": float("nan"), "n": 0}
    errors = np.linalg.norm(pred[mask] - true[mask], axis=1)
    lengths = np.linalg.norm(true[mask], axis=1)
    # A point that should not move has no relative error; only the absolute test can accept it.
    relative = np.divide(errors, lengths, out=np.full(n, np.inf), where=lengths > 0)
    metrics = {"epe3d_m": float(errors.mean())}
    for threshold in (0.05, 0.1):
        metrics[f"acc_{threshold}"] = float(np.mean((errors < threshold) | (relative < threshold)))
    metrics["n"] = n
    return metrics


# --- reconstruction ---------------------------------------------------------------------------


def _nearest_distances(points_from: np.ndarray, points_to: np.ndarray) -> np.ndarray:
    """For each point of ``points_from``, the L2 distance to its nearest neighbour in ``points_to``."""
    distances, _ = cKDTree(points_to).query(points_from)
    return distances


def chamfer_distance_mm(points_a: np.ndarray, points_b: np.ndarray) -> float:
    """Chamfer distance in millimetres: mean nearest-neighbour L2 distance, averaged both ways.

    ``(mean_a min_b |a - b| + mean_b min_a |a - b|) / 2 * 1000`` for point sets in metres (the
    object's metric frame), e.g. 10,000 surface samples per mesh.

    Args:
        points_a: N x 3, metres.
        points_b: M x 3, metres.
    """
    a, b = _points("points_a", points_a), _points("points_b", points_b)
    return float((_nearest_distances(a, b).mean() + _nearest_distances(b, a).mean()) / 2.0 * 1000.0)


def distances_to_mesh(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """For each point, the L2 distance to the nearest point of the triangle mesh's surface (metres).

    Exact (a bounding-volume hierarchy over the faces), so unlike a distance to the mesh's surface
    samples it has no floor set by how densely the mesh was sampled.

    Raises:
        ContractError: the mesh has no face.
    """
    import open3d as o3d

    p = _points("points", points)
    v = np.asarray(vertices, np.float32).reshape(-1, 3)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if not len(f):
        raise ContractError("faces: expected a mesh with at least one face, got none")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(p.astype(np.float32))).numpy().astype(np.float64)


def surface_chamfer_mm(points_a: np.ndarray, mesh_a: tuple[np.ndarray, np.ndarray], points_b: np.ndarray,
                       mesh_b: tuple[np.ndarray, np.ndarray]) -> float:
    """Surface Chamfer distance in millimetres: each mesh's surface samples against the other
    mesh's exact surface, mean L2 distance, averaged both ways.

    ``(mean_a d(a, B) + mean_b d(b, A)) / 2 * 1000``. The sample-to-sample
    :func:`chamfer_distance_mm` cannot fall below about half the samples' spacing: 10,000 samples
    of a 0.8 m cabinet lie about 2.6 cm apart, and two sample sets of the very same mesh are
    12 mm apart by it. This variant is 0 for a perfect model at any size.

    Args:
        points_a: N x 3 samples of mesh A (metres).
        mesh_a: (vertices V x 3, faces F x 3) of A.
        points_b, mesh_b: the same for B.
    """
    return float((distances_to_mesh(points_a, *mesh_b).mean() + distances_to_mesh(points_b, *mesh_a).mean())
                 / 2.0 * 1000.0)


def chamfer_l2_unit_x1000(points_a: np.ndarray, points_b: np.ndarray, diagonal: float) -> float:
    """Squared-L2 Chamfer ×1000 on unit-diagonal scale, the convention other papers report.

    Both sets are divided by ``diagonal``; the result is
    ``(mean_a min_b |a - b|² + mean_b min_a |a - b|²) * 1000``, summed (not averaged) over the two
    directions. Label it as this variant wherever it is reported.

    Args:
        points_a: N x 3, metres.
        points_b: M x 3, metres.
        diagonal: the ground-truth object's bounding-box diagonal, metres.

    Raises:
        ContractError: ``diagonal`` is not a positive finite length.
    """
    if not (np.isfinite(diagonal) and diagonal > 0):
        raise ContractError(f"diagonal: expected a positive bounding-box diagonal, got {diagonal!r}")
    a = _points("points_a", points_a) / diagonal
    b = _points("points_b", points_b) / diagonal
    return float((np.mean(_nearest_distances(a, b) ** 2) + np.mean(_nearest_distances(b, a) ** 2)) * 1000.0)
