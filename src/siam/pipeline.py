"""The only module that wires stages together: object -> simulation -> capture folder -> model."""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import mujoco
import numpy as np
import tyro
from scipy.spatial import cKDTree

from siam.capture import read_capture, read_ground_truth, write_capture
from siam.config_check import check_config
from siam.errors import EstimationError, InconsistentCaptureError, InvalidInputError, NoMotionError, format_problems
from siam.evaluate.report import ObjectEval, evaluate_object, evaluate_shape
from siam.evaluate.truth import true_flow, true_instances
from siam.export import ExportConfig, ExportPart, ReplaySpec, VerifyConfig, export_urdf, verify, write_replay
from siam.geometry import joint_transform
from siam.kinematics.induce import GraspHint, InducedKinematics, induce_kinematics
from siam.kinematics.parts import part_labels
from siam.kinematics.solver import KinematicsConfig
from siam.objects import generate
from siam.objects.asset import Asset, write_urdf
from siam.objects.external import copy_model_files
from siam.outputs import (
    check_output_folder,
    prepare_run_folder,
    write_atomically,
    write_config,
    write_json,
    write_marker,
)
from siam.perceive.cloud import CloudConfig, object_cloud
from siam.perceive.flow import FlowConfig, estimate_flow
from siam.perceive.segment import Segmenter, split_by_motion
from siam.perceive.train import DEFAULT_WEIGHTS
from siam.reconstruct import ReconstructConfig, Reconstruction, reconstruct
from siam.registration import grasp_anchor
from siam.selfcheck import Check, SelfCheckConfig, held_point_checks, replay_checks, trajectory_check
from siam.sim.interaction import InteractionConfig, run_interaction
from siam.sim.oracle import handle_grasp, surface_grasp
from siam.sim.render import DepthNoiseConfig
from siam.sim.scene import Scene, build_scene, random_object_pose
from siam.types import (
    CameraIntrinsics,
    Capture,
    CaptureMeta,
    GroundTruth,
    JointEstimate,
    JointType,
    PartProposals,
    SceneFlow,
    SolverStatus,
)

ROBOT_NAME = "xarm6 (pybullet_data xarm6_with_gripper)"
DEFAULT_DEMO_LAYOUT = [["door"], ["drawer"]]  # rows from the bottom: a door below a drawer
DEFAULT_DEMO_PART = "drawer_1_0"


