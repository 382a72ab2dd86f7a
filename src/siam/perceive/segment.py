"""Motion-geometry-guided part segmentation (paper Eq. 1-4): network, losses, clustering.

Backbone: a pure-PyTorch point U-Net on xyz + scene flow (no RGB). Its levels are prefixes of
the farthest-point-sampled cloud (2048 → 512 → 128 → 32 points: every FPS prefix is an FPS sample),
each level aggregates its 16 nearest neighbours with an edge MLP and max-pooling, and the decoder
interpolates back with skip connections. spconv's CPU build needs a patched backward here; the
point U-Net trains on two cores without patches, which is why it was chosen.

Heads: semantic (static / revolute / prismatic; focal + Lovász-Softmax), offset to the instance
centre (L1 + cosine, Eq. 2), and a proposal score (BCE on IoU, Eq. 3); the three losses are
balanced by learned uncertainties (Kendall et al., Eq. 4). Proposals: points shifted by their
offsets are grouped by ball query among the same predicted label, keeping neighbours within 40°
of flow direction and 0.02 m of flow length (the paper's thresholds).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from scipy.spatial import Delaunay, QhullError, cKDTree
from torch import nn
from torch.nn import functional as F

from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.geometry import fit_plane, median_spacing, pair_components
from siam.pointnet import UNetTrunk
from siam.registration import pca_normals
from siam.types import JointType, PartProposals, SceneFlow

CLASSES = ("static", "revolute", "prismatic")
CLASS_TYPES = {1: JointType.REVOLUTE, 2: JointType.PRISMATIC}
ARCHITECTURE = ("width", "k")  # SegmenterConfig fields the trained weights depend on
FLOW_SCALE = 10.0  # flow enters the network in decimetres: O(1) for motions of centimetres


@dataclass(frozen=True)
class ProposalConfig:
    """How the network's per-point output is grouped into part proposals (not learned; chosen on
    the validation split, docs/benchmarks.md)."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"ball_radius", "ball_spacing", "max_flow_angle_deg",
                                                    "min_proposal_points"})

    ball_radius: float = 0.02
    """Ball-query radius on offset-shifted points, metres (best of 1.25-3 cm on data/val)."""
    ball_spacing: float = 1.5
    """The ball radius is at least this many times the cloud's median point spacing: a full-size
    object's 2,048 points lie 3-4 cm apart, a tabletop one's about 1 cm (the flow-length
    threshold grows with it)."""
    max_flow_angle_deg: float = 40.0
    """Neighbours whose flow turns more than this (degrees) are not grouped (paper: 40)."""
    max_flow_length_diff: float = 0.02
    """Neighbours whose flow length differs more than this (m) are not grouped (paper: 0.02)."""
    min_flow_for_angle: float = 0.01
    """The direction test applies only where both flows are longer than this (m)."""
    min_motion: float = 0.005
    """Points moving more than this (m) are never labelled static."""
    min_proposal_points: int = 20
    """Smaller clusters (points) are dropped."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class SegmenterConfig:
    """Network size (fixed by the trained weights) and proposal clustering."""

    width: int = 32
    """Channels at the finest level (doubling per level)."""
    k: int = 16
    """Neighbours per point in each edge convolution."""
    proposals: ProposalConfig = ProposalConfig()
    """How per-point predictions are grouped into proposals."""


class PointUNet(UNetTrunk):
    """xyz + flow → per-point features, semantic logits and offsets; proposal scores."""

    def __init__(self, cfg: SegmenterConfig = SegmenterConfig()) -> None:
        super().__init__(7, cfg.width, cfg.k)
        self.cfg = cfg
        w0 = cfg.width
        self.semantic = nn.Sequential(nn.Linear(w0, w0), nn.GELU(), nn.Linear(w0, len(CLASSES)))
        self.offset = nn.Sequential(nn.Linear(w0, w0), nn.GELU(), nn.Linear(w0, 3))
        self.score = nn.Sequential(nn.Linear(2 * w0 + 1, w0), nn.GELU(), nn.Linear(w0, 1))
        self.log_sigma = nn.Parameter(torch.zeros(3))  # Eq. 4: semantic, offset, score

    @staticmethod
    def features(xyz: torch.Tensor, flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Normalised coordinates (centred, unit scale) and input features; also the scale."""
        center = xyz.mean(dim=1, keepdim=True)
        scale = (xyz - center).norm(dim=2).max(dim=1).values.clamp_min(1e-3)[:, None, None]
        x = (xyz - center) / scale
        f = flow * FLOW_SCALE
        return x, torch.cat([x, f, f.norm(dim=2, keepdim=True)], dim=2), scale

    def forward(self, xyz: torch.Tensor, flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """xyz, flow: B x N x 3 (N = 2048, FPS order). Returns features, logits, offsets (m)."""
        x, f, scale = self.features(xyz, flow)
        up = self.trunk(x, f)
        return up, self.semantic(up), self.offset(up) * scale

    def score_proposals(self, feats: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        """Scores in [0, 1] of K proposals (K x N bool masks) over one cloud's N x C features."""
        m = masks.float()
        count = m.sum(dim=1, keepdim=True).clamp_min(1)
        mean = (m @ feats) / count
        mx = torch.where(masks[:, :, None], feats[None], torch.full_like(feats[None], -1e4)).max(dim=1).values
        size = torch.log(count) / np.log(2048)
        return torch.sigmoid(self.score(torch.cat([mean, mx, size], dim=1)))[:, 0]


# --- losses ---------------------------------------------------------------------------------


def focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    logp = F.log_softmax(logits, dim=-1)
    logp_t = logp.gather(-1, target[..., None])[..., 0]
    return (-(1 - logp_t.exp()) ** gamma * logp_t).mean()


def _lovasz_grad(gt_sorted: torch.Tensor) -> torch.Tensor:
    gts = gt_sorted.sum()
    inter = gts - gt_sorted.cumsum(0)
    union = gts + (1 - gt_sorted).cumsum(0)
    jac = 1.0 - inter / union
    jac[1:] = jac[1:] - jac[:-1]
    return jac


def lovasz_softmax(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Lovász-Softmax (paper Eq. 1) over the classes present, on flattened points."""
    p = F.softmax(logits.reshape(-1, logits.shape[-1]), dim=1)
    t = target.reshape(-1)
    losses = []
    for c in range(p.shape[1]):
        fg = (t == c).float()
        if fg.sum() == 0:
            continue
        err = (fg - p[:, c]).abs()
        err_sorted, perm = torch.sort(err, descending=True)
        losses.append(torch.dot(err_sorted, _lovasz_grad(fg[perm])))
    return torch.stack(losses).mean()


def offset_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Eq. 2: L1 plus (1 - cosine) over the points of movable instances (offsets in metres)."""
    if valid.sum() == 0:
        return pred.sum() * 0
    p, t = pred[valid], target[valid]
    l1 = (p - t).abs().sum(dim=1) * FLOW_SCALE  # decimetres, O(1) like the other losses
    cos = 1 - F.cosine_similarity(p, t, dim=1, eps=1e-6)
    return (l1 + cos).mean()


# --- clustering -----------------------------------------------------------------------------


def _ball_radius(points: np.ndarray, cfg: ProposalConfig) -> float:
    """The clustering ball: ``cfg.ball_radius``, or ``cfg.ball_spacing`` times the cloud's median
    point spacing where that is larger."""
    spacing = median_spacing(points) if len(points) > 1 else 0.0
    return max(cfg.ball_radius, cfg.ball_spacing * spacing)


def cluster_proposals(points: np.ndarray, flow: np.ndarray, semantic: np.ndarray, offsets: np.ndarray,
                      cfg: ProposalConfig) -> list[tuple[np.ndarray, int]]:
    """Ball query on offset-shifted points within each movable class, filtered by flow agreement;
    the ball grows with the cloud's point spacing (``cfg.ball_spacing``).

    Returns:
        ``(mask, class index)`` of every connected group of at least ``cfg.min_proposal_points``.
    """
    out = []
    shifted = points + offsets
    radius = _ball_radius(points, cfg)
    length_diff = cfg.max_flow_length_diff * radius / cfg.ball_radius
    f_len = np.linalg.norm(flow, axis=1)
    cos_max = np.cos(np.radians(cfg.max_flow_angle_deg))
    for c in CLASS_TYPES:
        idx = np.nonzero(semantic == c)[0]
        if len(idx) < cfg.min_proposal_points:
            continue
        pairs = cKDTree(shifted[idx]).query_pairs(radius, output_type="ndarray")
        if len(pairs):
            a, b = idx[pairs[:, 0]], idx[pairs[:, 1]]
            keep = np.abs(f_len[a] - f_len[b]) <= length_diff
            both = (f_len[a] > cfg.min_flow_for_angle) & (f_len[b] > cfg.min_flow_for_angle)
            cos = np.einsum("ij,ij->i", flow[a], flow[b]) / np.maximum(f_len[a] * f_len[b], 1e-12)
            keep &= ~both | (cos >= cos_max)
            pairs = pairs[keep]
        comp = pair_components(len(idx), pairs[:, 0], pairs[:, 1])
        for k in range(comp.max() + 1):
            members = idx[comp == k]
            if len(members) >= cfg.min_proposal_points:
                mask = np.zeros(len(points), bool)
                mask[members] = True
                out.append((mask, c))
    return out


# --- the learned component ------------------------------------------------------------------


class Segmenter:
    """Trained segmentation network plus clustering (scikit-learn style: state ends in ``_``)."""

    def __init__(self, cfg: SegmenterConfig = SegmenterConfig()) -> None:
        self.cfg = cfg
        self.net_: PointUNet | None = None

    @classmethod
    def load(cls, path: Path, proposals: ProposalConfig = ProposalConfig()) -> Segmenter:
        """Load weights written by :meth:`save`; ``proposals`` groups their output."""
        path = Path(path)
        if not path.exists():
            raise InvalidInputError(f"--segment.weights {path}: segmenter weights do not exist "
                                    "(train with `siam train segmenter`)")
        if not path.is_file():
            raise InvalidInputError(f"--segment.weights {path}: expected a weights file, got a folder")
        try:
            # weights_only: a weights file is data; it may not run code when it is read.
            state = torch.load(path, map_location="cpu", weights_only=True)
            # The weights fix the architecture; the clustering thresholds are not learned.
            seg = cls(SegmenterConfig(**{k: state["config"][k] for k in ARCHITECTURE}, proposals=proposals))
            seg.net_ = PointUNet(seg.cfg)
            seg.net_.load_state_dict(state["weights"])
        except Exception as exc:  # torch raises pickle, zip, key and size errors for foreign files
            first_line = str(exc).splitlines()[0][:200] if str(exc) else ""
            raise InvalidInputError(f"--segment.weights {path}: expected segmenter weights written by `siam train "
                                    f"segmenter`, got a file that does not load as such ({type(exc).__name__}: "
                                    f"{first_line})") from exc
        seg.net_.eval()
        return seg

    def save(self, path: Path, extra: dict | None = None) -> None:
        self._check()
        torch.save({"config": asdict(self.cfg), "weights": self.net_.state_dict(), **(extra or {})}, path)

    def _check(self) -> None:
        if self.net_ is None:
            raise RuntimeError("Segmenter: call fit() or Segmenter.load() before predict()")

    @torch.no_grad()
    def predict(self, flow: SceneFlow) -> tuple[PartProposals, np.ndarray]:
        """Part proposals over ``flow.points`` (FPS order) and the per-point semantic class."""
        self._check()
        xyz = torch.as_tensor(flow.points, dtype=torch.float32)[None]
        fl = torch.as_tensor(flow.flow, dtype=torch.float32)[None]
        feats, logits, offsets = self.net_(xyz, fl)
        semantic = logits[0].argmax(dim=1).numpy()
        # A point that moved is not static, whatever its shape says: it takes the likelier
        # movable class (this carries the network to parts whose motion it has not seen).
        moved = np.linalg.norm(flow.flow, axis=1) > self.cfg.proposals.min_motion
        movable = logits[0][:, 1:].argmax(dim=1).numpy() + 1
        semantic = np.where(moved & (semantic == 0), movable, semantic)
        groups = cluster_proposals(flow.points, flow.flow, semantic, offsets[0].numpy().astype(np.float64),
                                    self.cfg.proposals)
        if not groups:
            return PartProposals(np.zeros((0, len(flow.points)), bool), [], np.zeros(0)), semantic
        masks = np.stack([g[0] for g in groups])
        scores = self.net_.score_proposals(feats[0], torch.as_tensor(masks)).numpy().astype(np.float64)
        return PartProposals(masks, [CLASS_TYPES[g[1]] for g in groups], scores), semantic

    @torch.no_grad()
    def score(self, flow: SceneFlow, masks: np.ndarray) -> np.ndarray:
        """The network's scores in [0, 1] of K proposals (K x N bool masks over ``flow.points``)."""
        self._check()
        feats, _, _ = self.net_(torch.as_tensor(flow.points, dtype=torch.float32)[None],
                                torch.as_tensor(flow.flow, dtype=torch.float32)[None])
        return self.net_.score_proposals(feats[0], torch.as_tensor(masks)).numpy().astype(np.float64)


def split_by_motion(proposals: PartProposals, moving: np.ndarray, min_points: int, min_share: float = 0.25) -> PartProposals:
    """Split proposals that mix points which followed different motions (``moving``: N bool,
    followed the observed motion or not; or N int, which motion each point followed, 0 none):
    one rigid part cannot do both (two adjacent fronts grouped as one, one of them pulled; two
    doors that turned opposite ways).

    A side is split off only when it holds at least ``min_points`` points and ``min_share`` of
    the proposal, so that a door keeps the few still points along its hinge; smaller sides stay
    with the largest.
    """
    motion = np.asarray(moving).astype(np.int64)
    masks, semantic, scores = [], [], []
    for m, sem, score in zip(proposals.masks, proposals.semantic, proposals.scores):
        sides = [m & (motion == k) for k in np.unique(motion[m])]
        big = [side for side in sides if side.sum() >= min_points and side.sum() >= min_share * m.sum()]
        if len(big) < 2:
            big = [m]
        else:
            largest = int(np.argmax([side.sum() for side in big]))
            big[largest] = big[largest] | (m & ~np.any(big, axis=0))
        masks += big
        semantic += [sem] * len(big)
        scores += [score] * len(big)
    if not masks:
        return proposals
    return PartProposals(np.stack(masks), semantic, np.asarray(scores, float))


def motion_groups(proposals: PartProposals, points: np.ndarray, moving: np.ndarray, semantic: np.ndarray,
                  cfg: ProposalConfig, min_share: float = 0.5) -> list[tuple[np.ndarray, JointType]]:
    """Connected groups of points that followed the observed motion and that no proposal holds
    (``moving``: N bool, or N int: which motion each point followed, 0 none; a group follows one).

    The network can miss a part the robot moved (its offsets pointing at a neighbour's centre
    scatter the part's points into groups too small to keep), yet points that moved together are
    a part: that is the motion half of motion-and-geometry segmentation. A proposal holds its
    points when at least ``min_share`` of them moved. Points are connected within the clustering
    ball (``cfg``); a group needs ``cfg.min_proposal_points``. Its type is the movable class most
    of its points have in ``semantic`` (kinematic induction decides it from the motion anyway).

    Returns:
        ``(mask, joint type)`` of each group.
    """
    motion = np.asarray(moving).astype(np.int64)
    moving = motion > 0
    held = np.zeros(len(points), bool)
    for m in proposals.masks:
        if m.any() and moving[m].mean() >= min_share:
            held |= m
    idx = np.nonzero(moving & ~held)[0]
    if len(idx) < cfg.min_proposal_points:
        return []
    pairs = cKDTree(points[idx]).query_pairs(_ball_radius(points, cfg), output_type="ndarray")
    pairs = pairs[motion[idx][pairs[:, 0]] == motion[idx][pairs[:, 1]]]  # points that moved alike
    comp = pair_components(len(idx), pairs[:, 0], pairs[:, 1])
    out = []
    for k in np.unique(comp):
        members = idx[comp == k]
        if len(members) >= cfg.min_proposal_points:
            mask = np.zeros(len(points), bool)
            mask[members] = True
            votes = {c: int((semantic[members] == c).sum()) for c in CLASS_TYPES}
            out.append((mask, CLASS_TYPES[max(votes, key=votes.get)]))
    return out



@dataclass(frozen=True)
class FragmentsConfig:
    """When two proposals that did not move are fragments of one flat front."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"plane_tolerance", "normal_deg", "link_spacings", "max_flatness",
                                                    "min_points", "on_plane_share"})

    plane_tolerance: float = 0.015
    """A point lies on a proposal's plane when within this (m) of it ..."""
    normal_deg: float = 15.0
    """... and its normal within this (degrees) of the plane's (two planes: their normals too)."""
    on_plane_share: float = 0.8
    """The other fragment lies on the plane with at least this share of its points."""
    link_spacings: float = 1.5
    """Points on the plane no farther apart than this many median point spacings are linked."""
    max_flatness: float = 0.01
    """Only proposals this flat are fragments: the RMS distance (m) of their points from their plane."""
    min_points: int = 20
    """Only proposals with this many points are fragments."""
    normal_neighbours: int = 16
    """Points per local normal estimate."""

    def __post_init__(self) -> None:
        check_config(self)


def join_front_fragments(proposals: PartProposals, points: np.ndarray, moving: np.ndarray,
                         cfg: FragmentsConfig = FragmentsConfig()) -> PartProposals:
    """Proposals that did not move (``moving``: N bool or int, 0 none) and are fragments of one
    flat front, joined into one with the unclaimed points between them.

    The network sees a front that nothing moved only by its shape, and on a large flat one (a
    refrigerator's other door, 0.7 x 1.7 m) it gives fragments, a third of the door each, with
    points no proposal holds between them. Two flat proposals on one plane that are linked along
    it through such points inside their joint outline (convex, in the plane; a step, a crease or
    a gap breaks the link; two fronts that abut, which the network told apart, have none) are
    one: the union and those points, the larger one's type, the higher score.
    A proposal alone never grows (a drawer front flush with a table's apron would run on).
    """
    motion = np.asarray(moving).astype(np.int64) > 0
    masks = [m.copy() for m in proposals.masks]
    semantic, scores = list(proposals.semantic), list(proposals.scores)
    tree = cKDTree(points)
    spacing = median_spacing(points, tree)
    normals = pca_normals(points, tree, cfg.normal_neighbours)
    pairs = tree.query_pairs(cfg.link_spacings * spacing, output_type="ndarray")
    free = ~np.any(masks, axis=0) & ~motion if masks else ~motion
    while (join := _fragment_pair(masks, motion, points, normals, pairs, free, cfg)) is not None:
        a, b, between = join
        if masks[b].sum() > masks[a].sum():
            semantic[a] = semantic[b]
        masks[a], scores[a] = masks[a] | masks[b] | between, max(scores[a], scores[b])
        free &= ~between
        del masks[b], semantic[b], scores[b]
    if len(masks) == len(proposals.masks):
        return proposals
    return PartProposals(np.stack(masks), semantic, np.asarray(scores, float))


def _fragment_pair(masks: list[np.ndarray], motion: np.ndarray, points: np.ndarray, normals: np.ndarray,
                   pairs: np.ndarray, free: np.ndarray, cfg: FragmentsConfig) -> tuple[int, int, np.ndarray] | None:
    """The first two fragments of one front, and the free points between them (see
    :func:`join_front_fragments`); None when there are none."""
    cos = np.cos(np.radians(cfg.normal_deg))
    planes = {i: fit_plane(points[m]) for i, m in enumerate(masks)
              if m.sum() >= cfg.min_points and motion[m].mean() < 0.5}
    flat = [i for i, (_, _, rms) in planes.items() if rms <= cfg.max_flatness]
    for a in flat:
        centre, axes, _ = planes[a]
        on = (np.abs((points - centre) @ axes[2]) < cfg.plane_tolerance) & (np.abs(normals @ axes[2]) > cos)
        for b in flat:
            if b == a or abs(planes[b][1][2] @ axes[2]) < cos or on[masks[b]].mean() < cfg.on_plane_share:
                continue
            uv = (points - centre) @ axes[:2].T
            try:
                outline = Delaunay(uv[masks[a] | masks[b]])
            except QhullError:  # the two lie on one line in the plane: no outline to fill
                continue
            between = (outline.find_simplex(uv) >= 0) & on & free
            if _linked_through(masks[a], masks[b], between | masks[a] | masks[b], pairs):
                return a, b, between
    return None


def _linked_through(a: np.ndarray, b: np.ndarray, allowed: np.ndarray, pairs: np.ndarray) -> bool:
    """Whether ``a`` and ``b`` (N bool) are connected through ``allowed`` points along ``pairs``,
    not counting links straight from one to the other."""
    i, j = pairs[:, 0], pairs[:, 1]
    keep = allowed[i] & allowed[j] & ~((a[i] & b[j]) | (b[i] & a[j]))
    comp = pair_components(len(a), i[keep], j[keep])
    return bool(np.intersect1d(comp[a], comp[b]).size)
