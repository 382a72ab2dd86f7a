"""How often the learned proposer's tries reach a movable part within one view, on captures a
simulated robot wrote: per capture, propose on its pre frame (labels stripped), "try" the first
candidate (the label image says whether it lies on a movable part), and when it does not, count it a
grasp found rigid and propose again with it ruled out (with the 0.5 movable-part threshold dropped
once nothing likely is left, as the robot does), up to three tries. The robot's other moves (looking
from other sides) are not simulated: this scores the proposer and its rigid-face rule alone.

    .venv/bin/python scripts/retry_eval.py [--tries 3] [--weights PRIOR.pt] CAPTURES_DIR [CAPTURES_DIR ...]

Each CAPTURES_DIR holds capture folders (a benchmark's ``captures/``). Prints, per folder, how
many captures reach a movable part on the first try and within the tries, and the prior's mean
movable-part AUC over the points facing the camera (how well it ranks movable above static in
the view, 0.5 is chance); writes the try on which each did (0: none) to ``--out`` as JSON.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from siam.act import ProposeConfig, Proposer
from siam.act.prior import estimate_normals
from siam.act.train import _auc
from siam.capture import read_capture
from siam.errors import SiamError
from siam.perceive.cloud import CloudConfig, object_cloud
from siam.pipeline import propose_on_frame
from siam.types import RGBDFrame


def movable_auc(proposer: Proposer, pre: RGBDFrame, truth) -> float:
    """The prior's movable-part AUC over the sampled points of ``pre`` facing the camera (``truth``:
    its labelled dense cloud; NaN: one class only)."""
    cloud = object_cloud(replace(pre, labels=None), CloudConfig(), "pre frame").sampled
    movable = truth.labels[cKDTree(truth.points).query(cloud.points)[1]] > 0
    eye = pre.T_world_cam[:3, 3]
    normals = estimate_normals(cloud.points, eye)
    to_eye = eye[None] - cloud.points
    facing = np.einsum("ni,ni->n", normals, to_eye / np.linalg.norm(to_eye, axis=1, keepdims=True)) > 0.3
    out = proposer.prior.predict(cloud.points, cloud.colors, normals, eye, 0.0)
    return _auc(movable[facing], out.movable[facing])


def first_movable_try(proposer: Proposer, pre: RGBDFrame, truth, tries: int) -> int:
    """The try (1, 2, ...) whose first candidate on ``pre`` lies on a movable part of ``truth`` (its
    labelled dense cloud); 0 when none does."""
    tree = cKDTree(truth.points)
    rng, rigid = np.random.default_rng(0), []
    for k in range(tries):
        try:
            grasps = propose_on_frame(proposer, pre, CloudConfig(), rng, tuple(rigid))
        except SiamError:
            if k == 0:
                return 0
            try:
                grasps = propose_on_frame(proposer.with_config(min_movable=0.0), pre, CloudConfig(), rng, tuple(rigid))
            except SiamError:
                return 0
        if truth.labels[tree.query(grasps[0].point)[1]] > 0:
            return k + 1
        rigid.append(grasps[0].point)
    return 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", type=Path, nargs="+", help="folders of capture folders")
    ap.add_argument("--tries", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="write each capture's try here (JSON)")
    ap.add_argument("--weights", type=Path, default=None, help="interaction-prior weights (default: the shipped ones)")
    args = ap.parse_args()
    proposer = Proposer("learned", ProposeConfig(weights=args.weights) if args.weights else ProposeConfig())
    found: dict[str, dict[str, int]] = {}
    for folder in args.folders:
        rows, aucs = {}, []
        for c in sorted(folder.iterdir()):
            if not (c / "capture.json").is_file():
                continue
            pre = read_capture(c, with_labels=True).pre
            truth = object_cloud(pre, CloudConfig(), "pre frame").dense
            rows[c.name] = first_movable_try(proposer, pre, truth, args.tries)
            aucs.append(movable_auc(proposer, pre, truth))
        found[str(folder)] = rows
        hits = np.array(list(rows.values()))
        print(f"{folder}: {len(hits)} captures; a movable part on the first try {int((hits == 1).sum())}, "
              f"within {args.tries} tries {int((hits > 0).sum())}; movable AUC in view {np.nanmean(aucs):.3f}",
              flush=True)
    if args.out is not None:
        args.out.write_text(json.dumps(found, indent=1))


if __name__ == "__main__":
    main()
