"""``siam train prior``: fit the interaction prior on views from ``siam generate --split prior``.

Each sample is one pre-interaction view's object cloud with per-point targets read from the
simulator when the data was made: movable or not, graspability, joint type, and the direction the
point moves when its part opens. Normals are estimated from the cloud exactly as at run time;
clouds (with their camera, normals and directions) are turned about the vertical at random, and
their colours changed (brightness, grey, channel order): the objects people have are not painted
like the generated ones. A share of the objects (every view of them) is held out and scored as the
proposer uses the network: is the best-scored point facing the camera on a movable part.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from scipy.stats import rankdata
from torch.nn import functional as F
from tqdm import tqdm

from siam.act.prior import Prior, PriorNet, PriorNetConfig, estimate_normals, prior_features
from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.geometry import rotation_about
from siam.outputs import after_init_recipe, dataset_config, generate_flags, write_json

FIELDS = ("points", "colors", "eye", "movable", "grasp", "jtype", "direction")


@dataclass(frozen=True)
class PriorTrainConfig:
    """``siam train prior``."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"batch", "iterations", "lr", "threads"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"val_share"})

    data: tuple[Path, ...]
    """Folders written by ``siam generate --split prior`` (views.npz), one or more: their views are
    trained on together (their objects must differ)."""
    out: Path = Path("runs/weights/prior.pt")
    """Weights file to write (and its recipe, ``<out>.json``); the shipped weights are replaced only
    when named here, with ``--overwrite``."""
    overwrite: bool = False
    """Replace an existing weights file (and its recipe)."""
    iterations: int = 1500
    """Optimiser steps."""
    batch: int = 8
    """Views per step."""
    lr: float = 2e-3
    """Peak learning rate (AdamW, one-cycle schedule)."""
    threads: int = 2
    """CPU threads torch may use."""
    seed: int = 0
    """Seeds the initial weights, the batches and the augmentation."""
    val_share: float = 0.1
    """Share of the objects held out of training (all their views; chosen by seed) and scored every
    ``--val-every`` steps; 0 trains on every view."""
    val_every: int = 250
    """Steps between two scores of the held-out views (0: only at the end)."""
    init: Path | None = None
    """Start from these weights (fine-tuning) instead of random ones; the recipe then chains the
    command that made them."""

    def __post_init__(self) -> None:
        if isinstance(self.data, (str, Path)):  # one folder, from Python
            object.__setattr__(self, "data", (Path(self.data),))
        check_config(self)
        if not self.data:
            raise InvalidInputError("--data: expected at least one folder written by `siam generate --split prior`")
        if self.val_every < 0:
            raise InvalidInputError(f"--val-every: expected >= 0, got {self.val_every}")


def load_views(folder: Path) -> dict[str, np.ndarray]:
    """The views of a prior dataset, with the run-time normals added."""
    path = Path(folder) / "views.npz"
    if not path.is_file():
        raise InvalidInputError(f"{path}: prior training views do not exist (write them with "
                                "`siam generate --split prior`)")
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    for key in FIELDS:
        if key not in data:
            raise InvalidInputError(f"{path}: field {key!r} is missing")
    if data["colors"].dtype == np.uint8:  # stored as 8-bit RGB; the network reads colours in [0, 1]
        data["colors"] = data["colors"].astype(np.float32) / 255.0
    points = data["points"].astype(np.float64)
    data["normals"] = np.stack([estimate_normals(p, e) for p, e in zip(points, data["eye"].astype(np.float64))])
    return data


def load_datasets(folders: tuple[Path, ...]) -> dict[str, np.ndarray]:
    """The views of one or more prior datasets, concatenated; two that share an object (a seed)
    are an error, since a held-out object would then be trained on (checked before any view is
    read in full)."""
    seeds = [_seeds(f) for f in folders]
    for i, a in enumerate(seeds):
        for f, b in zip(folders[i + 1:], seeds[i + 1:]):
            shared = np.intersect1d(a, b)
            if shared.size:
                raise InvalidInputError(f"--data: {folders[i]} and {f} share {shared.size} objects (seeds "
                                        f"{shared.min()}-{shared.max()}); expected datasets of different objects "
                                        "(`siam generate --first-object`)")
    parts = [load_views(f) for f in folders]
    keys = set.intersection(*(set(p) for p in parts))
    return {k: np.concatenate([p[k] for p in parts]) for k in sorted(keys)}


