"""External articulated objects (URDF, MJCF): the files a model needs, for copying into gt/."""

from __future__ import annotations

import shutil
from pathlib import Path

# Re-exported: the strict parser and the mesh path rule live with the URDF/MJCF validators.
from siam.urdf_io import parse_xml_strict, resolve_relative

__all__ = ["copy_model_files", "parse_xml_strict", "referenced_files", "resolve_relative"]


def referenced_files(path: Path) -> list[Path]:
    """The model file and every file it references (meshes, textures, includes), resolved."""
    path = Path(path).resolve()
    root = parse_xml_strict(path)
    files = [path]
    if root.tag == "robot":  # URDF
        files += [Path(resolve_relative(m.get("filename"), path.parent)) for m in root.iter("mesh") if m.get("filename")]
        return files
    compiler = root.find("compiler")
    assetdir = compiler.get("assetdir", "") if compiler is not None else ""
    meshdir = compiler.get("meshdir", assetdir) if compiler is not None else ""
    texturedir = compiler.get("texturedir", assetdir) if compiler is not None else ""
    for el in root.iter():
        rel = el.get("file") if isinstance(el.tag, str) else None
        if rel is None:
            continue
        base = {"mesh": meshdir, "skin": meshdir, "texture": texturedir, "hfield": texturedir}.get(el.tag, "")
        p = Path(rel) if Path(rel).is_absolute() else path.parent / base / rel
        files.append(p.resolve())
        if el.tag == "include":
            files += referenced_files(p)[1:]
    return files


def copy_model_files(path: Path, dst: Path) -> list[str]:
    """Copy the model and the files it references into ``dst``, keeping relative paths.

    Returns:
        The referenced files that lie outside the model's folder and were not copied.
    """
    path = Path(path).resolve()
    skipped = []
    for f in dict.fromkeys(referenced_files(path)):
        try:
            rel = f.relative_to(path.parent)
        except ValueError:
            skipped.append(str(f))
            continue
        if f.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, dst / rel)
    return skipped
