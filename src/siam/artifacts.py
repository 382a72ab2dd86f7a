"""What each modelling stage hands to the next, and how it is kept in the model folder.

A model folder holds, under ``stages/``, one artifact per stage (DESIGN.md, "Model folder"):

=============  ==========================================  ===================================
stage          artifact                                    files
=============  ==========================================  ===================================
perceive       :class:`Perception`: clouds, flow,          ``perception.json``, ``.npz``
               proposals
kinematics     :class:`KinematicModel`: moving parts,      ``kinematics.json``, ``.npz``
               their joints, the grouping into parts
reconstruct    :class:`Reconstruction`: closed whole and   ``reconstruction.json``, ``.npz``
               per-part meshes, the base frame
export         the URDF folder itself                      ``object.urdf``, ``meshes/``
=============  ==========================================  ===================================

Arrays are stored as float64 and joints as JSON numbers (shortest round-trip form), so an
artifact read back is bit-identical to the one written and ``siam model --from STAGE`` gives
the result of a full run. Each artifact records the configuration of the stage that made it;
re-running from a later stage with a different configuration for an earlier one is an error.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from siam.errors import CaptureFormatError, InvalidInputError
from siam.outputs import write_json
from siam.types import DepthCut, JointEstimate, JointType, PartProposals, SolverStatus

STAGES = ("perceive", "kinematics", "reconstruct", "export")
"""The modelling stages in order; ``siam model --from`` names one of them."""
FOLDER = "stages"
FORMAT_VERSION = 1


# --- the artifacts ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Perception:
    """The perceive stage's output: the object clouds, the scene flow and the part proposals."""

    points: np.ndarray
    """N x 3 sampled pre-interaction cloud (world, m), the cloud every later stage works on."""
    point_labels: np.ndarray | None
    """N true part id of each sampled point (captures with labels only; scoring uses it)."""
    flow: np.ndarray
    """N x 3 scene flow used downstream (m)."""
    point_moving: np.ndarray
    """N bool: the point follows the estimated motion."""
    proposals: PartProposals
    """The segmentation's part proposals over ``points``."""
    dense_pre: np.ndarray
    """Dense pre-interaction object cloud (world, m)."""
    dense_post: np.ndarray
    """Dense post-interaction object cloud (world, m)."""
    cut: DepthCut
    """Which depth readings were object (later stages cut their frames the same way)."""
    flow_summary: dict
    """How the flow was found (source, hypothesis, support, counts, motion), for model.json."""
    segmentation_source: str
    """``ground truth`` or the weights file the proposals came from."""
    timing_s: dict[str, float] = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    """The perceive configuration that made it (JSON form)."""


@dataclass(frozen=True)
class KinematicModel:
    """The kinematics stage's output: which proposals moved, their joints, the parts."""

    proposals: PartProposals
    """The proposals, a moving one's semantic replaced by its joint's type."""
    network_semantic: list[JointType]
    """The segmentation's semantic of each proposal."""
    moving: np.ndarray
    """K bool: the proposal follows the observed motion."""
    joints: dict[int, JointEstimate]
    """Moving proposal -> its joint (world frame)."""
    failures: dict[int, str]
    """Moving proposal -> why no joint was estimated."""
    refinements: dict[int, dict]
    """Moving proposal -> what the dense refinement did."""
    part_labels: np.ndarray
    """N part label of each sampled point: 0 the static base, 1..P the moving parts."""
    part_joints: dict[int, JointEstimate]
    """Moving part -> its joint."""
    groups: dict[int, list[int]]
    """Moving part -> the proposals it groups."""
    timing_s: dict[str, float] = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    merged_from: dict[int, list[int]] = field(default_factory=dict)
    """Proposal -> the perception proposals it merges (those merging two or more)."""


@dataclass(frozen=True)
class Reconstruction:
    """The reconstruct stage's output: closed meshes in the world frame at the pre-interaction
    configuration."""

    whole: object
    """trimesh.Trimesh, the whole object's closed surface."""
    parts: dict[int, object]
    """0 = static base, k = moving part -> trimesh.Trimesh."""
    T_world_base: np.ndarray
    """Upright frame at the bottom centre of the extent, x towards the camera."""
    extent: np.ndarray
    """3 full side lengths of the extent box, in T_world_base axes (m)."""
    voxel: float
    """Voxel size of the fused field (m)."""
    frames: list[str]
    """The frames fused."""
    notes: list[str] = field(default_factory=list)
    timing_s: dict[str, float] = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    colours: dict[int, np.ndarray] = field(default_factory=dict)
    """Part -> V x 3 uint8 RGB of its mesh's vertices, from the frames (empty: not coloured)."""


