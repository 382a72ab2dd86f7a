"""``siam train segmenter``: fit the segmentation network on pairs from ``siam generate``.

The flow fed to the network during training is the true flow made to look like the estimator's:
the moving part's motion is perturbed by a small random rigid error and a few of its points are
set still, as the rigid-motion-aware estimator does near part boundaries. Clouds are rotated about
the vertical at random. Score-head training starts once proposals are meaningful.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from tqdm import tqdm

from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.geometry import rotation_about
from siam.outputs import after_init_recipe, dataset_config, generate_flags, write_json
from siam.perceive.segment import (
    PointUNet,
    Segmenter,
    SegmenterConfig,
    cluster_proposals,
    focal_loss,
    lovasz_softmax,
    offset_loss,
)

MIN_INSTANCE_POINTS = 20  # as evaluate.truth: smaller visible parts are not instances


@dataclass(frozen=True)
class TrainConfig:
    """``siam train segmenter``."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"batch", "iterations", "lr", "threads"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"score_start"})

    data: Path
    """Folder written by ``siam generate`` (pairs.npz)."""
    out: Path = Path("runs/weights/segmenter.pt")
    """Weights file to write (and its recipe, ``<out>.json``); use it with ``siam model --segment.weights``.
    The shipped weights are replaced only when named here, with ``--overwrite``."""
    overwrite: bool = False
    """Replace an existing weights file (and its recipe)."""
    iterations: int = 2400
    """Optimiser steps."""
    batch: int = 8
    """Pairs per step."""
    lr: float = 2e-3
    """Peak learning rate (AdamW, one-cycle schedule)."""
    score_start: float = 0.3
    """Fraction of iterations after which the score head trains."""
    threads: int = 2
    """CPU threads torch may use."""
    seed: int = 0
    """Seeds the initial weights, the batches and the augmentation."""
    init: Path | None = None
    """Start from these weights (fine-tuning) instead of random ones; the recipe then chains the
    command that made them."""

    def __post_init__(self) -> None:
        check_config(self)


def _load_pairs(folder: Path) -> dict[str, np.ndarray]:
    path = Path(folder) / "pairs.npz"
    if not path.is_file():
        raise InvalidInputError(f"{path}: training pairs do not exist (write them with `siam generate`)")
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    for key in ("points", "flow", "labels", "semantic"):
        if key not in data:
            raise InvalidInputError(f"{path}: field {key!r} is missing")
    return data


def _instances(labels: np.ndarray, semantic: np.ndarray) -> list[np.ndarray]:
    out = []
    for part in np.unique(labels[semantic > 0]):
        m = labels == part
        if m.sum() >= MIN_INSTANCE_POINTS:
            out.append(m)
    return out


