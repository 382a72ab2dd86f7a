"""Training data: pairs for the segmentation network (one object, one camera, two joint states),
and single views for the interaction prior (``--split prior``).

As the paper renders its training pairs, no arm moves here: the object is posed as ``siam
simulate`` would pose it, the camera stands where the observation pose would put it (random
elevation, azimuth and distance), one movable part is set forward by 10-40% of its range, and both
states are rendered with the same depth noise model. Each pair stores the sampled pre cloud, the
true flow, and per-point part, joint-type and instance labels. Seen categories only.

A prior view is what the robot has before it touches anything: the object stands where ``siam
simulate`` would put it for the mobile robot (any yaw), the camera looks at it from any side
(mostly its front), and the per-point targets come from the simulator: movable or not, joint type,
the direction the point moves when its part opens, and graspability (handles; on a hinged part the
faces that open towards the camera, more the farther from the hinge; on a sliding part its front).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import mujoco
import numpy as np

from siam.camera import opengl_to_opencv
from siam.config_check import check_config
from siam.errors import InvalidInputError
from siam.geometry import apply, joint_transform
from siam.objects.asset import write_urdf
from siam.objects.registry import SEEN, generate
from siam.outputs import config_doc, prepare_run_folder, save_npz, write_config, write_json, write_marker
from siam.perceive.cloud import CloudConfig, object_cloud
from siam.sim.interaction import fit_distance, look_at_camera
from siam.sim.oracle import opening_direction
from siam.sim.render import DepthNoiseConfig, FrameRenderer, Sensor
from siam.sim.scene import build_scene, free_object_pose, random_object_pose
from siam.sim.sensor import RealisticDepthConfig, RealisticSensor
from siam.tasks import Task, default_workers, run_tasks
from siam.types import CameraIntrinsics, JointType

TRAIN_SEED_BASE = 0  # test seeds start at 1_000_000 (siam.bench.TEST_SEED_BASE)
SEMANTIC = {None: 0, JointType.REVOLUTE: 1, JointType.PRISMATIC: 2}


@dataclass(frozen=True)
class GenerateConfig:
    """``siam generate``: render training pairs for the segmentation network."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"height", "n", "pairs_per_object", "width"})
    SHARES: ClassVar[frozenset[str]] = frozenset({"built_in_share", "tall_share"})

    out: Path
    """Output folder (pairs.npz and config.json)."""
    split: Literal["train", "val", "prior"] = "train"
    """train uses seeds from 0, val from 500,000 (segmentation pairs); prior: single views for the
    interaction prior, seeds from 0 (views.npz). All only the seen categories."""
    n: int = 1000
    """Number of pairs (views for --split prior)."""
    pairs_per_object: int = 6
    """Pairs rendered from each generated object (other camera, part and motion)."""
    width: int = 640
    """Image width (pixels)."""
    height: int = 480
    """Image height (pixels)."""
    depth_noise: bool = True
    """Depth through a sensor model (off gives exact depth)."""
    noise: Literal["structured", "realistic"] = "structured"
    """The depth sensor model, as ``siam simulate --noise``: structured (what the shipped segmenter
    was trained on), or the D435-like realistic one (each object its own colour-to-depth offset)."""
    size: Literal["tabletop", "real", "mixed"] = "tabletop"
    """Object size: tabletop (what the shipped segmenter was trained on), real dimensions, or
    mixed (every other object real)."""
    built_in_share: float = 0.0
    """--split prior: the share of real-size safes, dishwashers and cabinets built into a stretch of
    plain wall flush with their front (``furniture.surround``), as a wall safe, an integrated
    appliance or a door in its wall are; 0 (the shipped prior's data) builds none in."""
    tall_share: float = 0.0
    """--split prior: the share of real-size storage drawn as a tall unit instead (a pantry
    cabinet or wardrobe, 1.8-2.2 m, full-height doors: ``storage.generate(tall_seed=...)``); 0
    draws none, as every dataset made before the option."""
    first_object: int = 0
    """Objects from this one on, in seed order (another dataset of other objects: a dataset of
    ``--n`` views from 0 takes about n / 6 objects)."""
    overwrite: bool = False
    """Recompute every object of an existing dataset folder, replacing its results as they are
    recomputed (default: a re-run keeps the objects already rendered with the same settings)."""
    workers: int = field(default_factory=default_workers)
    """Worker processes of the local dask cluster (on 127.0.0.1), one object each at a time; 0
    renders in this process, without dask. The dataset does not depend on it."""
    scheduler: str | None = None
    """Address of an existing dask scheduler to render the objects on instead of a local cluster."""

    def __post_init__(self) -> None:
        check_config(self)
        for name in ("built_in_share", "tall_share"):
            if self.split != "prior" and getattr(self, name):
                raise InvalidInputError(f"--{name.replace('_', '-')}: only for --split prior, got --split {self.split}")


