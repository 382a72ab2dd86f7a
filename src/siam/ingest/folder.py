"""``siam import folder``: a plain folder any robot can write, from any language, made into a capture.

Layout (docs/import.md has the details)::

    intrinsics.json   {"width", "height", "fx", "fy", "cx", "cy", "depth_scale_m"}
    images.csv        t,rgb,depth  one row per image, times in seconds, paths relative to the folder
    poses.txt         TUM, "t tx ty tz qx qy qz qw" per image (camera optical frame in the world), or
    poses.json        {"T_world_cam": [4x4, ...]} or poses.npy (N x 4 x 4), one per row of images.csv
    trajectory.csv    t,x,y,z,qw,qx,qy,qz,gripper[,force]  the gripper frame in the world, 0 open .. 1 closed
    phases.json       optional {"pre", "grasp", "release", "post"}: times in seconds (missing: detected)

RGB images are 8-bit PNGs; depth images 16-bit PNGs (``depth_scale_m`` metres per unit, 0 =
invalid) or ``.npy`` float32 metres (NaN, inf or 0 = invalid). All times share one clock.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import tyro
from PIL import Image as PILImage

from siam.config_check import check_config
from siam.errors import InvalidInputError, format_problems
from siam.ingest.assemble import (
    GripperPath,
    Image,
    ImportResult,
    build_capture,
    check_sorted,
    describe_source,
    frame_record,
    write_import,
)
from siam.ingest.phases import NS, PhaseConfig, choose_views, find_phases
from siam.ingest.tf import TfBuffer, matrix_to_quat, pose_matrices
from siam.outputs import check_output_folder
from siam.types import CameraIntrinsics, Capture

TRAJECTORY_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "gripper")
PHASE_NAMES = ("pre", "grasp", "release", "post")


@dataclass(frozen=True)
class FolderImportConfig:
    """Import a plain folder of images, poses and a gripper trajectory (docs/import.md) as a capture folder."""

    folder: tyro.conf.Positional[Path]
    """The folder: intrinsics.json, images.csv, poses.txt|json|npy, trajectory.csv, optional phases.json."""
    out: Path
    """Capture folder to create."""
    overwrite: bool = False
    """Replace ``--out`` when it is a capture folder siam wrote."""
    views: int = 8
    """At most this many views between pre and post (evenly spaced in time when there are more)."""
    robot: str = "robot arm (imported from a folder)"
    """Robot name recorded in capture.json."""
    object_name: str = "unknown"
    """Object name recorded in capture.json."""
    phases: PhaseConfig = field(default_factory=PhaseConfig)
    """How the phases are found when phases.json does not give them."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"views"})

    def __post_init__(self) -> None:
        check_config(self)


def _json(path: Path) -> object:
    if not path.is_file():
        raise InvalidInputError(f"{path}: file is missing")
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InvalidInputError(f"{path}: not valid JSON ({exc})") from exc