@dataclass(frozen=True)
class SimulateConfig:
    """Simulate one interaction with an object and write a capture folder (with gt/)."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"height", "width"})
    SIGNED: ClassVar[frozenset[str]] = frozenset({"yaw_deg"})

    out: Path
    """Capture folder to create."""
    category: str | None = None
    """Procedural category: safe, box, dishwasher, laptop, storage, door, kitchenpot, refrigerator, table, oven."""
    urdf: Path | None = None
    """External articulated object as URDF (PartNet-Mobility layout: mobility.urdf + relative meshes)."""
    mjcf: Path | None = None
    """External articulated object as a MuJoCo MJCF model (hinge and slide joints)."""
    seed: int = 0
    """Seeds the object, its pose, the interaction and the depth noise."""
    part: str | None = None
    """Movable part (link name) to interact with; a random visible one when omitted."""
    views: int = 8
    """RGB-D views recorded along the interaction."""
    depth_noise: bool = True
    """Structured-light depth noise (off gives exact depth)."""
    width: int = 640
    height: int = 480
    yaw_deg: float = 0.0
    """Extra rotation of the object about z (external objects whose front is not +x)."""
    overwrite: bool = False
    """Replace an existing output folder (only once the new capture is complete)."""
    storage_layout: list[list[str]] | None = field(default=None, repr=False)
    """Storage only: rows of cells from the bottom, each 'drawer' or 'door'."""

    def sources(self) -> int:
        return sum(x is not None for x in (self.category, self.urdf, self.mjcf))

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class SimulateResult:
    capture_dir: Path
    moved: bool
    reason: str
    moved_fraction: float | None  # |delta| / range of the grasped part
    wall_s: float


def _set_initial_state(scene: Scene, asset: Asset | None) -> None:
    m, d = scene.model, scene.data
    for part, j in scene.part_joint.items():
        adr = m.jnt_qposadr[j]
        name = m.joint(j).name.removeprefix("object/")
        if asset is not None and name in asset.initial_state:
            d.qpos[adr] = asset.initial_state[name]
        if m.jnt_limited[j]:
            d.qpos[adr] = np.clip(d.qpos[adr], *m.jnt_range[j])
    mujoco.mj_forward(m, d)


def _yaw(deg: float) -> np.ndarray:
    a = np.radians(deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return T


def _external_extent(cfg: SimulateConfig, K: CameraIntrinsics) -> np.ndarray:
    """Object-frame bounds of an external object (compiled once at the origin)."""
    probe = build_scene(_yaw(cfg.yaw_deg), K, urdf=cfg.urdf, mjcf=cfg.mjcf)
    _set_initial_state(probe, None)
    pts = np.vstack([m.vertices for m in probe.part_meshes().values()])
    return np.stack([pts.min(axis=0), pts.max(axis=0)])


def simulate(cfg: SimulateConfig) -> SimulateResult:
    """Simulate one interaction and write the capture folder ``cfg.out`` (all or nothing).

    Raises:
        InvalidInputError: bad arguments, unknown category, malformed object file.
        UnreachableError: the arm cannot reach the object.
    """
    t0 = time.perf_counter()
    if cfg.sources() != 1:
        raise InvalidInputError("simulate: give exactly one of --category, --urdf, --mjcf")
    inputs = [p for p in (cfg.urdf, cfg.mjcf) if p is not None]
    check_output_folder(cfg.out, cfg.overwrite, inputs, kind="capture")
    K = CameraIntrinsics.realsense_like(cfg.width, cfg.height)
    rng = np.random.default_rng(cfg.seed)
    workdir = Path(tempfile.mkdtemp(prefix="siam-object-"))
    try:
        asset = None
        if cfg.category is not None:
            options = {"layout": cfg.storage_layout} if cfg.storage_layout is not None else {}
            if options and cfg.category != "storage":
                raise InvalidInputError("storage_layout: only the storage category takes a layout")
            asset = generate(cfg.category, cfg.seed, **options)
            urdf, mjcf, object_name = write_urdf(asset, workdir), None, asset.name
            extent = asset.extent
            source = f"generated:{cfg.category}"
        else:
            urdf, mjcf = cfg.urdf, cfg.mjcf
            extent = _external_extent(cfg, K)
            object_name = Path(urdf or mjcf).parent.name + "/" + Path(urdf or mjcf).name
            source = f"{'urdf' if urdf else 'mjcf'}:{Path(urdf or mjcf).resolve()}"
        T_world_object = random_object_pose(extent, rng) @ (_yaw(cfg.yaw_deg) if asset is None else np.eye(4))
        scene = build_scene(T_world_object, K, urdf=urdf, mjcf=mjcf, object_name=object_name)
        _set_initial_state(scene, asset)
        interaction = InteractionConfig(views=cfg.views, noise=DepthNoiseConfig(enabled=cfg.depth_noise))

        def grasp_fn(s: Scene, pre):
            if asset is not None:
                return handle_grasp(s, asset, pre, rng, cfg.part)
            return surface_grasp(s, pre, rng, cfg.part)

        result, grasp = run_interaction(scene, grasp_fn, interaction, rng)
        # Ground truth at the pre-interaction state.
        final_qpos = scene.data.qpos.copy()
        scene.data.qpos[:] = result.qpos_pre
        mujoco.mj_kinematics(scene.model, scene.data)
        gt = GroundTruth(parts=scene.parts, joints=scene.gt_joints(result.states_before, result.states_after),
                         moved_part=result.grasped_part if result.moved else None, T_world_object=T_world_object,
                         meshes=scene.part_meshes())
        scene.data.qpos[:] = final_qpos
        mujoco.mj_forward(scene.model, scene.data)
        meta = CaptureMeta(robot=ROBOT_NAME, object_name=object_name, grasp_source=grasp.source, moved=result.moved,
                           moved_reason=result.reason, seed=cfg.seed, depth_noise=cfg.depth_noise, sim=True)
        capture = Capture(pre=result.pre, post=result.post, views=result.views, trajectory=result.trajectory,
                          grasp=grasp, meta=meta)

        def object_files(dst: Path) -> None:
            if asset is not None:
                shutil.copytree(workdir, dst)
            else:
                copy_model_files(Path(urdf or mjcf), dst)

        def fill(folder: Path) -> None:
            write_capture(capture, folder, gt, object_files, source)
            write_config(folder, cfg, cfg.seed)

        out = write_atomically(cfg.out, fill, "capture", overwrite=cfg.overwrite, inputs=inputs)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    fraction = None
    if result.grasped_part is not None:
        j = gt.joint_of(result.grasped_part)
        fraction = abs(j.delta) / j.range if j.range > 0 else None
    return SimulateResult(out, result.moved, result.reason, fraction, time.perf_counter() - t0)


@dataclass(frozen=True)
class DemoConfig:
    """Simulate the default object (a storage cabinet with a drawer and a door), model it, export
    and verify its URDF, draw pictures."""

    out: Path = Path("runs/demo")
    """Run folder: capture/, model/ and figures/ go inside."""
    seed: int = 0
    views: int = 8
    depth_noise: bool = True

    def __post_init__(self) -> None:
        check_config(self)


def demo(cfg: DemoConfig) -> dict:
    """Run the demo: simulate, model, verify; returns the named outputs."""
    from siam.evaluate.figures import capture_figures

    out = prepare_run_folder(Path(cfg.out), kind="demo")
    sim = simulate(SimulateConfig(out=out / "capture", category="storage", seed=cfg.seed, part=DEFAULT_DEMO_PART,
                                  views=cfg.views, depth_noise=cfg.depth_noise, overwrite=True,
                                  storage_layout=DEFAULT_DEMO_LAYOUT))
    capture = read_capture(sim.capture_dir, with_labels=True)
    figures = capture_figures(capture, out / "figures")
    modelled = model(ModelConfig(capture=sim.capture_dir, out=out / "model", overwrite=True))
    report = verify(VerifyConfig(urdf=modelled.urdf))
    write_config(out, cfg, cfg.seed)
    write_marker(out, "demo")
    model_figures = {f"model {p.stem}": p for p in sorted((modelled.out / "figures").glob("*.png"))}
    paths = {"urdf": modelled.urdf, "capture": sim.capture_dir, "gt_urdf": sim.capture_dir / "gt" / "object" / "object.urdf",
             "model": modelled.out / "model.json", "metrics": modelled.out / "metrics.json", **figures, **model_figures}
    return {"result": sim, "model_result": modelled, "verify": report, **paths}


# --- modeling: capture -> flow -> segmentation -> kinematics --------------------------------


@dataclass(frozen=True)
class ModelConfig:
    """Model an articulated object from one capture folder."""

    SHARES: ClassVar[frozenset[str]] = frozenset({"min_moving_share"})

    capture: tyro.conf.Positional[Path]
    """Capture folder written by ``siam simulate`` or a robot."""
    out: Path = Path("runs/model")
    """Model folder: model.json, figures/, metrics.json (when the capture has gt/)."""
    weights: Path = DEFAULT_WEIGHTS
    """Segmentation network weights (default: the ones shipped in the package)."""
    cloud: CloudConfig = CloudConfig()
    flow: FlowConfig = FlowConfig()
    kinematics: KinematicsConfig = KinematicsConfig()
    split_by_motion: bool = True
    """Split a proposal whose points partly moved and partly did not (one rigid part cannot)."""
    min_moving_share: float = 0.5
    """A proposal moves when this share of its points follow the estimated motion."""
    gt_flow: bool = False
    """Stage isolation: feed the simulator's true flow to segmentation and kinematics (needs gt/)."""
    gt_segmentation: bool = False
    """Stage isolation: feed the true part masks to kinematics (needs gt/)."""
    reconstruct: ReconstructConfig = ReconstructConfig()
    export: ExportConfig = ExportConfig()
    shape: bool = True
    """Reconstruct the part meshes and export the URDF (off: perception and kinematics only)."""
    figures: bool = True
    overwrite: bool = False
    """Replace ``--out`` when it is a model folder siam wrote (never the capture, nor a folder
    holding files siam did not write)."""
    selfcheck: SelfCheckConfig = SelfCheckConfig()
    accept_inconsistent: bool = False
    """Write the model even when it does not explain its capture (the failed checks are recorded
    in model.json under ``consistency``); otherwise such a capture is an error."""
    without_trajectory: bool = False
    """Model from the clouds alone, for a robot that logs no end-effector trajectory (or to ignore
    the one it logged): no grasp-path motion hypotheses, no grasp pin, no held-point checks, no
    views fused during the interaction. Less accurate: see the benchmark's no-trajectory row."""

    def __post_init__(self) -> None:
        check_config(self)