def _place_camera(scene, T_world_cam: np.ndarray) -> None:
    """Put the wrist camera at ``T_world_cam`` (OpenCV) by rewriting its mount on the hand."""
    m, d = scene.model, scene.data
    cam = scene.arm.camera
    body = m.cam_bodyid[cam]
    R_b, p_b = d.xmat[body].reshape(3, 3), d.xpos[body]
    T_gl = opengl_to_opencv(T_world_cam)  # the conversion is its own inverse
    m.cam_pos[cam] = R_b.T @ (T_gl[:3, 3] - p_b)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (R_b.T @ T_gl[:3, :3]).ravel())
    m.cam_quat[cam] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)


def _random_camera(scene, rng: np.random.Generator) -> np.ndarray:
    pts = np.vstack([mesh.vertices for mesh in scene.part_meshes().values()])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2
    toward = -center.copy()
    toward[2] = 0.0
    toward /= np.linalg.norm(toward)
    yaw = rng.uniform(-0.35, 0.35)
    c, s = np.cos(yaw), np.sin(yaw)
    toward = np.array([c * toward[0] - s * toward[1], s * toward[0] + c * toward[1], 0.0])
    e = np.radians(rng.uniform(22.0, 55.0))
    direction = np.cos(e) * toward + np.array([0.0, 0.0, np.sin(e)])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    dist = fit_distance(scene.K, corners, center, direction, margin=0.9) * rng.uniform(1.0, 1.25)
    return look_at_camera(center + dist * direction, center + rng.normal(0, 0.02, 3))


