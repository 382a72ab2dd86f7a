"""The only module that wires stages together: object -> simulation -> capture folder -> model."""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Annotated, ClassVar, Literal

import mujoco
import numpy as np
import tyro
from scipy.spatial import cKDTree

from siam import act, evaluate, export, kinematics, perceive, reconstruct
from siam.act import ProposeConfig
from siam.act.figure import draw_candidates
from siam.artifacts import (
    STAGES,
    KinematicModel,
    Perception,
    Reconstruction,
    joint_to_json,
    part_links,
    read_kinematics,
    read_perception,
    read_reconstruction,
    require_same_config,
    write_kinematics,
    write_perception,
    write_reconstruction,
)
from siam.camera import DEPTH_NOISE_REFERENCE_Z2, backproject, depth_noise_level
from siam.capture import read_capture, read_frame_file, read_ground_truth, write_capture
from siam.config_check import check_config
from siam.errors import InconsistentCaptureError, InvalidInputError, NotVisibleError, format_problems
from siam.evaluate.appearance import ExportedModel, render_figure, render_model
from siam.evaluate.figures import capture_figures, mesh_figures, model_figures
from siam.evaluate.report import ObjectEval
from siam.evaluate.scores import ShapeScores
from siam.export import ExportConfig, ExportResult, VerifyConfig, verify
from siam.geometry import joint_transform, rotation_angle_deg
from siam.kinematics import GraspHint, KinematicsConfig
from siam.objects import generate
from siam.objects.asset import Asset, write_urdf
from siam.objects.external import copy_model_files
from siam.outputs import (
    check_output_folder,
    config_doc,
    prepare_run_folder,
    write_atomically,
    write_config,
    write_json,
    write_marker,
)
from siam.perceive import PerceiveConfig, SegmentConfig, without_trajectory
from siam.perceive.cloud import CloudConfig, ObjectCloud, object_cloud
from siam.perceive.flow import FlowConfig
from siam.reconstruct import ReconstructConfig
from siam.registration import align_static, grasp_anchor
from siam.selfcheck import Check, SelfCheckConfig, held_point_checks, replay_checks, trajectory_check
from siam.sim.interaction import InteractionConfig, Recording, run_interaction
from siam.sim.oracle import handle_grasp, surface_grasp
from siam.sim.render import DepthNoiseConfig
from siam.sim.scene import Scene, build_scene, free_object_pose, random_object_pose
from siam.sim.sensor import PoseError, PoseErrorConfig, RealisticDepthConfig, RealisticSensor
from siam.types import (
    SAME_CAMERA_M,
    CameraIntrinsics,
    Capture,
    CaptureMeta,
    GraspProposal,
    GroundTruth,
    JointEstimate,
    RGBDFrame,
)

ROBOT_NAMES = {"fixed": "xarm6 (pybullet_data xarm6_with_gripper)",
               "mobile": "xarm6 (pybullet_data xarm6_with_gripper) on a mobile base with a torso lift"}
DEFAULT_DEMO_LAYOUT = [["door"], ["drawer"]]  # rows from the bottom: a door below a drawer
DEFAULT_DEMO_PART = "drawer_1_0"


@dataclass(frozen=True)
class SimulateConfig:
    """Simulate one interaction with an object and write a capture folder (with gt/)."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"height", "scale", "width"})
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
    """Movable part (link name) to interact with, with ``--grasp oracle``; a random visible one when omitted."""
    grasp: Literal["learned", "heuristic", "random", "oracle"] = "learned"
    """Who decides where to grasp and which way to move: the learned interaction prior, from the
    pre frame alone; a geometry-only heuristic (what protrudes from the front); a random visible
    point and direction; or the oracle, which reads the simulator's ground truth."""
    views: int = 8
    """RGB-D views recorded along the interaction."""
    depth_noise: bool = True
    """Depth through a sensor model (``--noise``); off gives exact depth."""
    noise: Literal["structured", "realistic"] = "structured"
    """The depth sensor model: ``structured``, Gaussian noise growing with depth squared, edge
    dropout and holes (``--structured.*``); or ``realistic``, a D435-like active-stereo camera:
    quantised disparity, stereo shadows, flying pixels, no depth on dark, shiny and grazing
    surfaces, colour a pixel off its depth (``--realistic.*``)."""
    pose_error: bool = False
    """Report camera poses as a real robot knows them: a hand-eye calibration error, constant over
    the capture, and a per-frame repeatability error (``--pose.*``)."""
    width: int = 640
    """Image width of the wrist camera (pixels)."""
    height: int = 480
    """Image height of the wrist camera (pixels)."""
    yaw_deg: float = 0.0
    """Extra rotation of the object about z (external objects whose front is not +x)."""
    scale: float = 1.0
    """Metres per length unit of an external URDF or MJCF (PartNet-Mobility objects are normalised
    to about 1-2 units across; e.g. 0.4 gives a 0.8 m object; 0.01 for a file in centimetres),
    applied before it is placed."""
    overwrite: bool = False
    """Replace an existing output folder (only once the new capture is complete)."""
    storage_layout: list[list[str]] | None = field(default=None, repr=False)
    """Storage only: rows of cells from the bottom, each 'drawer' or 'door'."""
    size: Literal["real", "tabletop"] = "real"
    """Procedural objects at their real dimensions (full-size furniture and appliances, some
    against a wall, small objects on a counter), or scaled to tabletop size as in earlier versions."""
    robot: Literal["mobile", "fixed"] = "mobile"
    """The xArm6 on a mobile base (planar base and torso lift) that drives to the object, which
    stands anywhere at any yaw; or fixed on the floor with the object placed facing it within
    reach, the tabletop world of earlier versions."""
    interaction: InteractionConfig = InteractionConfig()
    structured: DepthNoiseConfig = DepthNoiseConfig()
    realistic: RealisticDepthConfig = RealisticDepthConfig()
    pose: PoseErrorConfig = PoseErrorConfig()
    propose: ProposeConfig = ProposeConfig()
    """How the learned, heuristic and random proposers choose their candidates."""

    def sources(self) -> int:
        return sum(x is not None for x in (self.category, self.urdf, self.mjcf))

    def __post_init__(self) -> None:
        check_config(self, sensor_problems(self.depth_noise, self.noise))


