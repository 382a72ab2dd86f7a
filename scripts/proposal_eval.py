"""How often the proposer's first candidates lie on a movable part, on views of objects no
training or benchmark run used (all ten categories, real size, seeds from 3,000,000), drawn the
way ``siam generate --split prior`` draws them (any side, 0-50 degrees up, depth noise on).
Ground truth only scores: each candidate is looked up in the frame's label image after the
proposer, which sees the frame without labels, has chosen it.

    .venv/bin/python scripts/proposal_eval.py [--objects 4] [--views 3] [--weights PRIOR.pt]

Prints, per split (seen / unseen categories) and per category: the views with a candidate,
the share whose first candidate is on a movable part, the share with one among the first three,
and the proposal time (median / max, s).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from siam.act import ProposeConfig, Proposer
from siam.errors import SiamError
from siam.generate import _place_camera, _prior_camera, _sensor
from siam.objects.asset import write_urdf
from siam.objects.registry import SEEN, UNSEEN, generate
from siam.perceive.cloud import CloudConfig, object_cloud
from siam.sim.render import FrameRenderer
from siam.sim.scene import build_scene, free_object_pose
from siam.types import CameraIntrinsics

SEED_BASE = 3_000_000


def _frames(category: str, seed: int, n_views: int, workdir: Path) -> list:
    """Pre frames (with labels) of one real-size object from ``n_views`` drawn cameras."""
    rng = np.random.default_rng([seed, 5])
    asset = generate(category, seed, size="real")
    urdf = write_urdf(asset, workdir / f"{category}_{seed}")
    T_world_object = free_object_pose(asset.extent, rng)
    scene = build_scene(T_world_object, CameraIntrinsics.realsense_like(640, 480), urdf=urdf, object_name=asset.name,
                        robot="fixed")
    m, d = scene.model, scene.data
    m.geom_rgba[np.isin(m.geom_bodyid, list(scene.arm.bodies)), 3] = 0.0  # no arm in the view
    for j in scene.part_joint.values():
        name = m.joint(j).name.removeprefix("object/")
        if name in asset.initial_state:
            d.qpos[m.jnt_qposadr[j]] = asset.initial_state[name]
    mujoco.mj_forward(m, d)
    renderer, sensor = FrameRenderer(scene), _sensor("structured", rng)
    try:
        frames = []
        for _ in range(n_views):
            _place_camera(scene, _prior_camera(scene, T_world_object, rng))
            frames.append(renderer.render(0.0, rng, sensor))
        return frames
    finally:
        renderer.close()


def _score(proposer: Proposer, frame) -> tuple[list[int] | None, float]:
    """The labels under the first three candidates (None: no candidate), and the time (s)."""
    t0 = time.perf_counter()
    try:
        obj = object_cloud(replace(frame, labels=None), CloudConfig(), "pre frame")
        candidates = proposer.candidates(obj.sampled, obj.dense, frame.T_world_cam, np.random.default_rng(0))
    except SiamError:
        return None, time.perf_counter() - t0
    elapsed = time.perf_counter() - t0
    truth = object_cloud(frame, CloudConfig(), "pre frame").dense
    tree = cKDTree(truth.points)
    return [int(truth.labels[tree.query(c.point)[1]]) for c in candidates[:3]], elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", type=int, default=4, help="objects per category")
    ap.add_argument("--views", type=int, default=3, help="views per object")
    ap.add_argument("--weights", type=Path, nargs="+", default=[ProposeConfig().weights],
                    help="interaction-prior weights to compare on the same views")
    args = ap.parse_args()
    proposers = {str(w): Proposer("learned", ProposeConfig(weights=w)) for w in args.weights}
    results = {w: {"seen": [], "unseen": []} for w in proposers}
    with tempfile.TemporaryDirectory(prefix="siam-proposal-eval-") as tmp:
        for category in (*SEEN, *UNSEEN):
            split = "seen" if category in SEEN else "unseen"
            for k in range(args.objects):
                for frame in _frames(category, SEED_BASE + k, args.views, Path(tmp)):
                    for s, proposer in proposers.items():
                        results[s][split].append(_score(proposer, frame))
                        results[s].setdefault(category, []).append(results[s][split][-1])
    for s, by_split in results.items():
        for split, rows in by_split.items():
            had = [labels for labels, _ in rows if labels]
            times = [t for _, t in rows]
            first = np.mean([labels[0] > 0 for labels in had]) if had else float("nan")
            any3 = np.mean([any(v > 0 for v in labels) for labels in had]) if had else float("nan")
            print(f"{s} {split}: {len(had)} of {len(rows)} views with a candidate; first on a movable part "
                  f"{first:.3f}, one of the first three {any3:.3f}; time median {np.median(times):.2f} s, "
                  f"max {max(times):.2f} s")


if __name__ == "__main__":
    main()
