"""Read, write and validate the Capture folder: the interface between a robot and modeling.

Layout (paths relative to the folder)::

    capture.json            format, intrinsics, depth scale, frames (pose, time), grasp, robot, object
    pre/rgb.png  pre/depth.png          post/rgb.png  post/depth.png
    views/000_rgb.png  views/000_depth.png ...
    looks/000_rgb.png  looks/000_depth.png ...   (optional) the untouched object from other poses
    ee_trajectory.csv       t,x,y,z,qw,qx,qy,qz,gripper,force (end-effector in world)
    gt/                     simulation only: joints.json, labels/*.png, parts/*.obj, object/

Depth PNGs are 16-bit millimetres (0 = invalid); label PNGs are 16-bit ``part id + 1`` (0 =
background). A real robot writes the same folder without ``gt/``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PIL import Image

from siam.errors import CaptureFormatError, ContractError, format_problems
from siam.outputs import write_json
from siam.types import (
    CameraIntrinsics,
    Capture,
    CaptureMeta,
    EETrajectory,
    GraspProposal,
    GraspSource,
    GroundTruth,
    GTJoint,
    GTPart,
    JointType,
    RGBDFrame,
)

FORMAT = "siam-capture"
FORMAT_VERSION = 1
DEPTH_SCALE_M = 0.001  # metres per depth PNG unit
TRAJECTORY_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "gripper", "force")


# --- images ---------------------------------------------------------------------------------


def _depth_steps(depth: np.ndarray) -> np.ndarray:
    """``depth`` (m) in whole ``DEPTH_SCALE_M`` steps, as the 16-bit depth PNG holds it."""
    return np.clip(np.round(depth / DEPTH_SCALE_M), 0, 65535).astype(np.uint16)


def as_stored_depth(depth: np.ndarray) -> np.ndarray:
    """``depth`` (m) exactly as a capture writes it and reads it back (millimetre steps, as a
    RealSense gives it): a simulated robot that decides on this depth decides as ``siam propose``
    on its capture does."""
    return _depth_steps(depth).astype(np.float32) * DEPTH_SCALE_M


def _write_depth(path: Path, depth: np.ndarray) -> None:
    Image.fromarray(_depth_steps(depth)).save(path)


def _write_labels(path: Path, labels: np.ndarray) -> None:
    Image.fromarray((labels + 1).astype(np.uint16)).save(path)


def _read_png(path: Path, problems: list[str], what: str) -> np.ndarray | None:
    if not path.is_file():
        problems.append(f"{what}: file {path} is missing")
        return None
    try:
        with Image.open(path) as im:
            return np.array(im)
    except (OSError, ValueError) as exc:
        problems.append(f"{what}: {path} is not a readable PNG ({exc})")
        return None


# --- writing --------------------------------------------------------------------------------


def _frame_entry(frame: RGBDFrame, stem: str) -> dict:
    return {"rgb": f"{stem}rgb.png", "depth": f"{stem}depth.png", "T_world_cam": frame.T_world_cam.tolist(), "t": frame.t}


def write_capture(capture: Capture, folder: Path, ground_truth: GroundTruth | None = None,
                  object_files: Callable[[Path], None] | None = None, source: str = "") -> None:
    """Write ``capture`` (and optionally its ground truth) into an existing empty ``folder``.

    Use :func:`siam.outputs.write_atomically` around it to get all-or-nothing semantics.
    """
    folder = Path(folder)
    frames = {"pre": capture.pre, "post": capture.post}
    (folder / "pre").mkdir(parents=True)
    (folder / "post").mkdir()
    (folder / "views").mkdir()
    entries: dict = {}
    for name, frame in frames.items():
        Image.fromarray(frame.rgb).save(folder / name / "rgb.png")
        _write_depth(folder / name / "depth.png", frame.depth)
        entries[name] = _frame_entry(frame, f"{name}/")
    for key, listed in (("views", capture.views), ("looks", capture.looks)):
        entries[key] = []
        if listed:
            (folder / key).mkdir(exist_ok=True)
        for i, frame in enumerate(listed):
            Image.fromarray(frame.rgb).save(folder / key / f"{i:03d}_rgb.png")
            _write_depth(folder / key / f"{i:03d}_depth.png", frame.depth)
            entries[key].append(_frame_entry(frame, f"{key}/{i:03d}_"))
    g, meta = capture.grasp, capture.meta
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "intrinsics": capture.pre.K.to_dict(),
        "depth_scale_m": DEPTH_SCALE_M,
        "frames": entries,
        "grasp": {"point": g.point.tolist(), "approach": g.approach.tolist(), "pull": g.pull.tolist(),
                  "source": g.source.value, "score": g.score, "part": g.part},
        "grasp_source": g.source.value,
        "robot": {"name": meta.robot, "camera": "wrist, eye-in-hand"},
        "object": {"name": meta.object_name},
        "moved": meta.moved,
        "moved_reason": meta.moved_reason,
        "attempts": list(meta.attempts),
        "placements": list(meta.placements),
        "seed": meta.seed,
        "depth_noise": meta.depth_noise,
        "sim": meta.sim,
        "trajectory": None if capture.trajectory is None else "ee_trajectory.csv",
    }
    write_json(folder / "capture.json", doc)
    tr = capture.trajectory
    if tr is None:
        return _write_extras(folder, capture, ground_truth, object_files, source)
    with open(folder / "ee_trajectory.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRAJECTORY_COLUMNS)
        for row in zip(tr.t, tr.positions, tr.quaternions, tr.gripper, tr.force):
            w.writerow([f"{row[0]:.4f}", *(f"{v:.6f}" for v in row[1]), *(f"{v:.6f}" for v in row[2]),
                        f"{row[3]:.4f}", f"{row[4]:.4f}"])
    _write_extras(folder, capture, ground_truth, object_files, source)


def _write_extras(folder: Path, capture: Capture, ground_truth: GroundTruth | None, object_files, source: str) -> None:
    if ground_truth is not None:
        _write_ground_truth(folder / "gt", capture, ground_truth, object_files, source)


def _write_ground_truth(gt_dir: Path, capture: Capture, gt: GroundTruth, object_files, source: str) -> None:
    (gt_dir / "labels" / "views").mkdir(parents=True)
    (gt_dir / "parts").mkdir()
    labels = {}
    for name, frame in (("pre", capture.pre), ("post", capture.post)):
        if frame.labels is not None:
            _write_labels(gt_dir / "labels" / f"{name}.png", frame.labels)
            labels[name] = f"gt/labels/{name}.png"
    for key, listed in (("views", capture.views), ("looks", capture.looks)):
        labels[key] = []
        (gt_dir / "labels" / key).mkdir(exist_ok=True)
        for i, frame in enumerate(listed):
            if frame.labels is not None:
                _write_labels(gt_dir / "labels" / key / f"{i:03d}.png", frame.labels)
                labels[key].append(f"gt/labels/{key}/{i:03d}.png")
    meshes = {}
    for part_id, mesh in gt.meshes.items():
        rel = f"gt/parts/{part_id}_{gt.parts[part_id].name}.obj"
        mesh.export(gt_dir.parent / rel)
        meshes[str(part_id)] = rel
    if object_files is not None:
        object_files(gt_dir / "object")
    moved = gt.moved_part
    doc = {
        "source": source,
        "T_world_object": gt.T_world_object.tolist(),
        "parts": [{"id": p.id, "name": p.name, "links": p.links} for p in gt.parts],
        "joints": [{
            "name": j.name, "part": j.part, "part_name": gt.parts[j.part].name, "parent_part": j.parent_part,
            "type": j.type.value, "axis": j.axis.tolist(), "origin": j.origin.tolist(),
            "lower": j.lower, "upper": j.upper, "state_before": j.state_before, "state_after": j.state_after,
        } for j in gt.joints],
        "view_states": _named_states(gt, gt.view_states),
        "look_states": _named_states(gt, gt.look_states),
        "moved_part": moved,
        "moved_part_name": gt.parts[moved].name if moved is not None else None,
        "frame": "world (robot base), pre-interaction state; axis/origin: joint axis and a point on it",
        "labels": labels,
        "meshes": meshes,
        "object_files": "gt/object/" if object_files is not None else None,
    }
    write_json(gt_dir / "joints.json", doc)


def _named_states(gt: GroundTruth, per_frame: list[dict[int, float]] | None) -> list[dict[str, float]] | None:
    """Per frame, part name -> joint state (None where not recorded)."""
    if per_frame is None:
        return None
    return [{gt.parts[part].name: state for part, state in sorted(states.items())} for states in per_frame]


# --- reading and validation -----------------------------------------------------------------


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _load_json(path: Path) -> dict:
    if not path.is_file():
        raise CaptureFormatError(f"{path}: file is missing")
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"), parse_constant=_reject_constant)
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise CaptureFormatError(f"{path}: not valid JSON ({type(exc).__name__}: {str(exc)[:200]})") from exc
    if not isinstance(doc, dict):
        raise CaptureFormatError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


def _field(doc: dict, key: str, problems: list[str], where: str, kind=None):
    if key not in doc:
        problems.append(f"{where}.{key}: field is missing")
        return None
    value = doc[key]
    if kind is not None and not isinstance(value, kind):
        problems.append(f"{where}.{key}: expected {getattr(kind, '__name__', kind)}, got {type(value).__name__}")
        return None
    return value


def _inside(folder: Path, rel, where: str, problems: list[str]) -> Path | None:
    """``folder / rel`` when ``rel`` is a relative path that stays inside the capture folder."""
    if not isinstance(rel, str) or not rel or Path(rel).is_absolute() \
            or not (folder / rel).resolve().is_relative_to(folder.resolve()):
        problems.append(f"{where}: expected a file name relative to the capture folder, got {rel!r}")
        return None
    return folder / rel


def _read_frame(folder: Path, entry, K: CameraIntrinsics, depth_scale: float, where: str,
                problems: list[str], labels_path: Path | None) -> RGBDFrame | None:
    if not isinstance(entry, dict):
        problems.append(f"{where}: expected an object with rgb, depth, T_world_cam, t; got {type(entry).__name__}")
        return None
    rgb_rel = _field(entry, "rgb", problems, where, str)
    depth_rel = _field(entry, "depth", problems, where, str)
    pose = _field(entry, "T_world_cam", problems, where, list)
    t = _field(entry, "t", problems, where, (int, float))
    rgb_path = _inside(folder, rgb_rel, f"{where}.rgb", problems) if rgb_rel is not None else None
    depth_path = _inside(folder, depth_rel, f"{where}.depth", problems) if depth_rel is not None else None
    rgb = _read_png(rgb_path, problems, f"{where}.rgb") if rgb_path else None
    depth = _read_png(depth_path, problems, f"{where}.depth") if depth_path else None
    labels = _read_png(labels_path, problems, f"{where} labels") if labels_path is not None else None
    if rgb is None or depth is None or pose is None or t is None:
        return None
    n_before = len(problems)
    if rgb.ndim == 3 and rgb.shape[2] == 4:
        rgb = rgb[..., :3]
    if rgb.shape[:2] != (K.height, K.width) or rgb.ndim != 3:
        problems.append(f"{where}.rgb: expected {K.height}x{K.width}x3 (from intrinsics), got {rgb.shape}")
    if depth.shape != (K.height, K.width):
        problems.append(f"{where}.depth: expected {K.height}x{K.width} (from intrinsics), got {depth.shape}")
    if depth.dtype.kind not in "ui" or depth.dtype.itemsize < 2:
        problems.append(f"{where}.depth: expected a 16-bit PNG in depth units, got dtype {depth.dtype}")
    if labels is not None and labels.shape != (K.height, K.width):
        problems.append(f"{where} labels: expected {K.height}x{K.width}, got {labels.shape}")
    if len(problems) > n_before:
        return None
    try:
        return RGBDFrame(
            rgb=np.ascontiguousarray(rgb.astype(np.uint8)), depth=(depth.astype(np.float32) * depth_scale),
            T_world_cam=np.asarray(pose, dtype=np.float64), K=K, t=float(t),
            labels=None if labels is None else labels.astype(np.int32) - 1,
        )
    except ContractError as exc:
        problems.append(f"{where}: {exc}")
    except ValueError as exc:
        problems.append(f"{where}.T_world_cam: expected a 4x4 matrix ({exc})")
    return None


def read_capture(folder: Path, with_labels: bool = False) -> Capture:
    """Read and validate a capture folder; every problem found is listed in one error.

    Args:
        folder: the capture folder.
        with_labels: attach ground-truth labels from ``gt/`` to the frames (simulation only).

    Raises:
        CaptureFormatError: a file is missing, unreadable, or inconsistent with capture.json.
    """
    folder = Path(folder)
    if not folder.exists():
        raise CaptureFormatError(f"{folder}: capture folder does not exist")
    if not folder.is_dir():
        raise CaptureFormatError(f"{folder}: expected a capture folder, got a file")
    doc = _load_json(folder / "capture.json")
    where = f"{folder / 'capture.json'}"
    problems: list[str] = []
    if doc.get("format") != FORMAT:
        problems.append(f"format: expected {FORMAT!r}, got {doc.get('format')!r}")
    if type(doc.get("format_version")) is not int or doc["format_version"] != FORMAT_VERSION:
        problems.append(f"format_version: expected {FORMAT_VERSION}, got {doc.get('format_version')!r}")
    labels = _LabelPaths(folder, problems) if with_labels else None
    pre, post, views, looks = _read_frames(folder, doc, problems, labels)
    grasp = _read_grasp(doc, problems)
    trajectory = None  # "trajectory": null: the robot logged none
    traj_name = doc.get("trajectory", "ee_trajectory.csv")
    if traj_name is not None:
        traj_path = _inside(folder, traj_name, "trajectory", problems)
        trajectory = _read_trajectory(traj_path, problems) if traj_path is not None else None
    meta = _read_meta(doc, grasp, problems)
    if problems:
        raise CaptureFormatError(format_problems(where, problems))
    try:
        return Capture(pre=pre, post=post, views=views, trajectory=trajectory, grasp=grasp, meta=meta, looks=looks)
    except ContractError as exc:
        raise CaptureFormatError(f"{where}: {exc}") from exc


class _LabelPaths:
    """The ground-truth label image of each frame, as ``gt/joints.json`` lists them."""

    def __init__(self, folder: Path, problems: list[str]) -> None:
        gt_doc = _load_json(folder / "gt" / "joints.json")
        self.doc = gt_doc.get("labels") if isinstance(gt_doc.get("labels"), dict) else {}
        self.folder, self.problems = folder, problems

    def path(self, key: str, i: int | None = None) -> Path | None:
        if i is None:
            rel = self.doc.get(key)
        else:
            listed = self.doc.get(key) if isinstance(self.doc.get(key), list) else []
            rel = listed[i] if i < len(listed) else None
        if not isinstance(rel, str):
            self.problems.append(f"gt/joints.json labels: no label image for {key}{'' if i is None else f'[{i}]'}")
            return None
        return _inside(self.folder, rel, f"gt/joints.json labels.{key}", self.problems)


def _camera_fields(doc: dict, problems: list[str], where: str) -> tuple[CameraIntrinsics | None, float | None]:
    """The intrinsics and the depth scale of a capture.json or frame.json (None where invalid)."""
    K = None
    intr = _field(doc, "intrinsics", problems, where, dict)
    if intr is not None:
        try:
            K = CameraIntrinsics(**{k: intr.get(k) for k in ("width", "height", "fx", "fy", "cx", "cy")})
        except (ContractError, TypeError) as exc:
            problems.append(f"intrinsics: {exc}")
    depth_scale = _field(doc, "depth_scale_m", problems, where, (int, float))
    if depth_scale is not None and not depth_scale > 0:
        problems.append(f"depth_scale_m: expected > 0, got {depth_scale}")
    return K, depth_scale


def _read_frames(folder: Path, doc: dict, problems: list[str], labels: _LabelPaths | None
                 ) -> tuple[RGBDFrame | None, RGBDFrame | None, list[RGBDFrame], list[RGBDFrame]]:
    """The pre, post, view and look frames of ``capture.json`` (None where one is unreadable;
    ``frames.looks`` is optional: captures written before it have none)."""
    K, depth_scale = _camera_fields(doc, problems, "capture")
    frames = _field(doc, "frames", problems, "capture", dict) or {}
    listed = {}
    for key in ("views", "looks"):
        listed[key] = frames.get(key, [])
        if not isinstance(listed[key], list):
            problems.append(f"frames.{key}: expected a list, got {type(listed[key]).__name__}")
            listed[key] = []
    for key in ("pre", "post"):
        if key not in frames:
            problems.append(f"frames.{key}: entry is missing")
    if K is None or not depth_scale:
        return None, None, [], []

    def read(entry, where: str, label: Path | None) -> RGBDFrame | None:
        return _read_frame(folder, entry, K, depth_scale, where, problems, label)

    pre = read(frames["pre"], "frames.pre", labels and labels.path("pre")) if "pre" in frames else None
    post = read(frames["post"], "frames.post", labels and labels.path("post")) if "post" in frames else None
    out = {key: [read(entry, f"frames.{key}[{i}]", labels and labels.path(key, i)) for i, entry in enumerate(entries)]
           for key, entries in listed.items()}
    return pre, post, *([f for f in out[key] if f is not None] for key in ("views", "looks"))


def _read_meta(doc: dict, grasp: GraspProposal | None, problems: list[str]) -> CaptureMeta | None:
    moved = _field(doc, "moved", problems, "capture", bool)
    reason = _field(doc, "moved_reason", problems, "capture", str)
    robot = doc["robot"].get("name") if isinstance(doc.get("robot"), dict) else None
    obj = doc["object"].get("name") if isinstance(doc.get("object"), dict) else None
    if robot is None:
        problems.append("robot.name: field is missing")
    attempts = _records(doc, "attempts", "one per interaction attempt", problems)
    placements = _records(doc, "placements", "one per base pose", problems)
    if moved is None or reason is None or robot is None or grasp is None:
        return None
    return CaptureMeta(robot=str(robot), object_name=str(obj), grasp_source=grasp.source, moved=moved,
                       moved_reason=reason, seed=doc.get("seed"), depth_noise=bool(doc.get("depth_noise", True)),
                       sim=bool(doc.get("sim", False)), format_version=FORMAT_VERSION,  # checked by the caller
                       attempts=tuple(attempts), placements=tuple(placements))


def _records(doc: dict, key: str, what: str, problems: list[str]) -> list[dict]:
    """An optional list of JSON objects (older captures have none)."""
    value = doc.get(key, [])
    if not isinstance(value, list) or not all(isinstance(a, dict) for a in value):
        problems.append(f"{key}: expected a list of objects ({what}), got {value!r:.80}")
        return []
    return value


def validate_capture(folder: Path) -> list[str]:
    """Problems with a capture folder (empty when it is valid)."""
    try:
        read_capture(folder, with_labels=(Path(folder) / "gt").is_dir())
        if (Path(folder) / "gt").is_dir():
            read_ground_truth(folder, load_meshes=False)
    except CaptureFormatError as exc:
        return [str(exc)]
    return []


def _read_grasp(doc: dict, problems: list[str]) -> GraspProposal | None:
    g = _field(doc, "grasp", problems, "capture", dict)
    if g is None:
        return None
    try:
        return GraspProposal(
            point=np.asarray(g["point"], float), approach=np.asarray(g["approach"], float),
            pull=np.asarray(g["pull"], float), source=GraspSource(g["source"]),
            score=float(g.get("score", 1.0)), part=g.get("part"),
        )
    except KeyError as exc:
        problems.append(f"grasp.{exc.args[0]}: field is missing")
    except (ValueError, TypeError) as exc:
        problems.append(f"grasp: {exc}")
    except ContractError as exc:
        problems.append(f"grasp: {exc}")
    return None


def _read_trajectory(path: Path, problems: list[str]) -> EETrajectory | None:
    if not path.is_file():
        problems.append(f"trajectory: file {path} is missing")
        return None
    try:
        rows = list(csv.reader(path.read_bytes().decode("utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        problems.append(f"{path}: not a readable UTF-8 CSV file ({type(exc).__name__}: {str(exc)[:200]})")
        return None
    if not rows or tuple(rows[0]) != TRAJECTORY_COLUMNS:
        problems.append(f"{path}: expected header {','.join(TRAJECTORY_COLUMNS)}, got {','.join(rows[0]) if rows else 'an empty file'}")
        return None
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]], dtype=np.float64).reshape(-1, len(TRAJECTORY_COLUMNS))
    except ValueError as exc:
        problems.append(f"{path}: every row must hold {len(TRAJECTORY_COLUMNS)} numbers ({exc})")
        return None
    try:
        return EETrajectory(t=data[:, 0], positions=data[:, 1:4], quaternions=data[:, 4:8], gripper=data[:, 8], force=data[:, 9])
    except ContractError as exc:
        problems.append(str(exc))
        return None


def read_ground_truth(folder: Path, load_meshes: bool = True) -> GroundTruth:
    """Read ``gt/joints.json`` (and the per-part meshes) of a simulated capture."""
    import trimesh

    path = Path(folder) / "gt" / "joints.json"
    doc = _load_json(path)
    problems: list[str] = []
    try:
        parts = [GTPart(int(p["id"]), str(p["name"]), list(p["links"])) for p in doc["parts"]]
        joints = [GTJoint(
            name=j["name"], part=int(j["part"]), type=JointType(j["type"]), axis=np.asarray(j["axis"], float),
            origin=np.asarray(j["origin"], float), lower=float(j["lower"]), upper=float(j["upper"]),
            state_before=float(j["state_before"]), state_after=float(j["state_after"]),
            parent_part=int(j.get("parent_part", 0)),
        ) for j in doc["joints"]]
        meshes = {}
        if load_meshes:
            for key, rel in doc.get("meshes", {}).items():
                mesh_path = Path(folder) / rel
                if not mesh_path.is_file():
                    problems.append(f"meshes.{key}: file {mesh_path} is missing")
                    continue
                meshes[int(key)] = trimesh.load(mesh_path, force="mesh", process=False)
        if problems:
            raise CaptureFormatError(format_problems(str(path), problems))
        return GroundTruth(parts=parts, joints=joints, moved_part=doc.get("moved_part"),
                           T_world_object=np.asarray(doc["T_world_object"], float), meshes=meshes,
                           view_states=_view_states(doc, parts, path),
                           look_states=_view_states(doc, parts, path, "look_states"))
    except KeyError as exc:
        raise CaptureFormatError(f"{path}: field {exc.args[0]!r} is missing") from exc
    except (ContractError, ValueError, TypeError) as exc:
        raise CaptureFormatError(f"{path}: {exc}") from exc


def _view_states(doc: dict, parts: list[GTPart], path: Path, key: str = "view_states") -> list[dict[int, float]] | None:
    """``key`` (part name -> joint state, per view or look) as part id -> state; None where absent."""
    views = doc.get(key)
    if views is None:
        return None
    ids = {p.name: p.id for p in parts}
    if not isinstance(views, list) or not all(isinstance(v, dict) for v in views):
        raise CaptureFormatError(f"{path}: {key}: expected a list of {{part name: state}}, got {views!r:.80}")
    unknown = sorted({name for v in views for name in v} - set(ids))
    if unknown:
        raise CaptureFormatError(f"{path}: {key}: unknown part names {unknown}; expected some of {sorted(ids)}")
    return [{ids[name]: float(state) for name, state in v.items()} for v in views]


# --- one frame on its own (``siam propose`` on a robot's single view) --------------------------

FRAME_FORMAT = "siam-frame"


def write_frame(frame: RGBDFrame, folder: Path) -> Path:
    """Write one RGB-D frame as ``frame.json`` + ``rgb.png`` + ``depth.png`` (no labels)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(frame.rgb).save(folder / "rgb.png")
    _write_depth(folder / "depth.png", frame.depth)
    doc = {"format": FRAME_FORMAT, "format_version": FORMAT_VERSION, "intrinsics": frame.K.to_dict(),
           "depth_scale_m": DEPTH_SCALE_M, **_frame_entry(frame, "")}
    write_json(folder / "frame.json", doc)
    return folder / "frame.json"


def read_frame_file(path: Path) -> RGBDFrame:
    """Read one frame: ``frame.json`` (format ``siam-frame``: intrinsics, depth_scale_m, rgb, depth,
    T_world_cam, t; images relative to it).

    Raises:
        CaptureFormatError: a file is missing, unreadable or inconsistent.
    """
    path = Path(path)
    doc = _load_json(path)
    problems: list[str] = []
    if doc.get("format") != FRAME_FORMAT:
        problems.append(f"format: expected {FRAME_FORMAT!r}, got {doc.get('format')!r}")
    K, scale = _camera_fields(doc, problems, "frame")
    frame = None
    if K is not None and scale:
        frame = _read_frame(path.parent, doc, K, scale, "frame", problems, None)
    if problems or frame is None:
        raise CaptureFormatError(format_problems(str(path), problems or ["frame: unreadable"]))
    return frame