# --- JSON forms -------------------------------------------------------------------------------


def joint_to_json(e: JointEstimate | None) -> dict | None:
    """A joint as model.json writes it."""
    if e is None:
        return None
    return {"type": e.type.value, "axis": e.axis.tolist(), "origin": None if e.origin is None else e.origin.tolist(),
            "delta": e.delta, "delta_unit": "rad" if e.type is JointType.REVOLUTE else "m",
            "residual_m": e.residual, "status": e.status.value}


def joint_from_json(doc: dict) -> JointEstimate:
    origin = None if doc["origin"] is None else np.array(doc["origin"], float)
    return JointEstimate(JointType(doc["type"]), np.array(doc["axis"], float), origin, float(doc["delta"]),
                         float(doc["residual_m"]), SolverStatus(doc["status"]))


def _int_keys(d: dict) -> dict:
    return {int(k): v for k, v in d.items()}


# --- writing ----------------------------------------------------------------------------------


def _write(folder: Path, name: str, doc: dict, arrays: dict[str, np.ndarray]) -> None:
    stages = Path(folder) / FOLDER
    stages.mkdir(exist_ok=True)
    write_json(stages / f"{name}.json", {"format_version": FORMAT_VERSION, **doc})
    np.savez_compressed(stages / f"{name}.npz", **arrays)


def write_perception(folder: Path, p: Perception) -> None:
    arrays = {"points": p.points, "flow": p.flow, "point_moving": p.point_moving, "masks": p.proposals.masks,
              "scores": p.proposals.scores, "dense_pre": p.dense_pre, "dense_post": p.dense_post}
    if p.point_labels is not None:
        arrays["point_labels"] = p.point_labels
    doc = {"semantic": [s.value for s in p.proposals.semantic], "cut": vars(p.cut), "flow": p.flow_summary,
           "segmentation_source": p.segmentation_source, "timing_s": p.timing_s, "config": p.config}
    _write(folder, "perception", doc, arrays)


def write_kinematics(folder: Path, k: KinematicModel) -> None:
    arrays = {"masks": k.proposals.masks, "scores": k.proposals.scores, "moving": k.moving,
              "part_labels": k.part_labels}
    doc = {"semantic": [s.value for s in k.proposals.semantic],
           "network_semantic": [s.value for s in k.network_semantic],
           "joints": {str(i): joint_to_json(e) for i, e in k.joints.items()},
           "failures": {str(i): m for i, m in k.failures.items()},
           "refinements": {str(i): r for i, r in k.refinements.items()},
           "part_joints": {str(i): joint_to_json(e) for i, e in k.part_joints.items()},
           "groups": {str(i): g for i, g in k.groups.items()}, "timing_s": k.timing_s, "config": k.config,
           "merged_from": {str(i): m for i, m in k.merged_from.items()}}
    _write(folder, "kinematics", doc, arrays)


def write_reconstruction(folder: Path, r: Reconstruction) -> None:
    arrays = {"whole_vertices": r.whole.vertices, "whole_faces": r.whole.faces, "T_world_base": r.T_world_base,
              "extent": r.extent}
    for k, m in r.parts.items():
        arrays[f"part_{k}_vertices"], arrays[f"part_{k}_faces"] = m.vertices, m.faces
        if k in r.colours:
            arrays[f"part_{k}_colours"] = r.colours[k]
    doc = {"parts": sorted(r.parts), "voxel_m": r.voxel, "frames": r.frames, "notes": r.notes,
           "timing_s": r.timing_s, "config": r.config}
    _write(folder, "reconstruction", doc, arrays)


# --- reading ----------------------------------------------------------------------------------


