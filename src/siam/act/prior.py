"""The interaction prior: from the single pre-interaction view, where a part moves, where to
grasp it and which way it goes.

Input per point of the object cloud (FPS order, world frame, z up): normalised coordinates, colour,
a surface normal estimated from the cloud and turned towards the camera, the direction to the
camera, the height above the floor and the cloud's size (metres: a 2 cm handle on a 2 m
refrigerator is not a 2 cm bump on a 20 cm box). Output per point: movable-part logit,
graspability logit, joint-type logits (static / revolute / prismatic) and the direction the point
moves when the part opens. Nothing here reads ground truth or imports the simulator: a real
robot's frame gives the same input.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import nn
from torch.nn import functional as F

from siam.errors import InvalidInputError
from siam.pointnet import UNetTrunk
from siam.registration import pca_normals

PRIOR_CLASSES = ("static", "revolute", "prismatic")
IN_CHANNELS = 14  # xyz 3, rgb 3, normal 3, to-camera 3, height 1, size 1
NORMAL_NEIGHBOURS = 16


@dataclass(frozen=True)
class PriorNetConfig:
    """Network size (fixed by the trained weights)."""

    width: int = 32
    """Channels at the finest level (doubling per level)."""
    k: int = 16
    """Neighbours per point in each edge convolution."""


def estimate_normals(points: np.ndarray, eye: np.ndarray, k: int = NORMAL_NEIGHBOURS) -> np.ndarray:
    """Unit normals of a cloud from the PCA of each point's ``k`` neighbours, turned towards ``eye``."""
    normals = pca_normals(points, cKDTree(points), k, eye)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-9)


def prior_features(points: np.ndarray, colors: np.ndarray, normals: np.ndarray, eye: np.ndarray,
                   floor_z: float) -> tuple[np.ndarray, np.ndarray]:
    """(normalised xyz N x 3, features N x ``IN_CHANNELS``) of one cloud."""
    center = points.mean(axis=0)
    scale = max(float(np.linalg.norm(points - center, axis=1).max()), 1e-3)
    x = (points - center) / scale
    to_eye = eye[None] - points
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True).clip(1e-9)
    height = (points[:, 2:3] - floor_z)
    size = np.full((len(points), 1), scale)
    f = np.concatenate([x, colors - 0.5, normals, to_eye, height, size], axis=1)
    return x.astype(np.float32), f.astype(np.float32)


class PriorNet(UNetTrunk):
    """Point features → movable logit, graspability logit, type logits, opening direction."""

    def __init__(self, cfg: PriorNetConfig = PriorNetConfig()) -> None:
        super().__init__(IN_CHANNELS, cfg.width, cfg.k)
        self.cfg = cfg
        w0 = cfg.width
        self.heads = nn.Sequential(nn.Linear(w0, w0), nn.GELU(), nn.Linear(w0, 2 + len(PRIOR_CLASSES) + 3))

    def forward(self, x: torch.Tensor, f: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.heads(self.trunk(x, f))
        return {"movable": out[..., 0], "grasp": out[..., 1], "type": out[..., 2:5],
                "direction": F.normalize(out[..., 5:8], dim=-1, eps=1e-6)}


@dataclass(frozen=True)
class PriorOutput:
    """Per-point predictions of one cloud (numpy)."""

    movable: np.ndarray  # N, probability
    grasp: np.ndarray  # N, probability
    joint_type: np.ndarray  # N x 3, probabilities (static, revolute, prismatic)
    direction: np.ndarray  # N x 3, unit


class Prior:
    """The trained interaction prior: load, run on one cloud."""

    def __init__(self, cfg: PriorNetConfig = PriorNetConfig()) -> None:
        self.cfg = cfg
        self.net_ = PriorNet(cfg).eval()

    @classmethod
    def load(cls, path: Path) -> Prior:
        path = Path(path)
        if not path.is_file():
            raise InvalidInputError(f"{path}: prior weights do not exist (train them with `siam train prior`)")
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            prior = cls(PriorNetConfig(**json.loads(blob["config"])))
            prior.net_.load_state_dict(blob["state"])
        except (KeyError, RuntimeError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise InvalidInputError(f"{path}: not interaction-prior weights ({type(exc).__name__}: {exc})") from exc
        prior.net_.eval()
        return prior

    def save(self, path: Path, extra: dict | None = None) -> None:
        torch.save({"config": json.dumps(asdict(self.cfg)), "state": self.net_.state_dict(),
                    "extra": json.dumps(extra or {})}, path)

    @torch.no_grad()
    def predict(self, points: np.ndarray, colors: np.ndarray, normals: np.ndarray, eye: np.ndarray,
                floor_z: float) -> PriorOutput:
        x, f = prior_features(points, colors, normals, eye, floor_z)
        out = self.net_(torch.as_tensor(x)[None], torch.as_tensor(f)[None])
        return PriorOutput(movable=torch.sigmoid(out["movable"][0]).numpy().astype(np.float64),
                           grasp=torch.sigmoid(out["grasp"][0]).numpy().astype(np.float64),
                           joint_type=torch.softmax(out["type"][0], dim=-1).numpy().astype(np.float64),
                           direction=out["direction"][0].numpy().astype(np.float64))