@dataclass(frozen=True)
class ModelResult:
    """Everything ``model`` computed, for callers that go on (benchmarks, export)."""

    out: Path
    points: np.ndarray  # N x 3 sampled pre cloud, world
    flow: np.ndarray  # N x 3 flow used downstream
    proposals: PartProposals
    moving: np.ndarray  # K bool
    joints: dict[int, JointEstimate]  # proposal index -> joint
    timing_s: dict[str, float]
    evaluation: ObjectEval | None
    urdf: Path | None = None  # the exported URDF inside ``out``
    shape_metrics: dict | None = None  # Chamfer and watertightness against ground truth


_SEGMENTERS: dict[Path, Segmenter] = {}


def _segmenter(path: Path) -> Segmenter:
    key = Path(path).resolve()
    if key not in _SEGMENTERS:
        _SEGMENTERS[key] = Segmenter.load(key)
    return _SEGMENTERS[key]


def _joint_json(e: JointEstimate | None) -> dict | None:
    if e is None:
        return None
    return {"type": e.type.value, "axis": e.axis.tolist(), "origin": None if e.origin is None else e.origin.tolist(),
            "delta": e.delta, "delta_unit": "rad" if e.type is JointType.REVOLUTE else "m",
            "residual_m": e.residual, "status": e.status.value}