def sensor_problems(depth_noise: bool, noise: str) -> list[str]:
    """What contradicts in the depth settings of ``siam simulate`` and ``siam bench``."""
    return [] if depth_noise or noise == "structured" else \
        [f"--noise {noise}: a depth sensor model, but --no-depth-noise asks for exact depth; give one of them"]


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
    probe = build_scene(_yaw(cfg.yaw_deg), K, urdf=cfg.urdf, mjcf=cfg.mjcf, scale=cfg.scale)
    _set_initial_state(probe, None)
    pts = np.vstack([m.vertices for m in probe.part_meshes().values()])
    return np.stack([pts.min(axis=0), pts.max(axis=0)])


@dataclass(frozen=True)
class _ObjectSource:
    """The object to simulate: its files, name, extent and the procedural asset (None: external)."""

    asset: Asset | None
    urdf: Path | None
    mjcf: Path | None
    name: str
    extent: np.ndarray
    source: str


def _object_source(cfg: SimulateConfig, K: CameraIntrinsics, workdir: Path) -> _ObjectSource:
    """Generate the procedural object into ``workdir``, or describe the external one."""
    if cfg.category is not None:
        options = {"layout": cfg.storage_layout} if cfg.storage_layout is not None else {}
        if options and cfg.category != "storage":
            raise InvalidInputError("storage_layout: only the storage category takes a layout")
        asset = generate(cfg.category, cfg.seed, size=cfg.size, **options)
        return _ObjectSource(asset, write_urdf(asset, workdir), None, asset.name, asset.extent,
                             f"generated:{cfg.category}")
    path = Path(cfg.urdf or cfg.mjcf)
    return _ObjectSource(None, cfg.urdf, cfg.mjcf, path.parent.name + "/" + path.name, _external_extent(cfg, K),
                         f"{'urdf' if cfg.urdf else 'mjcf'}:{path.resolve()}")


def _ground_truth(scene: Scene, result, T_world_object: np.ndarray) -> GroundTruth:
    """Ground truth at the pre-interaction state (the simulation is left at its final state)."""
    final_qpos = scene.data.qpos.copy()
    scene.data.qpos[:] = result.qpos_pre
    mujoco.mj_kinematics(scene.model, scene.data)
    gt = GroundTruth(parts=scene.parts, joints=scene.gt_joints(result.states_before, result.states_after),
                     moved_part=result.grasped_part if result.moved else None, T_world_object=T_world_object,
                     meshes=scene.part_meshes(), view_states=result.view_states,
                     look_states=result.look_states)
    scene.data.qpos[:] = final_qpos
    mujoco.mj_forward(scene.model, scene.data)
    return gt


def _recording(cfg: SimulateConfig) -> Recording:
    """What the camera records. The per-capture draws (the colour-to-depth offset, the hand-eye
    error) come from their own generator; the per-frame ones (depth noise, repeatability) from the
    interaction's, so another sensor model also changes the later draws of the interaction."""
    draws = np.random.default_rng([cfg.seed, 11])
    sensor = None
    if cfg.depth_noise:
        sensor = cfg.structured if cfg.noise == "structured" else RealisticSensor.draw(cfg.realistic, draws)
    pose = PoseError.draw(cfg.pose, draws) if cfg.pose_error else None
    return Recording(cfg.views, sensor, pose)


def _sensor_truth(rec: Recording) -> dict:
    """``gt/sensor.json``: the sensor model and the pose error the capture was made with."""
    return {"depth": None if rec.noise is None else rec.noise.describe(),
            "pose_error": None if rec.pose is None else rec.pose.describe(),
            "frame": "pose error: reported T_world_cam = true T_world_cam @ repeat(frame) @ hand_eye"}


