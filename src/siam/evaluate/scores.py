"""The scores of one modelled object, typed; :meth:`ObjectMetrics.to_json` is the one place that
writes them (``metrics.json``, the benchmark's ``summary.json``) and :meth:`ObjectMetrics.from_json`
reads them back. Non-finite values are written as null."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import ClassVar

import numpy as np


def finite_or_none(x):
    """NaN and inf become None (in nested dicts and lists too), so that JSON output is strict."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


@dataclass(frozen=True)
class SegmentationScores:
    ap50_moved: float | None
    """AP50 of the moving proposals against the part the interaction moved."""
    ap50_all: float | None
    """AP50 of every proposal against every movable part."""
    ap50_all_per_class: dict[str, float | None]
    n_gt_instances: int
    n_proposals: int


@dataclass(frozen=True)
class JointScore:
    """A moved part's joint against the moving proposal of highest IoU with it."""

    part: str
    gt_type: str
    matched_iou: float
    pred_type: str | None
    type_correct: bool
    axis_angle_error_deg: float | None
    axis_distance_error_m: float | None
    """Revolute joints of the right type only."""
    state_error: float | None
    state_unit: str | None = None
    """``deg`` (revolute) or ``m`` (prismatic); None when no proposal matched."""


@dataclass(frozen=True)
class FlowScores:
    epe3d_moving_m: float | None
    acc_005_moving: float | None
    acc_01_moving: float | None
    epe3d_all_m: float | None
    acc_005_all: float | None
    acc_01_all: float | None
    n_moving: int

    JSON_NAMES: ClassVar[dict[str, str]] = {"acc_005_moving": "acc_0.05_moving", "acc_01_moving": "acc_0.1_moving",
                  "acc_005_all": "acc_0.05_all", "acc_01_all": "acc_0.1_all"}


@dataclass(frozen=True)
class VisibleSplit:
    """Chamfer distances of the ground-truth surface some frame of the capture saw (visible) and of
    the surface none saw (hidden); ``siam.evaluate.visibility``."""

    chamfer_mm_visible_whole: float | None
    chamfer_mm_hidden_whole: float | None
    chamfer_mm_visible_parts: dict[str, float | None]
    chamfer_mm_hidden_parts: dict[str, float | None]
    chamfer_l2_unit_x1000_visible_whole: float | None
    chamfer_l2_unit_x1000_hidden_whole: float | None
    visible_share: float
    """Share of the whole ground-truth surface (by area) some frame saw."""
    frames_used: int
    views_left_out: int
    """Views without recorded joint states (captures written before they were): not counted as seeing."""


@dataclass(frozen=True)
class SurfaceScores:
    """Surface Chamfer distances (mm): each mesh's samples against the other mesh's exact surface
    (``siam.evaluate.metrics.surface_chamfer_mm``), which a perfect model meets at 0 whatever its
    size; the sample-to-sample distances of :class:`ShapeScores` cannot fall below about half the
    samples' spacing (12 mm for a perfect 0.8 m cabinet)."""

    chamfer_mm_whole: float | None
    chamfer_mm_parts: dict[str, float | None]
    chamfer_mm_visible_whole: float | None
    chamfer_mm_hidden_whole: float | None
    chamfer_mm_visible_parts: dict[str, float | None]
    truth_to_model_mm_visible: float | None
    """How far the surface some frame saw is from the model (what the model misses of it)."""
    model_to_truth_mm_visible: float | None
    """How far the model's surface on that side is from the truth (what the model adds)."""


@dataclass(frozen=True)
class ShapeScores:
    """Chamfer distances against the ground-truth meshes (pre configuration), per URDF link."""

    chamfer_mm_whole: float | None
    chamfer_mm_parts: dict[str, float | None]
    chamfer_l2_unit_x1000_whole: float | None
    chamfer_l2_unit_x1000_parts: dict[str, float | None]
    watertight: dict[str, bool]
    matched_gt_part: dict[str, str]
    visible: VisibleSplit | None = None
    """The same distances for the surface a frame saw and the surface none saw."""
    surface: SurfaceScores | None = None
    """The surface Chamfer distances, whole, per part and split the same way."""