def _held_checks(capture: Capture, cfg: ModelConfig, folder: Path) -> list[Check]:
    """The trajectory is usable and its held point lies on the surfaces observed then."""
    checks = [trajectory_check(capture.trajectory, cfg.selfcheck)]
    if checks[0].passed:
        checks += held_point_checks(capture.trajectory, capture.pre, capture.post, capture.views, cfg.selfcheck)
    return checks


def _replay_checks(pre_dense: np.ndarray, post_dense: np.ndarray, capture: Capture, points: np.ndarray,
                   labels: np.ndarray, part_joints: dict[int, JointEstimate], cfg: SelfCheckConfig) -> list[Check]:
    """Replay the parts' joints between the dense pre and post clouds, each dense pre point
    moving with the part (``labels``, per sampled point) of its nearest sampled point."""
    part_of = labels[cKDTree(points).query(pre_dense)[1]]
    motions = {part: joint_transform(e.type, e.axis, e.origin, e.delta) for part, e in part_joints.items()}
    return replay_checks(pre_dense, part_of, motions, capture.pre, post_dense, capture.post, cfg)


def _require_consistent(checks: list[Check], cfg: ModelConfig, folder: Path) -> None:
    failed = [c for c in checks if not c.passed]
    if failed and not cfg.accept_inconsistent:
        raise InconsistentCaptureError(format_problems(
            f"{folder}: the model does not explain its capture (pass --accept-inconsistent to write it anyway)",
            [c.message() for c in failed]))