def _augment(points: np.ndarray, flow: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Estimator-like flow errors and a random rotation about the vertical (also returned)."""
    moving = np.linalg.norm(flow, axis=1) > 1e-6
    flow = flow.copy()
    if moving.any():
        c = points[moving].mean(axis=0)
        R = rotation_about(rng.normal(size=3), np.radians(rng.normal(0, 1.0)))
        t = rng.normal(0, 0.002, 3)
        p = points[moving]
        flow[moving] += (p - c) @ R.T + c + t - p
        still = moving & (rng.random(len(points)) < 0.04)
        flow[still] = 0.0
    R = rotation_about(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))
    return points @ R.T, flow @ R.T, R


def train_segmenter(cfg: TrainConfig) -> Path:
    """Train, then write weights (with the command that reproduces them) to ``cfg.out``."""
    out = _checked_out(cfg)
    data = _load_pairs(cfg.data)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    seg_cfg = SegmenterConfig()
    net = PointUNet(seg_cfg)
    if cfg.init is not None:
        net = Segmenter.load(Path(cfg.init)).net_.train()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.iterations, pct_start=0.1)
    instances, offsets = _targets(data)
    t0 = time.time()
    log = _fit(net, seg_cfg, opt, sched, data, instances, offsets, cfg, rng)
    _save(net, seg_cfg, cfg, out, len(data["points"]))
    _write_recipe(cfg, out, len(data["points"]), time.time() - t0, log)
    return out


def _checked_out(cfg: TrainConfig) -> Path:
    """``cfg.out``, once it is known not to replace anything it should not."""
    out = Path(cfg.out)
    existing = [p for p in (out, out.with_suffix(".json")) if p.exists()]
    if existing and not cfg.overwrite:
        raise InvalidInputError(f"--out {out}: {existing[0]} exists; pass --overwrite to replace it")
    if any(p.is_dir() for p in existing):
        raise InvalidInputError(f"--out {out}: expected a weights file, got a folder")
    return out


def _targets(data: dict[str, np.ndarray]) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """Per pair: the instance masks, and every instance point's offset to its instance centre."""
    n = len(data["points"])
    instances = [_instances(data["labels"][i], data["semantic"][i]) for i in range(n)]
    offsets = np.zeros_like(data["points"], dtype=np.float32)
    for i in range(n):
        for m in instances[i]:
            offsets[i][m] = data["points"][i][m].mean(axis=0) - data["points"][i][m]
    return instances, offsets


def _fit(net: PointUNet, seg_cfg: SegmenterConfig, opt, sched, data: dict[str, np.ndarray], instances, offsets,
         cfg: TrainConfig, rng: np.random.Generator) -> list[dict]:
    """The training loop: ``cfg.iterations`` optimiser steps; the losses logged every 20 steps."""
    n = len(data["points"])
    log = []
    bar = tqdm(range(cfg.iterations), desc="train segmenter", unit="it")
    for it in bar:
        idx = rng.choice(n, cfg.batch, replace=False)
        xyz, fl, off = _batch(data, offsets, idx, rng)
        with_score = it >= cfg.score_start * cfg.iterations
        losses = _losses(net, seg_cfg, xyz, fl, off, data["semantic"][idx], [instances[i] for i in idx], with_score)
        _step(net, opt, sched, losses)
        if it % 20 == 0:
            entry = {"it": it, "semantic": losses[0].item(), "offset": losses[1].item(),
                     "score": losses[2].item() if len(losses) > 2 else None}
            log.append(entry)
            bar.set_postfix(sem=f"{entry['semantic']:.3f}", off=f"{entry['offset']:.3f}")
    return log


def _batch(data: dict[str, np.ndarray], offsets: np.ndarray, idx: np.ndarray,
           rng: np.random.Generator) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """The augmented points, flows and instance offsets of the pairs ``idx`` (rotated alike)."""
    xyz, fl, off = [], [], []
    for i in idx:
        p, f, R = _augment(data["points"][i].astype(np.float64), data["flow"][i].astype(np.float64), rng)
        xyz.append(p)
        fl.append(f)
        off.append(offsets[i] @ R.T)
    return xyz, fl, off


def _losses(net: PointUNet, seg_cfg: SegmenterConfig, xyz, fl, off, semantic: np.ndarray, instances,
            with_score: bool) -> list[torch.Tensor]:
    """Semantic and offset losses of one batch, and the score loss when it trains and there are proposals."""
    xyz_t = torch.as_tensor(np.stack(xyz), dtype=torch.float32)
    fl_t = torch.as_tensor(np.stack(fl), dtype=torch.float32)
    off_t = torch.as_tensor(np.stack(off), dtype=torch.float32)
    sem_t = torch.as_tensor(semantic.astype(np.int64))
    feats, logits, pred_off = net(xyz_t, fl_t)
    l_sem = focal_loss(logits, sem_t) + lovasz_softmax(logits, sem_t)
    l_off = offset_loss(pred_off, off_t, sem_t > 0)
    losses = [l_sem, l_off]
    if with_score:
        l_score = _score_loss(net, seg_cfg, xyz, fl, feats, logits, pred_off, instances)
        if l_score is not None:
            losses.append(l_score)
    return losses


def _score_loss(net: PointUNet, seg_cfg: SegmenterConfig, xyz, fl, feats, logits, pred_off,
                instances) -> torch.Tensor | None:
    """Score head against each proposal's best IoU with a true instance (None without proposals)."""
    scores, targets = [], []
    sem_pred = logits.argmax(dim=2).numpy()
    for b, truth in enumerate(instances):
        groups = cluster_proposals(xyz[b], fl[b], sem_pred[b], pred_off[b].detach().numpy().astype(np.float64),
                                   seg_cfg.proposals)
        if not groups:
            continue
        masks = np.stack([g[0] for g in groups])
        ious = [max([(m & g).sum() / (m | g).sum() for g in truth], default=0.0) for m in masks]
        scores.append(net.score_proposals(feats[b], torch.as_tensor(masks)))
        targets.append(torch.as_tensor(ious, dtype=torch.float32))
    if not scores:
        return None
    return torch.nn.functional.binary_cross_entropy(torch.cat(scores), torch.cat(targets))


def _step(net: PointUNet, opt, sched, losses: list[torch.Tensor]) -> None:
    """One optimiser step on the uncertainty-weighted sum of the losses."""
    # Eq. 4: sum_i L_i / (2 sigma_i^2) + log sigma_i, with s_i = log sigma_i learned.
    s = net.log_sigma
    total = sum(0.5 * torch.exp(-2 * s[k]) * loss + s[k] for k, loss in enumerate(losses))
    opt.zero_grad()
    total.backward()
    opt.step()
    sched.step()


def _save(net: PointUNet, seg_cfg: SegmenterConfig, cfg: TrainConfig, out: Path, n: int) -> None:
    """Write the trained network (in eval mode) to ``out``, through a temporary file."""
    seg = Segmenter(seg_cfg)
    seg.net_ = net.eval()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    seg.save(tmp, {"train": {k: str(v) for k, v in asdict(cfg).items()}, "pairs": n})
    tmp.replace(out)


def _write_recipe(cfg: TrainConfig, out: Path, n: int, seconds: float, log: list[dict]) -> None:
    """``<out>.json``: the command that reproduces the weights (from the data's own config, and
    the recipe of ``--init`` weights before it), the data's config and the loss log."""
    data_doc = dataset_config(cfg.data)
    data_cfg = (data_doc or {}).get("config", {})
    flags = generate_flags(data_cfg)
    generate = f"siam generate --split {data_cfg.get('split', 'train')} --n {n}{' ' + flags if flags else ''} --out {cfg.data}"
    command = (f"{generate} && siam train segmenter --data {cfg.data} --out {cfg.out} --iterations {cfg.iterations} "
               f"--batch {cfg.batch} --lr {cfg.lr} --seed {cfg.seed}" + (f" --init {cfg.init}" if cfg.init else "")
               + (" --overwrite" if cfg.overwrite else ""))
    write_json(out.with_suffix(".json"), {
        "command": after_init_recipe(command, cfg.init), "pairs": n,
        "data_config": data_doc,
        "init": str(cfg.init) if cfg.init else None,
        "iterations": cfg.iterations, "train_seconds": round(seconds, 1),
        "threads": cfg.threads, "log": log,
    })