def _seeds(folder: Path) -> np.ndarray:
    """The object seeds of a dataset's views (none when it records none)."""
    path = Path(folder) / "views.npz"
    if not path.is_file():
        return np.zeros(0, np.int64)  # load_views names the missing file
    with np.load(path) as z:
        return z["seed"] if "seed" in z.files else np.zeros(0, np.int64)


def split_objects(seeds: np.ndarray, share: float) -> np.ndarray:
    """Views held out (True): every view of about ``share`` of the objects, chosen by seed."""
    if share <= 0:
        return np.zeros(len(seeds), bool)
    objects = np.unique(seeds)
    held = np.random.default_rng(1234).permutation(objects)[: max(1, int(round(share * len(objects))))]
    return np.isin(seeds, held)


def _recolour(colors: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Brightness and tint jitter; a fifth of the views grey, a fifth with their channels reordered."""
    c = colors * rng.uniform(0.7, 1.3) + rng.normal(0, 0.04, 3)
    u = rng.random()
    if u < 0.2:
        c = np.repeat(c.mean(axis=1, keepdims=True), 3, axis=1)
    elif u < 0.4:
        c = c[:, rng.permutation(3)]
    return np.clip(c, 0, 1)


def _augment(data: dict[str, np.ndarray], i: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """One view turned about the vertical through its centre, recoloured: (x, f, direction)."""
    R = rotation_about(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))
    p = data["points"][i].astype(np.float64)
    c = p.mean(axis=0) * np.array([1.0, 1.0, 0.0])
    turn = lambda v: v @ R.T  # noqa: E731
    points = turn(p - c) + c
    eye = turn(data["eye"][i].astype(np.float64) - c) + c
    colors = _recolour(data["colors"][i].astype(np.float64), rng)
    x, f = prior_features(points, colors, turn(data["normals"][i]), eye, 0.0)
    return x, f, turn(data["direction"][i].astype(np.float64))


def _auc(positive: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve (the chance a positive scores above a negative); NaN for one class."""
    n1 = int(positive.sum())
    n0 = len(positive) - n1
    if n1 == 0 or n0 == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[positive].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


@torch.no_grad()
def validate(prior: Prior, data: dict[str, np.ndarray], idx: np.ndarray, facing_cos: float = 0.3) -> dict[str, float]:
    """Scores of held-out views, as the proposer reads the network: mean movable AUC, and the share
    of views (with a movable part in them) whose best movable x graspable point facing the camera
    lies on a movable part."""
    aucs, hits = [], []
    for i in idx:
        points, eye = data["points"][i].astype(np.float64), data["eye"][i].astype(np.float64)
        out = prior.predict(points, data["colors"][i].astype(np.float64), data["normals"][i], eye, 0.0)
        movable = data["movable"][i] > 0
        aucs.append(_auc(movable, out.movable))
        to_eye = eye[None] - points
        to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True).clip(1e-9)
        facing = np.einsum("ni,ni->n", data["normals"][i], to_eye) > facing_cos
        if movable[facing].any():
            score = np.where(facing, out.movable * out.grasp, -1.0)
            hits.append(bool(movable[int(np.argmax(score))]))
    return {"val_movable_auc": round(float(np.nanmean(aucs)), 4) if aucs else float("nan"),
            "val_top_on_movable": round(float(np.mean(hits)), 4) if hits else float("nan"), "val_views": len(idx)}


def prior_losses(net: PriorNet, data: dict[str, np.ndarray], idx: np.ndarray, rng: np.random.Generator
                 ) -> dict[str, torch.Tensor]:
    """Movable (BCE), graspability (BCE on soft targets), joint type (CE) and direction (1 - cos,
    on movable points) of one batch."""
    x, f, d = zip(*(_augment(data, i, rng) for i in idx))
    out = net(torch.as_tensor(np.stack(x)), torch.as_tensor(np.stack(f)))
    movable = torch.as_tensor(data["movable"][idx].astype(np.float32))
    grasp = torch.as_tensor(data["grasp"][idx].astype(np.float32))
    jtype = torch.as_tensor(data["jtype"][idx].astype(np.int64))
    direction = torch.as_tensor(np.stack(d), dtype=torch.float32)
    cos = (out["direction"] * direction).sum(dim=-1)
    on = movable > 0.5
    return {"movable": F.binary_cross_entropy_with_logits(out["movable"], movable),
            "grasp": F.binary_cross_entropy_with_logits(out["grasp"], grasp, pos_weight=torch.tensor(4.0)),
            "type": F.cross_entropy(out["type"].reshape(-1, 3), jtype.reshape(-1)),
            "direction": (1 - cos[on]).mean() if on.any() else cos.sum() * 0}