def _pairs_of_object(category: str, seed: int, n_pairs: int, K: CameraIntrinsics, noise: Sensor | None,
                     rng: np.random.Generator, workdir: Path, size: str = "tabletop") -> list[dict]:
    asset = generate(category, seed, size=size)
    urdf = write_urdf(asset, workdir / f"{category}_{seed}")
    # The arm is hidden and the camera placed directly: the fixed arm keeps the scene small.
    scene = build_scene(random_object_pose(asset.extent, rng), K, urdf=urdf, object_name=asset.name, robot="fixed")
    m, d = scene.model, scene.data
    robot_geoms = np.isin(m.geom_bodyid, list(scene.arm.bodies))
    m.geom_rgba[robot_geoms, 3] = 0.0  # the arm is not part of a training pair
    base_q = d.qpos.copy()
    for j in scene.part_joint.values():
        name = m.joint(j).name.removeprefix("object/")
        if name in asset.initial_state:
            base_q[m.jnt_qposadr[j]] = asset.initial_state[name]
    d.qpos[:] = base_q
    mujoco.mj_forward(m, d)
    # Axes and anchors at the base state, where every pair starts (the state values are unused).
    still = {p: 0.0 for p in scene.part_joint}
    gt_joints = {jj.part: jj for jj in scene.gt_joints(still, still)}
    renderer = FrameRenderer(scene)
    pairs = []
    try:
        for _ in range(n_pairs):
            d.qpos[:] = base_q
            mujoco.mj_forward(m, d)
            part = int(rng.choice(sorted(scene.part_joint)))
            j = scene.part_joint[part]
            adr = m.jnt_qposadr[j]
            lo, hi = m.jnt_range[j]
            s0 = float(np.clip(d.qpos[adr], lo, hi))
            # Open away from the nearer limit, by 10-40% of the range (the interaction protocol).
            direction = 1.0 if hi - s0 >= s0 - lo else -1.0
            s1 = float(np.clip(s0 + direction * rng.uniform(0.1, 0.4) * (hi - lo), lo, hi))
            _place_camera(scene, _random_camera(scene, rng))
            pre = renderer.render(0.0, rng, noise)
            d.qpos[adr] = s1
            mujoco.mj_forward(m, d)
            post = renderer.render(1.0, rng, noise)
            try:
                cloud = object_cloud(pre, CloudConfig()).sampled
                object_cloud(post, CloudConfig())
            except InvalidInputError:
                continue  # the object is out of view from this camera: draw another pair
            gj = gt_joints[part]
            T = joint_transform(gj.type, gj.axis, gj.origin, s1 - s0)
            labels = cloud.labels
            moved = labels == part
            if moved.sum() < 20:
                continue  # the part is hidden from this camera (a rack behind its door): no pair
            flow = np.zeros_like(cloud.points)
            flow[moved] = apply(T, cloud.points[moved]) - cloud.points[moved]
            semantic = np.zeros(len(labels), np.int64)
            for p, jj in gt_joints.items():
                semantic[labels == p] = SEMANTIC[jj.type]
            pairs.append({"points": cloud.points.astype(np.float32), "flow": flow.astype(np.float32),
                          "labels": labels.astype(np.int16), "semantic": semantic.astype(np.int8),
                          "moved_part": part, "category": category, "seed": seed})
    finally:
        renderer.close()
    return pairs


PAIR_KEYS = ("points", "flow", "labels", "semantic", "moved_part", "category", "seed")
VIEW_KEYS = ("points", "colors", "eye", "movable", "jtype", "direction", "grasp", "category", "seed")
# Settings that change where and how a dataset is made, or how much of it: not an object's result.
NOT_IN_KEY = ("out", "n", "first_object", "overwrite", "workers", "scheduler")


def _object_size(cfg: GenerateConfig, k: int) -> str:
    if cfg.size != "mixed":
        return cfg.size
    return ("tabletop" if k % 4 == 3 else "real") if cfg.split == "prior" else ("real" if k % 2 else "tabletop")


def _seed_base(split: str) -> int:
    return 500_000 if split == "val" else TRAIN_SEED_BASE


def _sensor(noise: str | None, rng: np.random.Generator) -> Sensor | None:
    """The depth model of one object: none, structured, or a realistic camera drawn for it."""
    if noise is None:
        return None
    return DepthNoiseConfig() if noise == "structured" else RealisticSensor.draw(RealisticDepthConfig(), rng)


def _pair_object_job(category: str, seed: int, n_pairs: int, width: int, height: int, noise: str | None,
                     size: str) -> dict:
    """One object's segmentation pairs, from its own generator (any worker may take it)."""
    K = CameraIntrinsics.realsense_like(width, height)
    rng = np.random.default_rng([seed, 11])
    with tempfile.TemporaryDirectory(prefix="siam-generate-") as tmp:
        pairs = _pairs_of_object(category, seed, n_pairs, K, _sensor(noise, rng), rng, Path(tmp), size)
    return {"items": pairs}