def simulate(cfg: SimulateConfig) -> SimulateResult:
    """Simulate one interaction and write the capture folder ``cfg.out`` (all or nothing).

    Raises:
        InvalidInputError: bad arguments, unknown category, malformed object file.
        UnreachableError: the arm cannot reach the object.
    """
    t0 = time.perf_counter()
    if cfg.sources() != 1:
        raise InvalidInputError("simulate: give exactly one of --category, --urdf, --mjcf")
    if cfg.scale != 1.0 and cfg.category is not None:
        raise InvalidInputError(f"--scale: applies to --urdf and --mjcf objects (procedural objects come at their "
                                f"generated size), got {cfg.scale} with --category {cfg.category}")
    if cfg.part is not None and cfg.grasp != "oracle":
        raise InvalidInputError(f"--part: names a part only the oracle knows; use it with --grasp oracle "
                                f"(got --grasp {cfg.grasp})")
    inputs = [p for p in (cfg.urdf, cfg.mjcf) if p is not None]
    check_output_folder(cfg.out, cfg.overwrite, inputs, kind="capture")
    K = CameraIntrinsics.realsense_like(cfg.width, cfg.height)
    rng = np.random.default_rng(cfg.seed)
    workdir = Path(tempfile.mkdtemp(prefix="siam-object-"))
    try:
        obj = _object_source(cfg, K, workdir)
        place = free_object_pose if cfg.robot == "mobile" else random_object_pose
        T_world_object = place(obj.extent, rng) @ (_yaw(cfg.yaw_deg) if obj.asset is None else np.eye(4))
        scene = build_scene(T_world_object, K, urdf=obj.urdf, mjcf=obj.mjcf, object_name=obj.name, scale=cfg.scale,
                            robot=cfg.robot)
        _set_initial_state(scene, obj.asset)

        grasp_fn = _oracle_grasp_fn(obj, cfg, rng) if cfg.grasp == "oracle" else _proposing_grasp_fn(cfg, rng)
        recording = _recording(cfg)
        result, grasp = run_interaction(scene, grasp_fn, cfg.interaction, rng, recording)
        gt = _ground_truth(scene, result, T_world_object)
        meta = CaptureMeta(robot=ROBOT_NAMES[cfg.robot], object_name=obj.name, grasp_source=grasp.source,
                           moved=result.moved, moved_reason=result.reason, seed=cfg.seed, depth_noise=cfg.depth_noise,
                           sim=True, attempts=tuple(result.attempts), placements=tuple(result.placements))
        capture = Capture(pre=result.pre, post=result.post, views=result.views, trajectory=result.trajectory,
                          grasp=grasp, meta=meta, looks=result.looks)

        def object_files(dst: Path) -> None:
            if obj.asset is not None:
                shutil.copytree(workdir, dst)
            else:
                copy_model_files(Path(obj.urdf or obj.mjcf), dst)

        def fill(folder: Path) -> None:
            write_capture(capture, folder, gt, object_files, obj.source)
            write_json(folder / "gt" / "sensor.json", _sensor_truth(recording))
            write_config(folder, cfg, cfg.seed)

        out = write_atomically(cfg.out, fill, "capture", overwrite=cfg.overwrite, inputs=inputs)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    fraction = None
    if result.grasped_part is not None:
        j = gt.joint_of(result.grasped_part)
        fraction = abs(j.delta) / j.range if j.range > 0 else None
    return SimulateResult(out, result.moved, result.reason, fraction, time.perf_counter() - t0)


def _oracle_grasp_fn(obj: _ObjectSource, cfg: SimulateConfig, rng: np.random.Generator):
    """The oracle: a handle of a generated object, a visible face of an external one's movable
    part (both read from the simulator)."""
    def grasp_fn(s: Scene, pre: RGBDFrame, rigid: tuple[np.ndarray, ...] = (), min_movable=None) -> GraspProposal:
        if obj.asset is not None:
            return handle_grasp(s, obj.asset, pre, rng, cfg.part)
        return surface_grasp(s, pre, rng, cfg.part)
    return grasp_fn


def _proposing_grasp_fn(cfg: SimulateConfig, rng: np.random.Generator):
    """The robot's own proposer: candidates from each new pre frame alone (never the scene), then
    the best one not yet tried at each call. ``rigid``: the points where the robot held the object
    and it moved neither way; the faces they lie on are ruled out (the candidates are proposed again
    when it grows). ``min_movable`` replaces the proposer's threshold for that frame from then on
    (the robot that found no likely movable part on any side, or found every likely one rigid,
    acts on the likeliest). What the prior made of each earlier frame is averaged into the next
    ones (``ProposeConfig.other_views_m``)."""
    proposer = act.Proposer(cfg.grasp, cfg.propose)
    memo: dict = {"pre": None, "rigid": -1, "grasps": [], "tried": [], "min_movable": None, "opinions": [],
                  "cut": (None, None)}  # (frame, its object cloud): each frame is cut once

    def grasp_fn(_scene: Scene, pre: RGBDFrame, rigid: tuple[np.ndarray, ...] = (),
                 min_movable: float | None = None) -> GraspProposal:
        if memo["pre"] is not pre or (min_movable is not None and min_movable != memo["min_movable"]):
            memo.update(pre=pre, rigid=-1, min_movable=min_movable)
        if memo["rigid"] != len(rigid):
            threshold = memo["min_movable"]  # a frame relaxed once stays relaxed
            chosen = proposer if threshold is None else proposer.with_config(min_movable=threshold)
            if memo["cut"][0] is not pre:
                memo["cut"] = (pre, _proposable_object(pre, CloudConfig()))
            obj = memo["cut"][1]
            others = _opinions_besides(memo["opinions"], proposer, pre, obj)
            memo.update(rigid=len(rigid), grasps=chosen.proposals(obj.sampled, obj.dense, pre.T_world_cam, rng, rigid,
                                                                  others))
        fresh = [g for g in memo["grasps"] if not any(np.linalg.norm(g.point - t) < 1e-3 for t in memo["tried"])]
        grasp = (fresh or memo["grasps"])[0]
        memo["tried"].append(grasp.point.copy())
        return grasp
    return grasp_fn


def _opinions_besides(opinions: list[tuple[RGBDFrame, act.ViewOpinion]], proposer: act.Proposer, frame: RGBDFrame,
                      obj: ObjectCloud) -> tuple[act.ViewOpinion, ...]:
    """What the prior made of the frames before ``frame`` (``frame``'s own, from its object cloud
    ``obj``, added to ``opinions`` the first time it comes, even when it offers no grasp: a side
    that shows nothing movable there is evidence too)."""
    if proposer.method != "learned" or proposer.cfg.other_views_m <= 0:
        return ()
    if not any(f is frame for f, _ in opinions):
        opinions.append((frame, proposer.opinion(obj.sampled, frame.T_world_cam)))
    return tuple(o for f, o in opinions if f is not frame and o is not None)