def _csv_rows(path: Path, header: tuple[str, ...], optional: tuple[str, ...] = ()) -> tuple[list[str], list[list[str]]]:
    if not path.is_file():
        raise InvalidInputError(f"{path}: file is missing")
    try:
        rows = list(csv.reader(path.read_text().splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InvalidInputError(f"{path}: not a readable CSV file ({exc})") from exc
    got = tuple(rows[0]) if rows else ()
    if got not in (header, header + optional):
        raise InvalidInputError(f"{path}: expected header {','.join(header + optional)}"
                                f"{f' (or without {optional})' if optional else ''}, got {','.join(got) or 'an empty file'}")
    if len(rows) < 2:
        raise InvalidInputError(f"{path}: expected at least one row after the header, got none")
    return list(got), rows[1:]


def _numbers(path: Path, rows: list[list[str]], columns: list[str]) -> np.ndarray:
    try:
        data = np.array([[float(v) for v in r] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise InvalidInputError(f"{path}: every row must hold {len(columns)} numbers ({exc})") from exc
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise InvalidInputError(f"{path}: expected {len(columns)} numbers per row ({','.join(columns)})")
    if not np.all(np.isfinite(data)):
        raise InvalidInputError(f"{path}: expected finite numbers, got {int((~np.isfinite(data)).sum())} NaN/inf")
    return data


def _intrinsics(folder: Path) -> tuple[CameraIntrinsics, float | None]:
    doc = _json(folder / "intrinsics.json")
    where = folder / "intrinsics.json"
    if not isinstance(doc, dict):
        raise InvalidInputError(f"{where}: expected a JSON object, got {type(doc).__name__}")
    missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in doc]
    if missing:
        raise InvalidInputError(f"{where}: fields missing: {', '.join(missing)}")
    try:
        K = CameraIntrinsics(**{k: doc[k] for k in ("width", "height", "fx", "fy", "cx", "cy")})
    except (InvalidInputError, TypeError) as exc:
        raise InvalidInputError(f"{where}: {exc}") from exc
    scale = doc.get("depth_scale_m")
    if scale is not None and not (isinstance(scale, (int, float)) and scale > 0):
        raise InvalidInputError(f"{where}: depth_scale_m: expected a number > 0, got {scale!r}")
    return K, scale


def _images_table(folder: Path, K: CameraIntrinsics, scale: float | None) -> tuple[np.ndarray, list[str], list[str]]:
    """Times (ns) and the rgb and depth paths of images.csv, every file checked: present, of the
    intrinsics' size, of a supported kind.

    Raises:
        InvalidInputError: listing every problem.
    """
    path = folder / "images.csv"
    _, rows = _csv_rows(path, ("t", "rgb", "depth"))
    problems: list[str] = []
    short = [i + 2 for i, r in enumerate(rows) if len(r) != 3]
    if short:
        raise InvalidInputError(f"{path}: line {short[0]}: expected 3 fields t,rgb,depth, got {len(rows[short[0] - 2])}")
    try:
        t = np.array([float(r[0]) for r in rows])
    except (ValueError, IndexError) as exc:
        raise InvalidInputError(f"{path}: every row must be t,rgb,depth ({exc})") from exc
    stamps = np.round(t * NS).astype(np.int64)
    check_sorted(stamps, str(path), "row")
    rgbs, depths = [r[1] for r in rows], [r[2] for r in rows]
    for rel in sorted(set(rgbs)):
        problems += _image_problems(folder, rel, K, "rgb")
    for rel in sorted(set(depths)):
        problems += _image_problems(folder, rel, K, "depth")
        if rel.endswith(".png") and scale is None:
            problems.append(f"{rel}: a depth PNG needs depth_scale_m in intrinsics.json (e.g. 0.001 for millimetres)")
    if problems:
        raise InvalidInputError(format_problems(str(path), problems[:10] + ([f"and {len(problems) - 10} more"]
                                                                            if len(problems) > 10 else [])))
    return stamps, rgbs, depths


def _image_problems(folder: Path, rel: str, K: CameraIntrinsics, kind: str) -> list[str]:
    p = folder / rel
    if not rel or Path(rel).is_absolute() or not p.resolve().is_relative_to(folder.resolve()):
        return [f"{kind} {rel!r}: expected a path relative to the folder"]
    if not p.is_file():
        return [f"{kind} {rel}: file is missing"]
    want = (K.height, K.width)
    try:
        if kind == "depth" and p.suffix == ".npy":
            arr = np.load(p, mmap_mode="r", allow_pickle=False)
            ok = arr.dtype == np.float32
            return [] if ok and arr.shape == want else [f"depth {rel}: expected float32 {want[0]}x{want[1]} (metres), "
                                                        f"got {arr.dtype} {'x'.join(map(str, arr.shape))}"]
        if p.suffix != ".png":
            return [f"{kind} {rel}: expected a .png{' or .npy' if kind == 'depth' else ''} file"]
        with PILImage.open(p) as im:
            size, mode = (im.height, im.width), im.mode
    except (OSError, ValueError) as exc:
        return [f"{kind} {rel}: not readable ({exc})"]
    modes = ("RGB", "RGBA") if kind == "rgb" else ("I;16", "I;16B", "I")
    problems = [] if size == want else [f"{kind} {rel}: image size {size[1]}x{size[0]} does not match the intrinsics' "
                                        f"{K.width}x{K.height}"]
    if mode not in modes:
        problems.append(f"{kind} {rel}: expected an {'8-bit RGB' if kind == 'rgb' else '16-bit'} PNG, got mode {mode}")
    return problems


def _read_pixels(folder: Path, rgb_rel: str, depth_rel: str, scale: float | None) -> tuple[np.ndarray, np.ndarray]:
    with PILImage.open(folder / rgb_rel) as im:
        rgb = np.ascontiguousarray(np.array(im.convert("RGB"), dtype=np.uint8))
    if depth_rel.endswith(".npy"):
        depth = np.load(folder / depth_rel, allow_pickle=False).astype(np.float32)
        if np.any(depth < 0):
            raise InvalidInputError(f"{folder / depth_rel}: expected depths >= 0 m (0, NaN, inf: invalid), got "
                                    f"min {float(np.nanmin(depth)):.4g}")
    else:
        with PILImage.open(folder / depth_rel) as im:
            depth = np.array(im).astype(np.float32) * np.float32(scale)
    return rgb, np.where(np.isfinite(depth), depth, np.float32(0)).astype(np.float32)


def _poses(folder: Path, stamps: np.ndarray) -> np.ndarray:
    """``T_world_cam`` of every image (N x 4 x 4) from poses.txt (TUM), poses.json or poses.npy."""
    found = [n for n in ("poses.txt", "poses.json", "poses.npy") if (folder / n).is_file()]
    if len(found) != 1:
        raise InvalidInputError(f"{folder}: expected exactly one of poses.txt (TUM), poses.json, poses.npy; got "
                                f"{', '.join(found) or 'none'}")
    path = folder / found[0]
    if path.suffix == ".txt":
        rows = [r.split() for r in path.read_text().splitlines() if r.strip() and not r.lstrip().startswith("#")]
        data = _numbers(path, rows, ["t", "tx", "ty", "tz", "qx", "qy", "qz", "qw"])
        if len(data) == len(stamps) and np.any(np.abs(np.round(data[:, 0] * NS) - stamps) > NS // 1000):
            i = int(np.argmax(np.abs(np.round(data[:, 0] * NS) - stamps)))
            raise InvalidInputError(f"{path}: pose {i + 1} (comments left out): time {data[i, 0]} is not that of "
                                    f"images.csv row {i + 1} ({stamps[i] / NS}); expected one pose per image, in order")
        T = pose_matrices(data[:, 1:4], data[:, 4:8])
    else:
        doc = None if path.suffix == ".npy" else _json(path)
        try:
            T = np.asarray(np.load(path, allow_pickle=False) if doc is None else
                           (doc.get("T_world_cam") if isinstance(doc, dict) else None), dtype=np.float64)
        except (OSError, ValueError, TypeError) as exc:
            raise InvalidInputError(f"{path}: expected N x 4 x 4 camera-to-world matrices ({exc})") from exc
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise InvalidInputError(f"{path}: expected N x 4 x 4 camera-to-world matrices (T_world_cam), got shape "
                                    f"{T.shape}")
    if len(T) != len(stamps):
        raise InvalidInputError(f"{path}: expected one pose per row of images.csv ({len(stamps)}), got {len(T)}")
    return T


def _trajectory(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stamps (ns), gripper poses (N x 4 x 4), gripper fractions and forces of trajectory.csv."""
    path = folder / "trajectory.csv"
    columns, rows = _csv_rows(path, TRAJECTORY_COLUMNS, ("force",))
    data = _numbers(path, rows, columns)
    stamps = np.round(data[:, 0] * NS).astype(np.int64)
    check_sorted(stamps, str(path), "row")
    q_xyzw = data[:, [5, 6, 7, 4]]
    if np.any(np.abs(np.linalg.norm(q_xyzw, axis=1) - 1) > 1e-3):
        raise InvalidInputError(f"{path}: qw,qx,qy,qz: expected unit quaternions (within 1e-3)")
    force = data[:, 9] if len(columns) == 10 else np.zeros(len(data))
    return stamps, pose_matrices(data[:, 1:4], q_xyzw), data[:, 8], force


def _given(folder: Path) -> dict[str, int | None]:
    """The phase times of phases.json (stamps in ns; None: detect), or none given without the file."""
    path = folder / "phases.json"
    if not path.exists():
        return dict.fromkeys(PHASE_NAMES)
    doc = _json(path)
    if not isinstance(doc, dict) or set(doc) - set(PHASE_NAMES):
        raise InvalidInputError(f"{path}: expected an object with some of {', '.join(PHASE_NAMES)}, got "
                                f"{sorted(doc) if isinstance(doc, dict) else type(doc).__name__}")
    bad = [k for k, v in doc.items() if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v)]
    if bad:
        raise InvalidInputError(f"{path}: {', '.join(bad)}: expected times in seconds")
    return {k: None if doc.get(k) is None else int(round(doc[k] * NS)) for k in PHASE_NAMES}


def import_folder(cfg: FolderImportConfig) -> ImportResult:
    """Read a plain folder (module docstring) and write the capture folder ``cfg.out`` (all or nothing).

    Raises:
        InvalidInputError: a file is missing, unreadable or inconsistent (named, with the field,
            what was expected and what was found); ``--out`` is refused. Nothing is written then.
    """
    t_start = time.perf_counter()
    folder = Path(cfg.folder)
    if not folder.is_dir():
        raise InvalidInputError(f"{folder}: expected a folder (intrinsics.json, images.csv, poses, trajectory.csv)")
    check_output_folder(cfg.out, cfg.overwrite, [folder], kind="capture")
    K, scale = _intrinsics(folder)
    image_ns, rgbs, depths = _images_table(folder, K, scale)
    poses = _poses(folder, image_ns)
    traj_ns, traj_poses, fraction, force = _trajectory(folder)
    camera = TfBuffer(tolerance_ns=0)
    for s, T in zip(image_ns, poses):
        camera.add("world", "camera", int(s), T[:3, 3], matrix_to_quat(T[:3, :3]), False, "poses")

    def camera_at(t: np.ndarray) -> np.ndarray:
        return camera.lookup("world", "camera", t)

    phases, pre, post, post_first = find_phases(image_ns, camera_at, traj_ns, fraction, _given(folder), cfg.phases,
                                                str(folder), "trajectory.csv gripper")
    chosen = [pre, *choose_views(image_ns, pre + 1, post_first, cfg.views), post]
    images = [Image(*_read_pixels(folder, rgbs[i], depths[i], scale), poses[i], int(image_ns[i])) for i in chosen]
    path = GripperPath(traj_ns, traj_poses, fraction, force)
    capture = build_capture(K, images[0], images[-1], images[1:-1], path, phases, cfg.phases, cfg.robot,
                            cfg.object_name, str(folder))
    t0 = images[0].stamp_ns
    files = sorted(p for p in folder.iterdir() if p.is_file())
    record = {"kind": "folder", "source": describe_source(files), "images": frame_record(
        {"pre": images[:1], "views": images[1:-1], "post": images[-1:]}, t0), "phases": phases.to_doc(t0),
        "n_images": len(image_ns), "poses": next(p.name for p in files if p.stem == "poses"),
        "force": "from trajectory.csv" if np.any(force) else "not recorded (0)",
        "time_axis": "seconds from the pre image's time"}
    out = write_import(capture, cfg.out, cfg.overwrite, [folder], cfg, record)
    return ImportResult(out, len(capture.views), record["phases"], time.perf_counter() - t_start)


def write_folder(capture: Capture, folder: Path, hold_s: float = 1.0, rate_hz: float = 30.0,
                 depth_format: Literal["png", "npy"] = "png", poses_format: Literal["tum", "json", "npy"] = "tum",
                 phases: bool = False) -> Path:
    """Write ``capture`` in the folder layout (module docstring) into a new folder. As
    :func:`siam.ingest.bagwrite.write_bag` does, the pre and post frames are repeated (the same
    files) at ``rate_hz`` for ``hold_s`` before and after; ``phases`` also writes phases.json."""
    folder = Path(folder)
    if folder.exists() and any(folder.iterdir()):
        raise InvalidInputError(f"{folder}: exists and is not empty; write_folder writes a new folder only")
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    K = capture.pre.K
    (folder / "intrinsics.json").write_text(json.dumps(K.to_dict() | {"depth_scale_m": 0.001}, indent=2))
    n = int(round(hold_s * rate_hz))
    named = [("pre", capture.pre), *((f"view_{i:03d}", v) for i, v in enumerate(capture.views)), ("post", capture.post)]
    for name, frame in named:
        PILImage.fromarray(frame.rgb).save(folder / "rgb" / f"{name}.png")
        if depth_format == "npy":
            np.save(folder / "depth" / f"{name}.npy", frame.depth.astype(np.float32))
        else:
            PILImage.fromarray(np.round(frame.depth / 0.001).astype(np.uint16)).save(folder / "depth" / f"{name}.png")
    rows = [(capture.pre.t - k / rate_hz, "pre", capture.pre) for k in range(n, 0, -1)]
    rows += [(f.t, name, f) for name, f in named] + [(capture.post.t + k / rate_hz, "post", capture.post)
                                                      for k in range(1, n + 1)]
    ext = "npy" if depth_format == "npy" else "png"
    lines = ["t,rgb,depth"] + [f"{t!r},rgb/{name}.png,depth/{name}.{ext}" for t, name, _ in rows]
    (folder / "images.csv").write_text("\n".join(lines) + "\n")
    _write_poses(folder, [(t, f.T_world_cam) for t, _, f in rows], poses_format)
    tr = capture.trajectory
    table = np.column_stack([tr.t, tr.positions, tr.quaternions, tr.gripper, tr.force])
    (folder / "trajectory.csv").write_text(",".join(TRAJECTORY_COLUMNS + ("force",)) + "\n" + "".join(
        ",".join(repr(float(v)) for v in row) + "\n" for row in table))
    if phases:
        _write_phases(folder, capture)
    return folder


def _write_poses(folder: Path, poses: list[tuple[float, np.ndarray]], fmt: str) -> None:
    if fmt == "npy":
        np.save(folder / "poses.npy", np.stack([T for _, T in poses]))
    elif fmt == "json":
        (folder / "poses.json").write_text(json.dumps({"T_world_cam": [T.tolist() for _, T in poses]}))
    else:
        lines = ["# t tx ty tz qx qy qz qw: the camera (OpenCV optical frame) in the world, one line per image"]
        for t, T in poses:
            values = [t, *T[:3, 3], *matrix_to_quat(T[:3, :3])]
            lines.append(" ".join(repr(float(v)) for v in values))
        (folder / "poses.txt").write_text("\n".join(lines) + "\n")


def _write_phases(folder: Path, capture: Capture) -> None:
    """phases.json of a capture: its pre and post times and its last grasp (gripper fraction above 0.5)."""
    tr = capture.trajectory
    closed = tr.gripper > 0.5
    rising = np.nonzero(~closed[:-1] & closed[1:])[0] + 1
    if not len(rising):
        raise InvalidInputError("write_folder: the capture's gripper never closes; no phases to write")
    opened = np.nonzero(~closed[rising[-1]:])[0]
    if not len(opened):
        raise InvalidInputError("write_folder: the capture's gripper never opens after its last closing")
    doc = {"pre": capture.pre.t, "grasp": float(tr.t[rising[-1]]), "release": float(tr.t[rising[-1] + opened[0]]),
           "post": capture.post.t}
    (folder / "phases.json").write_text(json.dumps(doc, indent=2))
