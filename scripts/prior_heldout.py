"""Held-out scores of interaction-prior weights on a ``siam generate --split prior`` folder, as
``siam train prior`` computes them at the end of training, for weights trained elsewhere (to
compare two sets of weights on the same views), optionally averaged over turns about the vertical.

    .venv/bin/python scripts/prior_heldout.py WEIGHTS [--data data/prior] [--turns 1] [--views 600]

Prints the movable-part AUC, the share of views whose best movable x graspable point facing the
camera lies on a movable part, and the same as the proposer reads it (the minimum over each
point's 8 neighbours, at least 0.5).
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial import cKDTree

from siam.act.prior import Prior
from siam.act.train import _auc, load_views, split_objects
from siam.geometry import rotation_about


def _predict(prior: Prior, data: dict, i: int, turns: int) -> tuple[np.ndarray, np.ndarray]:
    p, eye = data["points"][i].astype(np.float64), data["eye"][i].astype(np.float64)
    normals, colors = data["normals"][i].astype(np.float64), data["colors"][i].astype(np.float64)
    c = p.mean(axis=0) * np.array([1.0, 1.0, 0.0])
    movable, grasp = np.zeros(len(p)), np.zeros(len(p))
    for k in range(turns):
        R = rotation_about(np.array([0.0, 0.0, 1.0]), 2 * np.pi * k / turns)
        out = prior.predict((p - c) @ R.T + c, colors, normals @ R.T, (eye - c) @ R.T + c, 0.0)
        movable += out.movable / turns
        grasp += out.grasp / turns
    return movable, grasp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("weights")
    ap.add_argument("--data", default="data/prior")
    ap.add_argument("--turns", type=int, default=1)
    ap.add_argument("--views", type=int, default=600)
    ap.add_argument("--val-share", type=float, default=0.1)
    args = ap.parse_args()
    prior, data = Prior.load(args.weights), load_views(args.data)
    idx = np.nonzero(split_objects(data["seed"], args.val_share))[0][: args.views]
    aucs, top, top_inner = [], [], []
    for i in idx:
        movable, grasp = _predict(prior, data, i, args.turns)
        truth = data["movable"][i] > 0
        aucs.append(_auc(truth, movable))
        p, eye = data["points"][i], data["eye"][i]
        to_eye = eye[None] - p
        to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
        facing = np.einsum("ni,ni->n", data["normals"][i], to_eye) > 0.3
        if not truth[facing].any():
            continue
        top.append(bool(truth[int(np.argmax(np.where(facing, movable * grasp, -1.0)))]))
        _, nb = cKDTree(p).query(p, k=8)
        inner = movable[nb].min(axis=1)
        score = np.where(facing & (inner >= 0.5), inner * grasp, -1.0)
        top_inner.append(bool(truth[int(np.argmax(score))]) if score.max() > 0 else False)
    print(f"{args.weights}: turns {args.turns}, movable AUC {np.nanmean(aucs):.4f}, best point on a movable part "
          f"{np.mean(top):.4f}, as the proposer reads it {np.mean(top_inner):.4f}, {len(top)} views")


if __name__ == "__main__":
    main()