def model(cfg: ModelConfig) -> ModelResult:
    """Capture folder -> part proposals and joints, written to ``cfg.out`` (all or nothing).

    Raises:
        CaptureFormatError: the capture folder is missing files or inconsistent.
        InvalidInputError: too few object points, bad depth, isolation flags without gt/.
        InconsistentCaptureError: the model does not explain its capture (``siam.selfcheck``).
        NoMotionError: nothing moved between the pre and post frames.
    """
    folder = Path(cfg.capture)
    inputs = [folder, cfg.weights]
    check_output_folder(cfg.out, cfg.overwrite, inputs, kind="model")
    timing: dict[str, float] = {}
    t = time.perf_counter()
    capture, gt, checks = _read_for_model(cfg, folder)
    timing["read"] = time.perf_counter() - t

    t = time.perf_counter()
    pre = object_cloud(capture.pre, cfg.cloud, what=f"{folder}/pre")
    post = object_cloud(capture.post, cfg.cloud, what=f"{folder}/post")
    timing["cloud"] = time.perf_counter() - t

    t = time.perf_counter()
    points = pre.sampled.points
    flow_cfg = replace(cfg.flow, use_trajectory=False) if cfg.without_trajectory else cfg.flow
    est = estimate_flow(pre, post, capture.pre, capture.post, capture.trajectory, flow_cfg)
    flow_true = true_flow(points, pre.sampled.labels, gt) if gt is not None else None
    if cfg.gt_flow:
        flow, point_moving = flow_true, np.linalg.norm(flow_true, axis=1) > 1e-9
    else:
        _require_motion(est, pre, post, cfg, folder)
        flow, point_moving = est.flow.flow, est.moving
    timing["flow"] = time.perf_counter() - t
    _require_consistent(checks, cfg, folder)  # after "nothing moved", the likelier diagnosis

    t = time.perf_counter()
    proposals = _propose(cfg, points, flow, point_moving, pre.sampled.labels, gt)
    timing["segmentation"] = time.perf_counter() - t

    t = time.perf_counter()
    grasp = GraspHint(grasp_anchor(capture.trajectory) if flow_cfg.use_trajectory else None,
                      cfg.flow.grasp_pin, cfg.flow.grasp_tolerance)
    kin = induce_kinematics(points, flow, point_moving, proposals, cfg.kinematics, cfg.min_moving_share,
                            None if cfg.gt_flow else (pre.dense.points, post.dense.points), grasp)
    timing["kinematics"] = time.perf_counter() - t
    grouping = part_labels(kin.proposals.masks, kin.joints)  # sampled point labels, part joints, members
    checks += _replay_checks(pre.dense.points, post.dense.points, capture, points, *grouping[:2], cfg.selfcheck)
    _require_consistent(checks, cfg, folder)
    timing["flow_segmentation_kinematics"] = timing["flow"] + timing["segmentation"] + timing["kinematics"]

    shape = _reconstruct_parts(cfg, capture, points, grouping, timing) if cfg.shape else None
    evaluation, shape_metrics = None, None
    if gt is not None:
        if shape is not None:
            shape_metrics = evaluate_shape(shape.parts, shape.recon.whole, shape.part_of, pre.sampled.labels,
                                           shape.labels, gt)
        evaluation = evaluate_object(pre.sampled.labels, gt, kin.proposals, kin.moving, kin.joints, flow, flow_true,
                                     timing)
        if shape_metrics is not None:
            evaluation.metrics.update(shape_metrics)
        evaluation.metrics["consistency"] = {"passed": all(c.passed for c in checks),
                                             "failed": [c.name for c in checks if not c.passed]}
    doc = _model_doc(cfg, folder, points, est, point_moving, kin, checks, shape, timing)
    written = _ModelFolder(cfg, capture, points, flow, kin, shape, post.dense.points, doc, timing, evaluation)
    out = write_atomically(cfg.out, written.fill, "model", overwrite=cfg.overwrite, inputs=inputs)
    urdf = out / written.urdf.name if written.urdf is not None else None
    return ModelResult(out, points, flow, kin.proposals, kin.moving, kin.joints, timing, evaluation, urdf,
                       shape_metrics)


def _read_for_model(cfg: ModelConfig, folder: Path) -> tuple[Capture, GroundTruth | None, list[Check]]:
    """The capture (without its trajectory when told), its ground truth when present, and the
    self-checks that need no model; the trajectory and pre-frame ones fail here already."""
    has_gt = (folder / "gt" / "joints.json").is_file()
    if (cfg.gt_flow or cfg.gt_segmentation) and not has_gt:
        raise InvalidInputError(f"{folder}: --gt-flow / --gt-segmentation need the capture's gt/ folder, which is missing")
    capture = read_capture(folder, with_labels=has_gt)
    if cfg.without_trajectory:
        capture = replace(capture, trajectory=None)
    elif capture.trajectory is None:
        raise InvalidInputError(f"{folder}/capture.json: trajectory: the capture has no end-effector trajectory "
                                "(\"trajectory\": null); pass --without-trajectory to model it from the clouds alone")
    checks = [] if cfg.without_trajectory else _held_checks(capture, cfg, folder)
    # The trajectory and the pre frame stand alone; the post frame is judged after the flow, so
    # that a part that did not move is reported as such.
    _require_consistent([c for c in checks if c.name in ("trajectory", "held point, pre")], cfg, folder)
    gt = read_ground_truth(folder, load_meshes=cfg.shape) if has_gt else None  # meshes for the Chamfer distance
    return capture, gt, checks


