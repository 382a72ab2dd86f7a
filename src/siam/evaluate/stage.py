"""The evaluate stage: scores of a model against the capture's ground truth. Nothing in the
pipeline depends on a score; they are written to ``metrics.json`` and pooled by the benchmark."""

from __future__ import annotations

from dataclasses import replace

from siam.artifacts import KinematicModel, Perception, Reconstruction, part_links
from siam.evaluate.appearance import ModelRenders, appearance
from siam.evaluate.report import ObjectEval, evaluate_object, evaluate_shape
from siam.evaluate.scores import ConsistencyScore
from siam.evaluate.visibility import frames_with_states
from siam.truth import true_flow
from siam.types import Capture, GroundTruth


def run(perception: Perception, kinematics: KinematicModel, reconstruction: Reconstruction | None, gt: GroundTruth,
        timing_s: dict[str, float], failed_checks: list[str], capture: Capture | None = None,
        renders: ModelRenders | None = None) -> ObjectEval:
    """Segmentation, joint, flow and (with a reconstruction) shape scores of one model.

    Args:
        timing_s: the stage times, recorded with the scores.
        failed_checks: the names of the self-checks the model failed.
        capture: its frames (with their ground-truth labels) split the shape scores into the
            surface they saw and the rest.
        renders: the URDF written from the model, rendered from the capture's pre and post
            cameras (``siam.evaluate.appearance.render_model``), for the appearance score (with
            ``capture``).
    """
    labels = perception.point_labels
    flow_true = true_flow(perception.points, labels, gt)
    evaluation = evaluate_object(labels, gt, kinematics.proposals, kinematics.moving, kinematics.joints,
                                 perception.flow, flow_true, timing_s)
    shape = None
    if reconstruction is not None:
        links = part_links(reconstruction)
        meshes = {name: reconstruction.parts[k] for name, k in links.items()}
        frames = None if capture is None else frames_with_states(gt, capture.pre, capture.post, capture.views,
                                                                capture.looks)
        shape = evaluate_shape(meshes, reconstruction.whole, links, labels, kinematics.part_labels, gt, frames=frames)
    looks = None if renders is None or capture is None else appearance(renders, capture.pre, capture.post)
    metrics = replace(evaluation.metrics, shape=shape, consistency=ConsistencyScore(not failed_checks, failed_checks),
                      appearance=looks)
    return replace(evaluation, metrics=metrics)