def _read(folder: Path, name: str, stage: str) -> tuple[dict, dict[str, np.ndarray]]:
    base = Path(folder) / FOLDER / name
    missing = [p.name for p in (base.with_suffix(".json"), base.with_suffix(".npz")) if not p.is_file()]
    if missing:
        raise InvalidInputError(f"{Path(folder) / FOLDER}: the {stage} stage's artifact is missing "
                                f"({', '.join(missing)}); run that stage first (siam model without --from)")
    try:
        doc = json.loads(base.with_suffix(".json").read_text())
        with np.load(base.with_suffix(".npz"), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError) as exc:
        raise CaptureFormatError(f"{base}: expected a {stage} artifact written by siam, got a file that does not "
                                 f"read as one ({type(exc).__name__}: {exc})") from exc
    if doc.get("format_version") != FORMAT_VERSION:
        raise CaptureFormatError(f"{base.with_suffix('.json')}: format_version: expected {FORMAT_VERSION}, "
                                 f"got {doc.get('format_version')!r}")
    return doc, arrays


def _artifact_error(path: Path, stage: str, exc: Exception) -> CaptureFormatError:
    return CaptureFormatError(f"{path}: the {stage} artifact is incomplete or inconsistent "
                              f"({type(exc).__name__}: {exc})")


def read_perception(folder: Path) -> Perception:
    doc, a = _read(folder, "perception", "perceive")
    try:
        proposals = PartProposals(a["masks"], [JointType(s) for s in doc["semantic"]], a["scores"])
        return Perception(a["points"], a.get("point_labels"), a["flow"], a["point_moving"], proposals, a["dense_pre"],
                          a["dense_post"], DepthCut(**doc["cut"]), doc["flow"], doc["segmentation_source"],
                          doc["timing_s"], doc["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise _artifact_error(Path(folder) / FOLDER / "perception.json", "perceive", exc) from exc


def read_kinematics(folder: Path) -> KinematicModel:
    doc, a = _read(folder, "kinematics", "kinematics")
    try:
        proposals = PartProposals(a["masks"], [JointType(s) for s in doc["semantic"]], a["scores"])
        return KinematicModel(
            proposals, [JointType(s) for s in doc["network_semantic"]], a["moving"],
            {i: joint_from_json(e) for i, e in _int_keys(doc["joints"]).items()}, _int_keys(doc["failures"]),
            _int_keys(doc["refinements"]), a["part_labels"],
            {i: joint_from_json(e) for i, e in _int_keys(doc["part_joints"]).items()}, _int_keys(doc["groups"]),
            doc["timing_s"], doc["config"], _int_keys(doc["merged_from"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise _artifact_error(Path(folder) / FOLDER / "kinematics.json", "kinematics", exc) from exc


def read_reconstruction(folder: Path) -> Reconstruction:
    import trimesh

    doc, a = _read(folder, "reconstruction", "reconstruct")

    def mesh(prefix: str):
        return trimesh.Trimesh(a[f"{prefix}_vertices"], a[f"{prefix}_faces"], process=False)

    try:
        parts = {int(k): mesh(f"part_{k}") for k in doc["parts"]}
        colours = {int(k): a[f"part_{k}_colours"] for k in doc["parts"] if f"part_{k}_colours" in a}
        return Reconstruction(mesh("whole"), parts, a["T_world_base"], a["extent"], float(doc["voxel_m"]),
                              doc["frames"], doc["notes"], doc["timing_s"], doc["config"], colours)
    except (KeyError, TypeError, ValueError) as exc:
        raise _artifact_error(Path(folder) / FOLDER / "reconstruction.json", "reconstruct", exc) from exc


def _flat(doc: dict, prefix: str = "") -> dict:
    """Nested settings as dotted names."""
    out = {}
    for k, v in doc.items():
        out |= _flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v}
    return out


def require_same_config(artifact_config: dict, current: dict, stage: str, folder: Path) -> None:
    """Re-running from a later stage keeps an earlier stage's artifact only when it was made with
    the configuration asked for now."""
    made, asked = _flat(artifact_config), _flat(current)
    differ = sorted(k for k in set(made) | set(asked) if made.get(k) != asked.get(k))
    if differ:
        detail = "; ".join(f"{k}: artifact {made.get(k)!r}, asked {asked.get(k)!r}" for k in differ)
        raise InvalidInputError(f"{Path(folder) / FOLDER}: the {stage} artifact was made with another {stage} "
                                f"configuration ({detail}); re-run from {stage} (--from {stage}) to apply it")


def part_links(reconstruction: Reconstruction) -> dict[str, int]:
    """The URDF link name of each reconstructed part: ``base`` (0) and ``part_<k>``."""
    return {("base" if k == 0 else f"part_{k}"): k for k in sorted(reconstruction.parts)}