def train_prior(cfg: PriorTrainConfig) -> Path:
    """Train, then write weights (with the command that reproduces them, the loss log and the
    held-out scores) to ``cfg.out``."""
    out = Path(cfg.out)
    existing = [p for p in (out, out.with_suffix(".json")) if p.exists()]
    if existing and not cfg.overwrite:
        raise InvalidInputError(f"--out {out}: {existing[0]} exists; pass --overwrite to replace it")
    data = load_datasets(cfg.data)
    held = split_objects(data["seed"], cfg.val_share) if "seed" in data else np.zeros(len(data["points"]), bool)
    train_idx, val_idx = np.nonzero(~held)[0], np.nonzero(held)[0]
    if len(train_idx) < cfg.batch:
        raise InvalidInputError(f"--data {' '.join(map(str, cfg.data))}: {len(train_idx)} training views after holding out --val-share "
                                f"{cfg.val_share}; expected at least --batch {cfg.batch}")
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    prior = Prior.load(Path(cfg.init)) if cfg.init is not None else Prior(PriorNetConfig())
    net = prior.net_.train()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.iterations, pct_start=0.1)
    t0, log, scores = time.time(), [], []
    bar = tqdm(range(cfg.iterations), desc="train prior", unit="it")
    for it in bar:
        losses = prior_losses(net, data, rng.choice(train_idx, cfg.batch, replace=False), rng)
        total = losses["movable"] + 2 * losses["grasp"] + losses["type"] + losses["direction"]
        opt.zero_grad()
        total.backward()
        opt.step()
        sched.step()
        if it % 20 == 0:
            log.append({"it": it, **{k: round(v.item(), 5) for k, v in losses.items()}})
            bar.set_postfix(mov=f"{log[-1]['movable']:.3f}", gr=f"{log[-1]['grasp']:.3f}")
        if len(val_idx) and cfg.val_every and (it + 1) % cfg.val_every == 0 and it + 1 < cfg.iterations:
            scores.append({"it": it + 1, **_score(prior, net, data, val_idx[:VAL_VIEWS_DURING])})
            bar.write(f"held out, step {it + 1}: {scores[-1]}")
    prior.net_ = net.eval()
    if len(val_idx):
        scores.append({"it": cfg.iterations, **validate(prior, data, val_idx)})
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    prior.save(tmp, {"train": {k: str(v) for k, v in asdict(cfg).items()}, "views": int(len(train_idx))})
    tmp.replace(out)
    _write_recipe(cfg, out, len(train_idx), time.time() - t0, log, scores)
    return out


VAL_VIEWS_DURING = 150  # held-out views scored during training (all of them at the end)


def _score(prior: Prior, net: PriorNet, data: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, float]:
    """Held-out scores in the middle of training (``net`` is ``prior.net_``; back in training mode after)."""
    net.eval()
    try:
        return validate(prior, data, idx)
    finally:
        net.train()


def _write_recipe(cfg: PriorTrainConfig, out: Path, n: int, seconds: float, log: list[dict],
                  held_out: list[dict]) -> None:
    """``<out>.json``: the command that reproduces the weights, the data's config, the loss log and
    the held-out scores."""
    docs = [dataset_config(folder) for folder in cfg.data]
    generate = " && ".join(_generate_command(folder, doc, n if len(cfg.data) == 1 else None)
                           for folder, doc in zip(cfg.data, docs))
    command = (f"{generate} && siam train prior --data {' '.join(map(str, cfg.data))} --out {cfg.out} "
               f"--iterations {cfg.iterations} --batch {cfg.batch} --lr {cfg.lr} --seed {cfg.seed} "
               f"--val-share {cfg.val_share}" + (f" --init {cfg.init}" if cfg.init else "")
               + (" --overwrite" if cfg.overwrite else ""))
    write_json(out.with_suffix(".json"), {"command": after_init_recipe(command, cfg.init), "views": n,
                                          "data_config": docs[0] if len(docs) == 1 else docs,
                                          "iterations": cfg.iterations, "train_seconds": round(seconds, 1),
                                          "threads": cfg.threads, "log": log, "held_out": held_out})


def _generate_command(folder: Path, doc: dict | None, n_views: int | None) -> str:
    """The ``siam generate`` command that made the dataset in ``folder``."""
    data_cfg = (doc or {}).get("config", {})
    flags = generate_flags({"size": "real", **data_cfg})
    n = data_cfg.get("n", n_views if n_views is not None else "N")
    return f"siam generate --split prior --n {n}{' ' + flags if flags else ''} --out {folder}"