def generate_pairs(cfg: GenerateConfig) -> Path:
    """Render ``cfg.n`` training pairs into ``cfg.out/pairs.npz`` (views into ``views.npz`` for
    ``--split prior``), one object per task (:mod:`siam.tasks`: resumable, on dask workers).

    Objects are taken in seed order and their items in order until ``n``: the dataset depends on
    neither the workers nor on earlier, interrupted runs, and a larger ``n`` reuses every object
    already rendered. The data file appears only once complete.

    Raises:
        InvalidInputError: a bad count, an output folder that is not a dataset, or an object that
            failed (named, with its error; a re-run computes it again).
    """
    if cfg.n < 1 or cfg.pairs_per_object < 1:
        raise InvalidInputError(f"generate: expected n >= 1 and pairs_per_object >= 1, got {cfg.n}, {cfg.pairs_per_object}")
    data_file = "views.npz" if cfg.split == "prior" else "pairs.npz"
    _refuse_an_earlier_format(Path(cfg.out), data_file, cfg.overwrite)
    out = prepare_run_folder(Path(cfg.out), kind="dataset")
    key = {k: v for k, v in config_doc(cfg).items() if k not in NOT_IN_KEY}
    if cfg.split == "prior":  # objects rendered before worktops came are not these objects
        key["worktop_share"] = WORKTOP_SHARE
    for name in ("built_in_share", "tall_share"):  # none: the objects of datasets made before the option
        if not getattr(cfg, name):
            key.pop(name)
    fn = _prior_object_job if cfg.split == "prior" else _pair_object_job
    items, k, fresh = [], cfg.first_object, cfg.overwrite
    while len(items) < cfg.n:  # rounds of about the objects still needed, in seed order
        chunk = int(np.ceil((cfg.n - len(items)) / cfg.pairs_per_object)) + max(cfg.workers, 1)
        tasks = [Task(f"object_{i:06d}", fn, (SEEN[i % len(SEEN)], _seed_base(cfg.split) + i, cfg.pairs_per_object,
                                               cfg.width, cfg.height, cfg.noise if cfg.depth_noise else None,
                                               _object_size(cfg, i), *_built_in(cfg)))
                 for i in range(k, k + chunk)]
        run = run_tasks(tasks, out / "objects", key, workers=cfg.workers, scheduler=cfg.scheduler,
                        desc="objects", fresh=fresh)
        failed = [(name, r["error"]) for name, r in run.records.items() if r["status"] != "done"]
        if failed:
            raise InvalidInputError(f"generate: {len(failed)} objects failed, e.g. {failed[0][0]}: {failed[0][1]} "
                                    f"(records in {out / 'objects'}); run the same command again to retry them")
        for name in [t.name for t in tasks]:
            items.extend(run.records[name]["result"]["items"][: cfg.n - len(items)])
        k, fresh = k + chunk, False  # --overwrite recomputes an object once, not in every round
    _write_dataset(cfg, out, data_file, items)
    return out


def _built_in(cfg: GenerateConfig) -> tuple[float, ...]:
    """The prior job's extra arguments (the shares built into a wall and tall); none for pairs."""
    return (cfg.built_in_share, cfg.tall_share) if cfg.split == "prior" else ()


def _refuse_an_earlier_format(out: Path, data_file: str, overwrite: bool) -> None:
    """A finished dataset without per-object results (an earlier siam) is replaced only with --overwrite."""
    if (out / data_file).is_file() and not (out / "objects").is_dir() and not overwrite:
        raise InvalidInputError(f"{out}: a finished dataset without per-object results is there; "
                                "use --overwrite to replace it, or another --out")


def _write_dataset(cfg: GenerateConfig, out: Path, data_file: str, items: list[dict]) -> None:
    """The data file (a reader sees it whole or not at all), config, README."""
    keys = VIEW_KEYS if cfg.split == "prior" else PAIR_KEYS
    arrays = {key: np.stack([np.asarray(v[key]) for v in items]) for key in keys}
    save_npz(out / data_file, arrays)
    write_config(out, cfg, _seed_base(cfg.split))
    write_json(out / "README.json", {("views" if cfg.split == "prior" else "pairs"): len(items), "split": cfg.split,
                                     "objects": len({int(s) for s in arrays["seed"]})})
    write_marker(out, "dataset")