def propose_on_frame(proposer: act.Proposer, frame: RGBDFrame, cloud: CloudConfig, rng: np.random.Generator,
                     rigid: tuple[np.ndarray, ...] = ()) -> list[GraspProposal]:
    """Ranked grasps from one frame, its labels (simulation only) stripped first."""
    obj = _proposable_object(frame, cloud)
    return proposer.proposals(obj.sampled, obj.dense, frame.T_world_cam, rng, rigid)


def _candidates_on_frame(proposer: act.Proposer, frame: RGBDFrame, cloud: CloudConfig, rng) -> list[act.Candidate]:
    obj = _proposable_object(frame, cloud)
    return proposer.candidates(obj.sampled, obj.dense, frame.T_world_cam, rng)


def _proposable_object(frame: RGBDFrame, cloud: CloudConfig) -> ObjectCloud:
    """The object cut out of ``frame`` with its labels (simulation only) stripped first."""
    try:
        return object_cloud(replace(frame, labels=None), cloud, "pre frame")
    except InvalidInputError as exc:
        raise NotVisibleError(f"nothing to propose on: {exc}") from exc


@dataclass(frozen=True)
class ProposeCommandConfig:
    """Propose where to grasp and how to move, from one RGB-D view (a capture's pre frame, or a
    ``frame.json``), without touching anything: ranked candidates as JSON and a picture."""

    source: tyro.conf.Positional[Path]
    """A capture folder (its pre frame), a folder with frame.json, or a frame.json file."""
    out: Path = Path("runs/propose")
    """Output folder: proposals.json, proposals.png, config.json."""
    grasp: Literal["learned", "heuristic", "random"] = "learned"
    """The proposer: the learned interaction prior, the geometry-only heuristic, or random."""
    seed: int = 0
    """Seeds the random proposer (the others are deterministic)."""
    overwrite: bool = False
    """Replace ``--out`` when it is a proposals folder siam wrote."""
    propose: ProposeConfig = ProposeConfig()
    cloud: CloudConfig = CloudConfig()
    """How the object is cut out of the frame (``--cloud.floor-z`` for a robot whose floor is not z = 0)."""

    def __post_init__(self) -> None:
        check_config(self)


def _read_any_frame(source: Path) -> RGBDFrame:
    source = Path(source)
    if source.is_dir() and (source / "capture.json").is_file():
        return read_capture(source).pre
    if source.is_dir():
        if not (source / "frame.json").is_file():
            raise InvalidInputError(f"{source}: expected a capture folder (capture.json) or a frame folder "
                                    "(frame.json); found neither")
        source = source / "frame.json"
    if not source.is_file():
        raise InvalidInputError(f"{source}: does not exist")
    return read_frame_file(source)


def propose_command(cfg: ProposeCommandConfig) -> dict:
    """Run ``siam propose``: write the ranked candidates and their picture; returns the JSON document."""
    check_output_folder(cfg.out, cfg.overwrite, [cfg.source], kind="proposals")
    frame = _read_any_frame(cfg.source)
    proposer = act.Proposer(cfg.grasp, cfg.propose)
    t0 = time.perf_counter()
    candidates = _candidates_on_frame(proposer, frame, cfg.cloud, np.random.default_rng(cfg.seed))
    seconds = time.perf_counter() - t0
    doc = {"source": str(cfg.source), "grasp_source": proposer.source.value, "frame": "world frame of the frame's "
           "T_world_cam; metres", "propose_s": round(seconds, 4),
           "candidates": [c.to_json(rank) for rank, c in enumerate(candidates, 1)]}

    def fill(folder: Path) -> None:
        write_json(folder / "proposals.json", doc)
        draw_candidates(frame, candidates, folder / "proposals.png")
        write_config(folder, cfg, cfg.seed)

    write_atomically(cfg.out, fill, "proposals", overwrite=cfg.overwrite, inputs=[cfg.source])
    return doc


@dataclass(frozen=True)
class DemoConfig:
    """Simulate the default object (a storage cabinet with a drawer and a door), model it, export
    and verify its URDF, draw pictures."""

    out: Path = Path("runs/demo")
    """Run folder: capture/, model/ and figures/ go inside."""
    seed: int = 0
    """Seeds the object, its pose, the interaction and the depth noise."""
    views: int = 8
    """RGB-D views recorded along the interaction."""
    depth_noise: bool = True
    """Structured-light depth noise (off gives exact depth)."""
    grasp: Literal["learned", "heuristic", "random", "oracle"] = "oracle"
    """Who decides where to grasp (``siam simulate --grasp``): the oracle pulls the drawer by its
    handle; with ``learned`` the prior chooses (with seed 0 the door, and the self-check refuses
    that model)."""

    def __post_init__(self) -> None:
        check_config(self)


