"""The only module that wires stages together: object -> simulation -> capture folder (-> later stages)."""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path

import mujoco
import numpy as np

from siam.capture import check_output_folder, write_atomically, write_capture
from siam.errors import InvalidInputError
from siam.objects import generate
from siam.objects.asset import Asset, write_urdf
from siam.objects.external import copy_model_files
from siam.sim.interaction import InteractionConfig, run_interaction
from siam.sim.oracle import handle_grasp, surface_grasp
from siam.sim.render import DepthNoiseConfig
from siam.sim.scene import Scene, build_scene, random_object_pose
from siam.types import CameraIntrinsics, Capture, CaptureMeta, GroundTruth

ROBOT_NAME = "xarm6 (pybullet_data xarm6_with_gripper)"
DEFAULT_DEMO_LAYOUT = [["door"], ["drawer"]]  # rows from the bottom: a door below a drawer
DEFAULT_DEMO_PART = "drawer_1_0"


@dataclass(frozen=True)
class SimulateConfig:
    """Simulate one interaction with an object and write a capture folder (with gt/)."""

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


@dataclass(frozen=True)
class SimulateResult:
    capture_dir: Path
    moved: bool
    reason: str
    moved_fraction: float | None  # |delta| / range of the grasped part
    wall_s: float


def git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).parent)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None


def _jsonable(value):
    if is_dataclass(value):
        return {k: _jsonable(v) for k, v in asdict(value).items()}
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def write_config(folder: Path, config, seed: int | None) -> None:
    """``config.json`` next to every result: resolved config, seed, git commit."""
    doc = {"config": _jsonable(config), "config_type": type(config).__name__, "seed": seed, "git_commit": git_commit(),
           "siam_version": __import__("siam").__version__}
    (Path(folder) / "config.json").write_text(json.dumps(doc, indent=2))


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
    check_output_folder(cfg.out, cfg.overwrite)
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

        out = write_atomically(cfg.out, fill, overwrite=cfg.overwrite)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    fraction = None
    if result.grasped_part is not None:
        j = gt.joint_of(result.grasped_part)
        fraction = abs(j.delta) / j.range if j.range > 0 else None
    return SimulateResult(out, result.moved, result.reason, fraction, time.perf_counter() - t0)


@dataclass(frozen=True)
class DemoConfig:
    """Simulate the default object (a storage cabinet with a drawer and a door) and draw pictures."""

    out: Path = Path("runs/demo")
    """Run folder: capture/ and figures/ go inside."""
    seed: int = 0
    views: int = 8
    depth_noise: bool = True


def demo(cfg: DemoConfig) -> dict[str, Path]:
    """Run the demo; returns the named output paths."""
    from siam.capture import read_capture
    from siam.evaluate.figures import capture_figures

    out = Path(cfg.out)
    sim = simulate(SimulateConfig(out=out / "capture", category="storage", seed=cfg.seed, part=DEFAULT_DEMO_PART,
                                  views=cfg.views, depth_noise=cfg.depth_noise, overwrite=True,
                                  storage_layout=DEFAULT_DEMO_LAYOUT))
    capture = read_capture(sim.capture_dir, with_labels=True)
    figures = capture_figures(capture, out / "figures")
    write_config(out, cfg, cfg.seed)
    paths = {"capture": sim.capture_dir, "urdf": sim.capture_dir / "gt" / "object" / "object.urdf", **figures}
    return {"result": sim, **paths}