# --- interaction-prior views ------------------------------------------------------------------

HANDLE_RADIUS_M = 0.03  # points this close to a handle's grasp spot are the best grasps
WORKTOP_SHARE = 0.5
"""Prior views: the share of real-size base cabinets and dishwashers under a kitchen worktop (a
slab on top that does not open, as a box's lid does; the benchmark's objects have none)."""
WORKTOP_CATEGORIES = ("storage", "dishwasher")
BUILT_IN_CATEGORIES = ("safe", "dishwasher", "storage")  # --built-in-share: what may be built into a wall
MIN_LEVER_M = 0.05  # as the oracle: a hinged part grasped nearer its axis barely turns


def _prior_camera(scene, T_world_object: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A camera looking at the object from a side drawn around it (two thirds of the time within
    80 degrees of its front, else anywhere), 0-50 degrees up, the whole object in view."""
    pts = np.vstack([mesh.vertices for mesh in scene.part_meshes().values()])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2
    front = T_world_object[:3, 0] * np.array([1.0, 1.0, 0.0])
    a0 = np.arctan2(front[1], front[0])
    a = a0 + (rng.uniform(-1.4, 1.4) if rng.random() < 2 / 3 else rng.uniform(-np.pi, np.pi))
    e = np.radians(rng.uniform(0.0, 50.0))
    direction = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    dist = fit_distance(scene.K, corners, center, direction, margin=rng.uniform(0.65, 0.9)) * rng.uniform(1.0, 1.15)
    return look_at_camera(center + max(dist, 0.4) * direction, center + rng.normal(0, 0.02, 3))


def _handle_points(scene, asset) -> np.ndarray:
    """World positions of every handle grasp spot of a movable part (K x 3)."""
    spots = []
    for part, _ in scene.part_joint.items():
        link = asset.link(scene.parts[part].name)
        joint = asset.joint_of_child(link.name)
        body = scene.part_body[part]
        R = scene.data.xmat[body].reshape(3, 3)
        spots += [scene.data.xpos[body] + R @ (np.asarray(h.point) - np.asarray(joint.origin)) for h in link.handles]
    return np.asarray(spots).reshape(-1, 3)


def _prior_targets(scene, asset, points: np.ndarray, labels: np.ndarray, eye: np.ndarray) -> dict[str, np.ndarray]:
    """Per-point targets from the simulator: movable, joint type, opening direction, graspability."""
    m, d = scene.model, scene.data
    n = len(points)
    movable, jtype = np.zeros(n, np.uint8), np.zeros(n, np.int8)
    direction, grasp = np.zeros((n, 3), np.float32), np.zeros(n, np.float32)
    meshes = scene.part_meshes()
    for part, j in scene.part_joint.items():
        sel = np.nonzero(labels == part)[0]
        if len(sel) == 0:
            continue
        hinge = m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        movable[sel], jtype[sel] = 1, 1 if hinge else 2
        vel = np.array([opening_direction(scene, part, p)[0] for p in points[sel]])
        direction[sel] = vel
        _, _, tri = meshes[part].nearest.on_surface(points[sel])
        normal = meshes[part].face_normals[tri]
        to_eye = eye[None] - points[sel]
        to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
        normal *= np.sign(np.einsum("ni,ni->n", normal, to_eye) + 1e-9)[:, None]
        facing = np.einsum("ni,ni->n", normal, to_eye) > 0.3
        opens = np.einsum("ni,ni->n", vel, normal) > 0.2
        if hinge:
            axis, anchor = d.xaxis[j], d.xanchor[j]
            rel = points[sel] - anchor
            lever = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
            score = np.clip((lever - MIN_LEVER_M) / max(lever.max() - MIN_LEVER_M, 1e-3), 0, 1)
        else:
            score = np.where(np.abs(normal @ d.xaxis[j]) > 0.8, 1.0, 0.3)
        grasp[sel] = np.where(facing & opens, score, 0.0)
    spots = _handle_points(scene, asset)
    if len(spots):
        near = np.min(np.linalg.norm(points[:, None] - spots[None], axis=2), axis=1) < HANDLE_RADIUS_M
        grasp[near & (movable > 0)] = 1.0
    return {"movable": movable, "jtype": jtype, "direction": direction, "grasp": grasp}


def _prior_options(category: str, seed: int, size: str, built_in_share: float, tall_share: float) -> dict:
    """The generator options of a prior object (worktop, built in, tall), from their own draws: an
    object drawn with a share of 0 is the one datasets made before that share had."""
    draw = np.random.default_rng([seed, 13])
    worktop = size == "real" and category in WORKTOP_CATEGORIES and draw.random() < WORKTOP_SHARE
    options = {"worktop_seed": int(draw.integers(2**31))} if worktop else {}
    if size == "real" and category in BUILT_IN_CATEGORIES and built_in_share and draw.random() < built_in_share:
        options["built_in_seed"] = int(draw.integers(2**31))
    if size == "real" and category == "storage" and tall_share and draw.random() < tall_share:
        options["tall_seed"] = int(draw.integers(2**31))
    return options


def _prior_views_of_object(category: str, seed: int, n_views: int, K: CameraIntrinsics, noise, rng, workdir: Path,
                           size: str, built_in_share: float = 0.0, tall_share: float = 0.0) -> list[dict]:
    options = _prior_options(category, seed, size, built_in_share, tall_share)
    asset = generate(category, seed, size=size, **options)
    urdf = write_urdf(asset, workdir / f"{category}_{seed}")
    T_world_object = free_object_pose(asset.extent, rng)
    scene = build_scene(T_world_object, K, urdf=urdf, object_name=asset.name, robot="fixed")
    m, d = scene.model, scene.data
    m.geom_rgba[np.isin(m.geom_bodyid, list(scene.arm.bodies)), 3] = 0.0  # no arm in the view
    for j in scene.part_joint.values():
        name = m.joint(j).name.removeprefix("object/")
        if name in asset.initial_state:
            d.qpos[m.jnt_qposadr[j]] = asset.initial_state[name]
    mujoco.mj_forward(m, d)
    renderer = FrameRenderer(scene)
    views = []
    try:
        for _ in range(n_views):
            T_cam = _prior_camera(scene, T_world_object, rng)
            _place_camera(scene, T_cam)
            pre = renderer.render(0.0, rng, noise)
            try:
                cloud = object_cloud(pre, CloudConfig()).sampled
            except InvalidInputError:
                continue  # out of view or beyond the sensor's range: draw another
            eye = T_cam[:3, 3]
            targets = _prior_targets(scene, asset, cloud.points, cloud.labels, eye)
            views.append({"points": cloud.points.astype(np.float32), "colors": (cloud.colors * 255).astype(np.uint8),
                          "eye": eye.astype(np.float32), **targets, "category": category, "seed": seed})
    finally:
        renderer.close()
    return views


def _prior_object_job(category: str, seed: int, n_views: int, width: int, height: int, noise: str | None,
                      size: str, built_in_share: float = 0.0, tall_share: float = 0.0) -> dict:
    """One object's prior views, from its own generator (any worker may take it)."""
    K = CameraIntrinsics.realsense_like(width, height)
    rng = np.random.default_rng([seed, 7])
    sensor = _sensor(noise, rng)
    with tempfile.TemporaryDirectory(prefix="siam-generate-") as tmp:
        views = _prior_views_of_object(category, seed, n_views, K, sensor, rng, Path(tmp), size, built_in_share,
                                       tall_share)
    # The network's levels are prefixes of a 2,048-point FPS sample: a view with fewer is left out.
    return {"items": [v for v in views if len(v["points"]) == CloudConfig().n_points]}