def demo(cfg: DemoConfig) -> dict:
    """Run the demo: simulate, model, verify; returns the named outputs."""
    out = prepare_run_folder(Path(cfg.out), kind="demo")
    part = DEFAULT_DEMO_PART if cfg.grasp == "oracle" else None
    sim = simulate(SimulateConfig(out=out / "capture", category="storage", seed=cfg.seed, part=part, grasp=cfg.grasp,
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


# --- modelling: capture -> perceive -> kinematics -> reconstruct -> export (-> evaluate) ------


@dataclass(frozen=True)
class StageConfigs:
    """The settings of every modelling stage; ``siam model`` and ``siam bench`` take them, as
    ``--cloud.*``, ``--flow.*``, ``--segment.*``, ``--kinematics.*``, ``--reconstruct.*``,
    ``--export.*`` and ``--selfcheck.*``."""

    cloud: CloudConfig = CloudConfig()
    flow: FlowConfig = FlowConfig()
    segment: SegmentConfig = SegmentConfig()
    kinematics: KinematicsConfig = KinematicsConfig()
    reconstruct: ReconstructConfig = ReconstructConfig()
    export: ExportConfig = ExportConfig()
    selfcheck: SelfCheckConfig = SelfCheckConfig()


def stage_configs(cfg: StageConfigs) -> StageConfigs:
    """The stage settings of a configuration that carries them (a model or benchmark run)."""
    return StageConfigs(**{f.name: getattr(cfg, f.name) for f in fields(StageConfigs)})


Stage = Literal["perceive", "kinematics", "reconstruct", "export"]


@dataclass(frozen=True, kw_only=True)
class ModelConfig(StageConfigs):
    """Model an articulated object from one capture folder."""

    capture: tyro.conf.Positional[Path]
    """Capture folder written by ``siam simulate``, ``siam import`` or a robot."""
    out: Path = Path("runs/model")
    """Model folder: model.json, the URDF, stages/, figures/, metrics.json (when the capture has gt/)."""
    overwrite: bool = False
    """Replace ``--out`` when it is a model folder siam wrote (never the capture, nor a folder
    holding files siam did not write)."""
    from_stage: Annotated[Stage, tyro.conf.arg(name="from")] = "perceive"
    """Re-run from this stage, reading the earlier stages' artifacts from ``--reuse`` (the result
    is the one a full run gives)."""
    reuse: Path | None = None
    """Model folder whose stages/ artifacts ``--from`` reads (default: ``--out``, which is then
    replaced and so needs ``--overwrite``)."""
    figures: bool = True
    """Draw the flow, proposals, joints and meshes over the pre image (figures/)."""
    shape: bool = True
    """Reconstruct the part meshes and export the URDF (off: perception and kinematics only)."""
    accept_inconsistent: bool = False
    """Write the model even when it does not explain its capture (the failed checks are recorded
    in model.json under ``consistency``); otherwise such a capture is an error."""
    noise_aware: bool = True
    """Widen the scene flow's evidence tolerance by 1 sigma of the depth noise measured in this
    capture (``--flow.static-threshold-z2``): the pre and post frames, from one camera pose, agree
    on the static scene to within the sensor's noise. Where that noise is above the level the
    other depth-squared tolerances were set for (sigma = 2 mm x depth^2), scale them too (the floor
    margin, the carving margin, the replay check's surface tolerance) and widen the flow's vote on
    undecided points to 3 point spacings (``--flow.tie-spacings``). Recorded in model.json
    (``depth noise``)."""
    align_post: bool = True
    """Lay the post frame onto the pre frame on the static scene before modeling (a few mm and
    tenths of a degree at most, from the floor, walls and the object's body): a real robot that
    comes back to its observation pose is off by its repeatability. The correction is recorded in
    model.json (the ``post alignment`` record); one beyond 1 cm or 1 degree, or where the scene
    does not pin it down (a small object on a bare floor could slide), is not applied and says so."""
    without_trajectory: bool = False
    """Model from the clouds alone, for a robot that logs no end-effector trajectory (or to ignore
    the one it logged): no grasp-path motion hypotheses, no grasp pin, no held-point checks, no
    views fused during the interaction. Less accurate: see the benchmark's no-trajectory row."""
    gt_flow: bool = False
    """Stage isolation: feed the simulator's true flow to segmentation and kinematics (needs gt/)."""
    gt_segmentation: bool = False
    """Stage isolation: feed the true part masks to kinematics (needs gt/)."""

    def __post_init__(self) -> None:
        check_config(self)

    @property
    def stages(self) -> StageConfigs:
        return stage_configs(self)

    @property
    def perceive(self) -> PerceiveConfig:
        cfg = PerceiveConfig(self.cloud, self.flow, self.segment, self.gt_flow, self.gt_segmentation)
        return without_trajectory(cfg) if self.without_trajectory else cfg


@dataclass(frozen=True)
class ModelResult:
    """Everything ``model`` computed, for callers that go on (benchmarks, export)."""

    out: Path
    perception: Perception
    kinematics: KinematicModel
    reconstruction: Reconstruction | None
    timing_s: dict[str, float]
    evaluation: ObjectEval | None
    urdf: Path | None = None  # the exported URDF inside ``out``

    @property
    def joints(self) -> dict[int, JointEstimate]:
        return self.kinematics.joints

    @property
    def shape_metrics(self) -> ShapeScores | None:
        return None if self.evaluation is None else self.evaluation.metrics.shape


def model(cfg: ModelConfig) -> ModelResult:
    """Capture folder -> part proposals, joints, part meshes and URDF, written to ``cfg.out``
    (all or nothing); from ``cfg.from_stage`` on, with the earlier artifacts read back.

    Raises:
        CaptureFormatError: the capture folder is missing files or inconsistent.
        InvalidInputError: too few object points, bad depth, isolation flags without gt/, an
            artifact to reuse that is missing or was made with another configuration.
        InconsistentCaptureError: the model does not explain its capture (``siam.selfcheck``).
        NoMotionError: nothing moved between the pre and post frames.
    """
    folder, start, reuse = Path(cfg.capture), STAGES.index(cfg.from_stage), Path(cfg.reuse or cfg.out)
    inputs = [folder, cfg.stages.segment.weights_file] + ([reuse] if start and reuse != Path(cfg.out) else [])
    check_output_folder(cfg.out, cfg.overwrite, inputs, kind="model")
    if start:
        _check_reuse(cfg, folder, reuse)
    t = time.perf_counter()
    capture, gt, checks = _read_for_model(cfg, folder)
    cfg, noise = _noise_aware(cfg, capture)
    checks.append(noise)
    timing = {"read": time.perf_counter() - t}
    what = str(folder)

    perception = _stage(start > 0, lambda: read_perception(reuse), lambda: perceive.run(capture, gt, cfg.perceive, what),
                        config_doc(cfg.perceive), "perceive", reuse)
    timing |= perception.timing_s
    _require_consistent(checks, cfg, folder)  # after "nothing moved", the likelier diagnosis

    grasp = GraspHint(grasp_anchor(capture.trajectory) if cfg.perceive.flow.use_trajectory else None,
                      cfg.stages.flow.grasp_pin, cfg.stages.flow.grasp_tolerance)
    kin = _stage(start > 1, lambda: read_kinematics(reuse), lambda: kinematics.run(perception, grasp, cfg.stages.kinematics),
                 kinematics.config_of(grasp, cfg.stages.kinematics), "kinematics", reuse)
    timing |= kin.timing_s
    timing["flow_segmentation_kinematics"] = timing["flow"] + timing["segmentation"] + timing["kinematics"]
    checks += _replay_checks(perception, kin, capture, cfg.stages.selfcheck)
    _require_consistent(checks, cfg, folder)

    recon = _reconstruction(cfg, capture, perception, kin, reuse, start, timing) if cfg.shape else None
    written = _ModelFolder(cfg, capture, gt, perception, kin, recon, checks, timing)
    out = write_atomically(cfg.out, written.fill, "model", overwrite=cfg.overwrite, inputs=inputs)
    urdf = out / written.urdf.name if written.urdf is not None else None
    return ModelResult(out, perception, kin, recon, timing, written.evaluation, urdf)


def _check_reuse(cfg: ModelConfig, folder: Path, reuse: Path) -> None:
    """``--from`` reads a model folder siam wrote, of this capture."""
    doc_path = reuse / "model.json"
    if not doc_path.is_file():
        raise InvalidInputError(f"--reuse {reuse}: expected a model folder written by siam model (with model.json "
                                f"and stages/), got {'no folder' if not reuse.exists() else 'none'}")
    made_from = Path(json.loads(doc_path.read_text()).get("capture", ""))
    if made_from.resolve() != folder.resolve():
        raise InvalidInputError(f"{doc_path}: capture: the model folder to reuse was made from {made_from}, not "
                                f"from {folder}")
    if STAGES.index(cfg.from_stage) >= STAGES.index("reconstruct") and not cfg.shape:
        raise InvalidInputError(f"--from {cfg.from_stage}: re-running the shape stages needs --shape")


def _stage(reuse_it: bool, read, compute, config_now: dict, stage: str, reuse: Path):
    """A stage's artifact: read back from ``reuse`` (made with the configuration asked for now), or
    computed."""
    if not reuse_it:
        return compute()
    artifact = read()
    require_same_config(artifact.config, config_now, stage, reuse)
    return artifact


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
    capture, alignment = _align_post(capture) if cfg.align_post else (capture, None)
    checks = [] if cfg.without_trajectory else _held_checks(capture, cfg.stages.selfcheck)
    checks += [] if alignment is None else [alignment]
    # The trajectory and the pre frame stand alone; the post frame is judged after the flow, so
    # that a part that did not move is reported as such.
    _require_consistent([c for c in checks if c.name in ("trajectory", "held point, pre")], cfg, folder)
    gt = read_ground_truth(folder, load_meshes=cfg.shape) if has_gt else None  # meshes for the Chamfer distance
    return capture, gt, checks


def _noise_aware(cfg: ModelConfig, capture: Capture) -> tuple[ModelConfig, Check]:
    """``cfg`` with its depth-squared tolerances scaled to the noise measured in ``capture`` (see
    ``ModelConfig.noise_aware``), and a record of it."""
    level = depth_noise_level(capture.pre, capture.post)
    scale = 1.0 if level is None or not cfg.noise_aware else max(1.0, level / DEPTH_NOISE_REFERENCE_Z2)
    measured = "not measured (under 1,000 pixels both frames read)" if level is None else \
        f"sigma = {level * 1000:.2f} mm x depth^2 between the pre and post frames"
    detail = f"depth noise {measured}; depth-squared tolerances x {scale:.2f}" + ("" if cfg.noise_aware else
                                                                                  " (--no-noise-aware)")
    if level is None or not cfg.noise_aware:
        return cfg, Check("depth noise", True, None if level is None else level * 1000,
                          DEPTH_NOISE_REFERENCE_Z2 * 1000, "mm/m^2", detail)
    flow = replace(cfg.flow, static_threshold_z2=max(cfg.flow.static_threshold_z2, FLOW_NOISE_SIGMAS * level))
    if scale > 1.0:
        flow = replace(flow, tie_spacings=max(cfg.flow.tie_spacings, FLOW_TIE_SPACINGS))
    detail += (f", scene-flow evidence tolerance {flow.static_threshold * 1000:.0f} mm + "
               f"{flow.static_threshold_z2 * 1000:.1f} mm x depth^2"
               + (f", undecided points voted within {flow.tie_spacings:g} point spacings" if scale > 1.0 else ""))
    check = Check("depth noise", True, level * 1000, DEPTH_NOISE_REFERENCE_Z2 * 1000, "mm/m^2", detail)
    scaled = replace(cfg, cloud=replace(cfg.cloud, floor_margin_z2=cfg.cloud.floor_margin_z2 * scale), flow=flow,
                     reconstruct=replace(cfg.reconstruct,
                                         carve_margin_per_m2=cfg.reconstruct.carve_margin_per_m2 * scale),
                     selfcheck=replace(cfg.selfcheck, replay_surface_z2=cfg.selfcheck.replay_surface_z2 * scale))
    return scaled, check


# The scene flow's evidence tolerance widens by this many sigmas of the measured depth noise, on
# top of its fixed 8 mm, at any noise level (the structured sensor's sigma is 7 mm at 2.2 m, where
# a fixed 8 mm read a fifth of a full-size door that swung towards the camera as "seen past",
# so not moved): without it a far, noisy surface that stood still reads as moved or gone
# about half of the time (a 2 m door split in two). Measured on 20 realistic captures: 1 sigma
# gave AP50 moved 100 / 83 (seen / unseen), 1.5 and 3 sigma tie more of the slow points near a
# hinge or along a drawer as still (docs/benchmarks.md).
FLOW_NOISE_SIGMAS = 1.0
# ... and the points it leaves undecided take the vote of decided ones within this many point
# spacings (``--flow.tie-spacings``): 1 sigma alone left a full-size table's drawer half still and
# the self-check refused it; with both, 20 of 20 realistic captures found the moved part.
FLOW_TIE_SPACINGS = 3.0

ALIGN_MAX_M, ALIGN_MAX_DEG, ALIGN_MIN_CONDITIONING = 0.01, 1.0, 0.02


def _align_post(capture: Capture) -> tuple[Capture, Check]:
    """The capture with its post frame laid onto the pre frame on the static scene, when the
    correction is small, the scene pins it down and the post camera stays where the pre camera
    was (see ``ModelConfig.align_post``), and a record of it."""
    pre, _ = backproject(capture.pre)
    post, _ = backproject(capture.post)
    T, share, conditioning = align_static(post, pre)
    T_post = T @ capture.post.T_world_cam
    moved = float(np.linalg.norm(T_post[:3, 3] - capture.post.T_world_cam[:3, 3]))
    angle = float(rotation_angle_deg(T[:3, :3]))
    apart = float(np.linalg.norm(T_post[:3, 3] - capture.pre.T_world_cam[:3, 3]))
    refusals = [why for bad, why in (
        (conditioning < ALIGN_MIN_CONDITIONING, "the scene does not pin it down (it could slide)"),
        (moved > ALIGN_MAX_M or angle > ALIGN_MAX_DEG, f"beyond {ALIGN_MAX_M * 1000:.0f} mm or {ALIGN_MAX_DEG:g} deg"),
        (apart >= SAME_CAMERA_M, f"it would put the post camera {SAME_CAMERA_M * 100:g} cm or more from the pre camera"))
        if bad]
    outcome = "applied" if not refusals else f"NOT applied ({'; '.join(refusals)}): left as recorded"
    detail = (f"post camera moved {moved * 1000:.1f} mm and turned {angle:.2f} deg onto the pre frame ({share:.0%} of "
              f"its points within 2 cm, conditioning {conditioning:.3f}); {outcome}")
    check = Check("post alignment", True, moved * 1000, ALIGN_MAX_M * 1000, "mm", detail)
    if refusals:
        return capture, check
    return replace(capture, post=replace(capture.post, T_world_cam=T_post)), check


def _held_checks(capture: Capture, cfg: SelfCheckConfig) -> list[Check]:
    """The trajectory is usable and its held point lies on the surfaces observed then."""
    checks = [trajectory_check(capture.trajectory, cfg)]
    if checks[0].passed:
        checks += held_point_checks(capture.trajectory, capture.pre, capture.post, capture.views, cfg)
    return checks


def _replay_checks(p: Perception, kin: KinematicModel, capture: Capture, cfg: SelfCheckConfig) -> list[Check]:
    """Replay the parts' joints between the dense pre and post clouds, each dense pre point
    moving with the part of its nearest sampled point."""
    part_of = kin.part_labels[cKDTree(p.points).query(p.dense_pre)[1]]
    motions = {part: joint_transform(e.type, e.axis, e.origin, e.delta) for part, e in kin.part_joints.items()}
    return replay_checks(p.dense_pre, part_of, motions, capture.pre, p.dense_post, capture.post, cfg)


def _require_consistent(checks: list[Check], cfg: ModelConfig, folder: Path) -> None:
    failed = [c for c in checks if not c.passed]
    if failed and not cfg.accept_inconsistent:
        raise InconsistentCaptureError(format_problems(
            f"{folder}: the model does not explain its capture (pass --accept-inconsistent to write it anyway)",
            [c.message() for c in failed]))


def _reconstruction(cfg: ModelConfig, capture: Capture, perception: Perception, kin: KinematicModel, reuse: Path,
                    start: int, timing: dict[str, float]) -> Reconstruction:
    t = time.perf_counter()
    recon = _stage(start > 2, lambda: read_reconstruction(reuse),
                   lambda: reconstruct.run(capture, perception, kin, cfg.stages.reconstruct),
                   reconstruct.config_of(capture, cfg.stages.reconstruct), "reconstruct", reuse)
    timing["reconstruction"] = recon.timing_s.get("total", time.perf_counter() - t)
    return recon


@dataclass
class _ModelFolder:
    """Everything ``model`` writes; :meth:`fill` writes it into a new folder (the export, the
    scores and model.json are made there)."""

    cfg: ModelConfig
    capture: Capture
    gt: GroundTruth | None
    perception: Perception
    kin: KinematicModel
    recon: Reconstruction | None
    checks: list[Check]
    timing: dict[str, float]
    urdf: Path | None = None
    evaluation: ObjectEval | None = None

    def fill(self, dst: Path) -> None:
        cfg, p, kin, recon = self.cfg, self.perception, self.kin, self.recon
        exported = self._export(dst) if recon is not None else None
        looks = _exported_model(exported, recon, kin)
        # One render of the written model serves the appearance score and the figure.
        renders = None if looks is None or (self.gt is None and not cfg.figures) else \
            render_model(looks, self.capture.pre, self.capture.post)
        if self.gt is not None:
            failed = [c.name for c in self.checks if not c.passed]
            self.evaluation = evaluate.run(p, kin, recon, self.gt, self.timing, failed, self.capture, renders)
            write_json(dst / "metrics.json", self.evaluation.metrics.to_json())
        write_json(dst / "model.json", model_doc(cfg, p, kin, recon, exported, self.checks, self.timing))
        write_perception(dst, p)
        write_kinematics(dst, kin)
        if recon is not None:
            write_reconstruction(dst, recon)
        if cfg.figures:
            model_figures(self.capture.pre, p.points, p.flow, kin.proposals, kin.moving, kin.joints, dst / "figures")
            if recon is not None and recon.parts:
                meshes = {name: recon.parts[k] for name, k in part_links(recon).items()}
                mesh_figures(self.capture.pre, meshes, dst / "figures")
            if renders is not None:
                render_figure(renders, self.capture.pre, self.capture.post, dst / "figures" / "model_render.png")
        write_config(dst, cfg, None)

    def _export(self, dst: Path) -> ExportResult:
        t = time.perf_counter()
        noise = next((c.value for c in self.checks if c.name == "depth noise"), None) if self.cfg.noise_aware else None
        result = export.run(self.recon, self.kin, self.capture.post, self.perception.dense_post, dst,
                            self.cfg.stages.export, what=str(self.cfg.capture),
                            depth_noise_z2=None if noise is None else noise / 1000)
        self.timing["export"] = time.perf_counter() - t
        self.timing["reconstruction_export"] = self.timing["reconstruction"] + self.timing["export"]
        self.urdf = result.urdf
        return result


def _exported_model(exported: ExportResult | None, recon: Reconstruction | None, kin: KinematicModel
                    ) -> ExportedModel | None:
    """The written URDF as the appearance score renders it (None: nothing was exported)."""
    if exported is None or recon is None:
        return None
    states = {exported.joint_names[name]: kin.part_joints[k].delta for name, k in part_links(recon).items()
              if name != "base"}
    return ExportedModel(exported.urdf, recon.T_world_base, states)


def model_doc(cfg: ModelConfig, p: Perception, kin: KinematicModel, recon: Reconstruction | None,
              exported: ExportResult | None, checks: list[Check], timing: dict[str, float]) -> dict:
    """``model.json``: what each stage found, the self-check, the times."""
    proposals = kin.proposals
    doc = {
        "capture": str(cfg.capture),
        "n_points": len(p.points),
        "flow": p.flow_summary,
        "segmentation": {"source": p.segmentation_source},
        "parts": [{"proposal": k, "semantic": proposals.semantic[k].value,
                   "network_semantic": kin.network_semantic[k].value, "score": float(proposals.scores[k]),
                   "n_points": int(proposals.masks[k].sum()), "moving": bool(kin.moving[k]),
                   "joint": joint_to_json(kin.joints.get(k)), "joint_error": kin.failures.get(k),
                   "joint_refinement": kin.refinements.get(k)}
                  | ({"merged_from_proposals": kin.merged_from[k]} if k in kin.merged_from else {})
                  for k in range(len(proposals.scores))],
        "timing_s": timing,
        "stages": {"from": cfg.from_stage, "reused": list(STAGES[:STAGES.index(cfg.from_stage)]),
                   "reused_from": None if cfg.from_stage == "perceive" else str(cfg.reuse or cfg.out)},
        "consistency": {"passed": all(c.passed for c in checks), "accepted_inconsistent": cfg.accept_inconsistent,
                        "trajectory": "ignored (--without-trajectory)" if cfg.without_trajectory else "used",
                        "checks": [c.to_json() for c in checks]},
    }
    if not kin.moving.any():
        doc["warning"] = "no proposal follows the observed motion; no joint was estimated"
    if recon is not None:
        links = part_links(recon)
        doc["reconstruction"] = {
            "voxel_m": recon.voxel, "frames": recon.frames, "notes": recon.notes, "timing_s": recon.timing_s,
            "T_world_base": recon.T_world_base.tolist(), "extent_m": recon.extent.tolist(),
            "parts": {n: {"proposals": kin.groups.get(k, []), "volume_m3": float(recon.parts[k].volume),
                          "watertight": bool(recon.parts[k].is_watertight and recon.parts[k].is_winding_consistent)}
                      for n, k in links.items()}}
    if exported is not None:
        doc["export"] = {"urdf": exported.urdf.name, "masses_kg": exported.masses_kg,
                         "collision_pieces": exported.n_collision_pieces, "decomposition_s": exported.decomposition_s,
                         "joints": exported.joint_names, "hull_fallback": exported.hull_fallback,
                         "notes": exported.notes}
    return doc
