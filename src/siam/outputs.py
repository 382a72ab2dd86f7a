"""Output folders that can never cost a user their data.

Every folder ``siam`` writes (a capture, a model, a dataset, a benchmark or demo run) holds a
marker file, ``.siam-output.json``, naming its kind and every file siam wrote into it. A command
replaces (``--overwrite``) or writes into an existing folder only when that folder is one siam
wrote and holds nothing else, and never when the folder is one of the command's inputs, lies
inside one, or contains one. All of that is checked before any work starts, and again just
before the folder is replaced.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from siam.errors import EstimationError, InvalidInputError

MARKER = ".siam-output.json"
MARKER_FORMAT = "siam-output"
MARKER_VERSION = 1


def _non_finite(doc, where: str = "") -> list[str]:
    """JSON paths of the NaN and infinite numbers in ``doc``."""
    if isinstance(doc, float):
        return [] if math.isfinite(doc) else [f"{where or '(root)'} = {doc}"]
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in _non_finite(v, f"{where}.{k}" if where else str(k))]
    if isinstance(doc, (list, tuple)):
        return [p for i, v in enumerate(doc) for p in _non_finite(v, f"{where}[{i}]")]
    return []


def write_json(path: Path, doc) -> None:
    """Write strict JSON: a NaN or infinity is an error naming where it is, never a ``NaN`` token
    that JSON readers reject.

    Raises:
        EstimationError: ``doc`` holds a non-finite number.
    """
    bad = _non_finite(doc)
    if bad:
        raise EstimationError(f"{path}: refusing to write non-finite numbers: {', '.join(bad[:5])}")
    Path(path).write_text(json.dumps(doc, indent=2, allow_nan=False))


# --- run configuration ------------------------------------------------------------------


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


def config_doc(config) -> dict:
    """A configuration in its JSON form (as ``config.json`` and the stage artifacts record it)."""
    return json.loads(json.dumps(_jsonable(config)))


def generate_flags(data_config: dict) -> str:
    """The ``siam generate`` flags, beyond split, n and out, that made a dataset whose resolved
    config (``config.json``'s ``config``) is ``data_config``: the ones away from their defaults."""
    flags = []
    if data_config.get("size", "tabletop") != "tabletop":
        flags.append(f"--size {data_config['size']}")
    if data_config.get("depth_noise", True) is False:
        flags.append("--no-depth-noise")
    if data_config.get("noise", "structured") != "structured":
        flags.append(f"--noise {data_config['noise']}")
    for share in ("built_in_share", "tall_share"):
        if data_config.get(share, 0.0):
            flags.append(f"--{share.replace('_', '-')} {data_config[share]}")
    if data_config.get("first_object", 0):
        flags.append(f"--first-object {data_config['first_object']}")
    return " ".join(flags)


def dataset_config(folder: Path) -> dict | None:
    """A generated dataset's ``config.json`` (None when it has none), for a training recipe."""
    path = Path(folder) / "config.json"
    return json.loads(path.read_text()) if path.is_file() else None


def after_init_recipe(command: str, init: Path | None) -> str:
    """``command`` preceded by the recipe of the ``--init`` weights it starts from, when they have one."""
    recipe = Path(init).with_suffix(".json") if init is not None else None
    if recipe is not None and recipe.is_file():
        return f"{json.loads(recipe.read_text())['command']} && {command}"
    return command


def write_config(folder: Path, config, seed: int | None) -> None:
    """``config.json`` next to every result: resolved config, seed, git commit."""
    doc = {"config": _jsonable(config), "config_type": type(config).__name__, "seed": seed, "git_commit": git_commit(),
           "siam_version": __import__("siam").__version__}
    write_json(Path(folder) / "config.json", doc)


# --- the marker -----------------------------------------------------------------------------


def _files_below(folder: Path) -> list[str]:
    """Every file below ``folder`` (relative POSIX paths, sorted), the marker excluded."""
    found = []
    for root, _, names in os.walk(folder):
        for name in names:
            rel = (Path(root) / name).relative_to(folder).as_posix()
            if rel != MARKER:
                found.append(rel)
    return sorted(found)


def _mark(folder: Path, kind: str, files: list[str]) -> None:
    write_json(Path(folder) / MARKER, {"format": MARKER_FORMAT, "format_version": MARKER_VERSION, "kind": kind,
                                       "files": files})


def write_marker(folder: Path, kind: str) -> None:
    """Mark ``folder`` as written by siam (kind ``kind``), listing the files now in it."""
    _mark(folder, kind, _files_below(Path(folder)))


def add_to_marker(folder: Path, kind: str, names: Iterable[str]) -> None:
    """Mark ``folder`` as siam's (kind ``kind``) with ``names`` (paths relative to it) added to the
    files its marker lists: for a folder that grows file by file over a long run."""
    marker = _read_marker(Path(folder))
    files = set(marker["files"] if marker else []) | set(names)
    _mark(folder, marker["kind"] if marker else kind, sorted(files))


def _read_marker(folder: Path) -> dict | None:
    path = folder / MARKER
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    ok = isinstance(doc, dict) and doc.get("format") == MARKER_FORMAT and isinstance(doc.get("kind"), str) \
        and isinstance(doc.get("files"), list) and all(isinstance(f, str) for f in doc["files"])
    return doc if ok else None


def foreign_files(folder: Path) -> list[str]:
    """Files in ``folder`` that siam did not write: not in its marker's list and not inside a
    nested siam folder. Every file is foreign when the folder has no valid marker."""
    folder = Path(folder)
    marker = _read_marker(folder)
    if marker is None:
        return _files_below(folder)
    listed = set(marker["files"])
    nested: dict[Path, bool] = {}

    def in_siam_subfolder(rel: str) -> bool:
        for parent in list(Path(rel).parents)[:-1]:
            if parent not in nested:
                nested[parent] = _read_marker(folder / parent) is not None and not foreign_files(folder / parent)
            if nested[parent]:
                return True
        return False

    return [f for f in _files_below(folder) if f not in listed and not in_siam_subfolder(f)]


# --- checks ---------------------------------------------------------------------------------


def _overlap(out: Path, inputs: Iterable[Path]) -> list[str]:
    problems = []
    target = out.resolve()
    for given in inputs:
        src = Path(given).resolve()
        if target == src:
            problems.append(f"--out {out}: is the input {given} itself; choose another output folder")
        elif src.is_relative_to(target):
            problems.append(f"--out {out}: contains the input {given}; choose a folder outside it")
        elif target.is_relative_to(src):
            problems.append(f"--out {out}: lies inside the input {given}; choose a folder outside it")
    return problems


def check_output_folder(out: Path, overwrite: bool, inputs: Iterable[Path] = (), kind: str | None = None) -> None:
    """Refuse an output folder that writing would lose data in; call before any long work.

    Args:
        out: the folder a command is about to create or replace.
        overwrite: the user allows replacing an existing folder siam wrote.
        inputs: files and folders the command reads; ``out`` may not be, hold or lie inside one.
        kind: when given, an existing siam folder must be of this kind (a model is not replaced
            by a capture).

    Raises:
        InvalidInputError: naming the folder and why it is refused.
    """
    out = Path(out)
    problems = _overlap(out, inputs)
    if out.exists() and not out.is_dir():
        problems.append(f"--out {out}: is a file, expected a folder (or a path that does not exist)")
    elif out.is_dir() and any(out.iterdir()):
        problems += _replace_problems(out, overwrite, kind)
    if problems:
        raise InvalidInputError("\n".join(problems) if len(problems) > 1 else problems[0])


def _replace_problems(out: Path, overwrite: bool, kind: str | None) -> list[str]:
    if not overwrite:
        return [f"--out {out}: folder exists and is not empty; pass --overwrite to replace it"]
    marker = _read_marker(out)
    if marker is None:
        return [f"--out {out}: folder exists and was not written by siam (no valid {MARKER}); "
                "--overwrite replaces only siam's own output folders, so remove it yourself or choose another"]
    if kind is not None and marker["kind"] != kind:
        return [f"--out {out}: holds a siam {marker['kind']}, expected a {kind} to replace; choose another folder"]
    foreign = foreign_files(out)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        return [f"--out {out}: holds files siam did not write ({shown}); --overwrite keeps away from them, "
                "so move them or choose another folder"]
    return []


def prepare_run_folder(out: Path, kind: str, inputs: Iterable[Path] = ()) -> Path:
    """An output folder that siam fills in place over a long run (a benchmark, the demo): new,
    empty, or one siam wrote of this ``kind`` with nothing else in it. It is marked at once, so
    an interrupted run can be resumed or replaced."""
    out = Path(out)
    check_output_folder(out, overwrite=True, inputs=inputs, kind=kind)
    out.mkdir(parents=True, exist_ok=True)
    marker = _read_marker(out)
    _mark(out, kind, marker["files"] if marker else [])
    return out


# --- writing --------------------------------------------------------------------------------


def replace_file(path: Path, write: Callable[[Path], None]) -> None:
    """Write ``path`` through ``write`` into a temporary sibling renamed over it: a reader sees the
    old file or the whole new one, never a part."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def save_npz(path: Path, arrays: dict) -> None:
    """``np.savez_compressed`` to exactly ``path`` (no ``.npz`` appended), through :func:`replace_file`."""
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    replace_file(path, write)


def write_atomically(out: Path, fill: Callable[[Path], None], kind: str, overwrite: bool = False,
                     inputs: Iterable[Path] = ()) -> Path:
    """Create ``out`` by filling a temporary sibling folder, marking it, and renaming it into place.

    A failure leaves no partial ``out``; an existing ``out`` is replaced only when
    :func:`check_output_folder` allows it, and only once the new folder is complete.
    """
    out = Path(out)
    inputs = list(inputs)
    check_output_folder(out, overwrite, inputs, kind)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # mkdtemp makes it private; the finished folder gets normal permissions
    try:
        fill(tmp)
        write_marker(tmp, kind)
        check_output_folder(out, overwrite, inputs, kind)  # nothing changed under us meanwhile
        if out.exists():
            # A fresh name, never a fixed one: a user's own ".name.old" must survive.
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            old.rmdir()
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