def _require_motion(est, pre, post, cfg: ModelConfig, folder: Path) -> None:
    if est.status is SolverStatus.FAILED:
        raise NoMotionError(
            f"{folder}: nothing moved between pre and post: {est.n_changed} of {len(pre.dense.points)} pre object "
            f"points vanished and {est.n_arrived} of {len(post.dense.points)} post points appeared (free space "
            f"beyond {cfg.flow.static_threshold * 1000:.0f} mm; at least {cfg.flow.min_changed_points} of each "
            f"needed), around {np.round(est.changed_centroid, 3).tolist()} in the world frame")


def _propose(cfg: ModelConfig, points: np.ndarray, flow: np.ndarray, point_moving: np.ndarray,
             labels: np.ndarray | None, gt: GroundTruth | None) -> PartProposals:
    """Part proposals: the network's (split where a proposal partly moved), or the true ones."""
    if cfg.gt_segmentation:
        inst = true_instances(labels, gt)
        return PartProposals(np.stack([m for _, m, _ in inst]) if inst else np.zeros((0, len(points)), bool),
                             [jt for _, _, jt in inst], np.ones(len(inst)))
    segmenter = _segmenter(cfg.weights)
    proposals, _ = segmenter.predict(SceneFlow(points=points, flow=flow))
    if cfg.split_by_motion:
        proposals = split_by_motion(proposals, point_moving, segmenter.cfg.min_proposal_points)
    return proposals


@dataclass(frozen=True)
class _Shape:
    """The reconstruction and its part meshes under their URDF link names."""

    recon: Reconstruction
    labels: np.ndarray  # N part label of each sampled point
    part_joints: dict[int, JointEstimate]
    groups: dict[int, list[int]]
    part_of: dict[str, int]  # URDF link name -> part id
    parts: dict[str, object]  # URDF link name -> closed mesh


def _reconstruct_parts(cfg: ModelConfig, capture: Capture, points: np.ndarray,
                       grouping: tuple[np.ndarray, dict[int, JointEstimate], dict[int, list[int]]],
                       timing: dict[str, float]) -> _Shape:
    t = time.perf_counter()
    labels, part_joints, groups = grouping
    recon = reconstruct(capture, points, labels, part_joints, cfg.cloud.cut, cfg.reconstruct)
    part_of = {"base": 0} | {f"part_{k}": k for k in part_joints}
    parts = {name: recon.parts[k] for name, k in part_of.items() if k in recon.parts}
    timing["reconstruction"] = time.perf_counter() - t
    return _Shape(recon, labels, part_joints, groups, part_of, parts)