@dataclass(frozen=True)
class FrameAppearance:
    """The exported model rendered from one capture frame's camera against its RGB."""

    frame: str
    psnr_db: float
    ssim: float
    pixels: int
    """The frame's object pixels (ground-truth labels), where both are scored."""
    covered: float
    """Share of those pixels where the model renders anything."""


@dataclass(frozen=True)
class AppearanceScores:
    """``siam.evaluate.appearance`` over the capture's pre and post frames."""

    frames: list[FrameAppearance]

    @property
    def psnr_db(self) -> float | None:
        """Mean PSNR over the frames (dB)."""
        return float(np.mean([f.psnr_db for f in self.frames])) if self.frames else None

    @property
    def ssim(self) -> float | None:
        return float(np.mean([f.ssim for f in self.frames])) if self.frames else None


@dataclass(frozen=True)
class ConsistencyScore:
    passed: bool
    """The model explains its capture (``siam.selfcheck``)."""
    failed: list[str]


@dataclass(frozen=True)
class VerifyScore:
    """``siam verify`` of the exported URDF."""

    mujoco: bool
    pybullet: bool
    replay_mm: float | None
    failed: list[str]


@dataclass(frozen=True)
class ObjectMetrics:
    segmentation: SegmentationScores
    joints: list[JointScore]
    flow: FlowScores
    timing_s: dict[str, float]
    shape: ShapeScores | None = None
    consistency: ConsistencyScore | None = None
    verify: VerifyScore | None = None
    appearance: AppearanceScores | None = None

    def to_json(self) -> dict:
        flow = {FlowScores.JSON_NAMES.get(f.name, f.name): getattr(self.flow, f.name) for f in fields(FlowScores)}
        doc = {"segmentation": asdict(self.segmentation), "joints": [asdict(j) for j in self.joints], "flow": flow,
               "timing_s": dict(self.timing_s)}
        if self.shape is not None:
            s = self.shape
            doc |= {"chamfer_mm": {"whole": s.chamfer_mm_whole, "parts": s.chamfer_mm_parts},
                    "chamfer_l2_unit_x1000": {"whole": s.chamfer_l2_unit_x1000_whole,
                                              "parts": s.chamfer_l2_unit_x1000_parts},
                    "watertight": s.watertight, "matched_gt_part": s.matched_gt_part}
            if s.visible is not None:
                doc["chamfer_visible_hidden"] = asdict(s.visible)
            if s.surface is not None:
                doc["chamfer_surface_mm"] = asdict(s.surface)
        if self.appearance is not None:
            doc["appearance"] = {"psnr_db": self.appearance.psnr_db, "ssim": self.appearance.ssim,
                                 "frames": [asdict(f) for f in self.appearance.frames]}
        if self.consistency is not None:
            doc["consistency"] = asdict(self.consistency)
        if self.verify is not None:
            doc["verify"] = asdict(self.verify)
        return finite_or_none(doc)

    @classmethod
    def from_json(cls, doc: dict) -> ObjectMetrics:
        names = {v: k for k, v in FlowScores.JSON_NAMES.items()}
        flow = FlowScores(**{names.get(k, k): v for k, v in doc["flow"].items()})
        shape = None
        if "chamfer_mm" in doc:
            shape = ShapeScores(doc["chamfer_mm"]["whole"], doc["chamfer_mm"]["parts"],
                                doc["chamfer_l2_unit_x1000"]["whole"], doc["chamfer_l2_unit_x1000"]["parts"],
                                doc["watertight"], doc["matched_gt_part"],
                                VisibleSplit(**doc["chamfer_visible_hidden"]) if "chamfer_visible_hidden" in doc else None,
                                SurfaceScores(**doc["chamfer_surface_mm"]) if "chamfer_surface_mm" in doc else None)
        return cls(SegmentationScores(**doc["segmentation"]), [JointScore(**j) for j in doc["joints"]], flow,
                   doc["timing_s"], shape,
                   ConsistencyScore(**doc["consistency"]) if "consistency" in doc else None,
                   VerifyScore(**doc["verify"]) if "verify" in doc else None,
                   AppearanceScores([FrameAppearance(**f) for f in doc["appearance"]["frames"]])
                   if "appearance" in doc else None)