def _model_doc(cfg: ModelConfig, folder: Path, points: np.ndarray, est, point_moving: np.ndarray,
               kin: InducedKinematics, checks: list[Check], shape: _Shape | None, timing: dict[str, float]) -> dict:
    """``model.json`` (its ``export`` entry is added once the URDF is written)."""
    proposals = kin.proposals
    doc = {
        "capture": str(folder),
        "n_points": len(points),
        "flow": {"source": "ground truth" if cfg.gt_flow else "estimated", "hypothesis": est.hypothesis,
                 "support": est.support, "n_changed_points": est.n_changed,
                 "T_motion": est.T_motion.tolist(), "n_moving_points": int(point_moving.sum())},
        "segmentation": {"source": "ground truth" if cfg.gt_segmentation else str(cfg.weights)},
        "parts": [{"proposal": k, "semantic": proposals.semantic[k].value,
                   "network_semantic": kin.network_semantic[k].value, "score": float(proposals.scores[k]),
                   "n_points": int(proposals.masks[k].sum()), "moving": bool(kin.moving[k]),
                   "joint": _joint_json(kin.joints.get(k)), "joint_error": kin.failures.get(k),
                   "joint_refinement": kin.refinements.get(k)}
                  for k in range(len(proposals.scores))],
        "timing_s": timing,
        "consistency": {"passed": all(c.passed for c in checks), "accepted_inconsistent": cfg.accept_inconsistent,
                        "trajectory": "ignored (--without-trajectory)" if cfg.without_trajectory else "used",
                        "checks": [c.to_json() for c in checks]},
    }
    if not kin.moving.any():
        doc["warning"] = "no proposal follows the observed motion; no joint was estimated"
    if shape is not None:
        recon = shape.recon
        doc["reconstruction"] = {
            "voxel_m": recon.voxel, "frames": recon.frames, "notes": recon.notes, "timing_s": recon.timing_s,
            "T_world_base": recon.T_world_base.tolist(), "extent_m": recon.extent.tolist(),
            "parts": {n: {"proposals": shape.groups.get(shape.part_of[n], []),
                          "volume_m3": float(m.volume), "watertight": bool(m.is_watertight and m.is_winding_consistent)}
                      for n, m in shape.parts.items()}}
    return doc


@dataclass
class _ModelFolder:
    """Everything ``model`` writes; :meth:`fill` writes it into a new folder."""

    cfg: ModelConfig
    capture: Capture
    points: np.ndarray
    flow: np.ndarray
    kin: InducedKinematics
    shape: _Shape | None
    observed: np.ndarray  # the dense post cloud, for the replay check
    doc: dict
    timing: dict[str, float]
    evaluation: ObjectEval | None
    urdf: Path | None = None

    def fill(self, dst: Path) -> None:
        cfg, kin = self.cfg, self.kin
        if self.shape is not None:
            self._export(dst)
        write_json(dst / "model.json", self.doc)
        np.savez_compressed(dst / "perception.npz", points=self.points, flow=self.flow, masks=kin.proposals.masks,
                            semantic=np.array([s.value for s in kin.proposals.semantic]),
                            scores=kin.proposals.scores, moving=kin.moving)
        if self.evaluation is not None:
            write_json(dst / "metrics.json", self.evaluation.metrics)
        if cfg.figures:
            from siam.evaluate.figures import mesh_figures, model_figures

            model_figures(self.capture.pre, self.points, self.flow, kin.proposals, kin.moving, kin.joints,
                          dst / "figures")
            if self.shape is not None and self.shape.parts:
                mesh_figures(self.capture.pre, self.shape.parts, dst / "figures")
        write_config(dst, cfg, None)

    def _export(self, dst: Path) -> None:
        """The URDF, its meshes and the replay spec; their entry in ``model.json``."""
        shape, timing = self.shape, self.timing
        t = time.perf_counter()
        if "base" not in shape.parts:
            raise EstimationError(f"{self.cfg.capture}: the reconstruction has no static base to export")
        movable = [ExportPart(n, m, shape.part_joints[shape.part_of[n]]) for n, m in shape.parts.items() if n != "base"]
        result = export_urdf(shape.parts["base"], movable, dst, shape.recon.T_world_base, self.cfg.export)
        post = self.capture.post
        write_replay(dst, ReplaySpec(K=post.K, T_world_cam=post.T_world_cam, T_world_base=shape.recon.T_world_base,
                                     joint_states={result.joint_names[p.name]: p.joint.delta for p in movable},
                                     observed=self.observed))
        timing["export"] = time.perf_counter() - t
        timing["reconstruction_export"] = timing["reconstruction"] + timing["export"]
        self.urdf = result.urdf
        self.doc["export"] = {"urdf": result.urdf.name, "masses_kg": result.masses_kg,
                              "collision_pieces": result.n_collision_pieces, "decomposition_s": result.decomposition_s,
                              "joints": result.joint_names, "hull_fallback": result.hull_fallback,
                              "notes": result.notes}
        if self.evaluation is not None:
            self.evaluation.metrics["timing_s"] = timing
