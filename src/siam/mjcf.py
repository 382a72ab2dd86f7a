"""An exported URDF as a MuJoCo model with its colours.

MuJoCo's URDF import reads meshes but not their materials, so a coloured model would show grey.
:func:`mujoco_spec` imports the URDF (visual geoms kept, the root a body) and gives every geom
whose OBJ names a texture (``map_Kd`` in the OBJ's MTL) a material with that texture.
:func:`write_mujoco_model` writes the same as MJCF next to the URDF (``object_mujoco.xml``, paths
relative to it), which ``mujoco.MjModel.from_xml_path`` and MuJoCo's viewer load as they are.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

MUJOCO_NAME = "object_mujoco.xml"
_MAP_KD = re.compile(r"^\s*map_Kd\s+(\S+)\s*$", re.MULTILINE)
_MTLLIB = re.compile(r"^\s*mtllib\s+(\S+)\s*$", re.MULTILINE)


def obj_texture(obj: Path) -> Path | None:
    """The texture image an OBJ's material library names (None: no material, or no texture)."""
    obj = Path(obj)
    if obj.suffix.lower() != ".obj" or not obj.is_file():
        return None
    with obj.open() as f:
        head = f.read(4096)
    lib = _MTLLIB.search(head)
    if lib is None or not (obj.parent / lib.group(1)).is_file():
        return None
    found = _MAP_KD.search((obj.parent / lib.group(1)).read_text())
    image = None if found is None else obj.parent / found.group(1)
    return image if image is not None and image.is_file() else None


def mujoco_spec(urdf_xml: str | bytes, resolve: Callable[[str], Path]):
    """A ``mujoco.MjSpec`` of the URDF text, each mesh filename given by ``resolve`` (its absolute
    path), textured geoms with their materials."""
    import mujoco
    from lxml import etree

    text = urdf_xml.encode() if isinstance(urdf_xml, str) else urdf_xml
    root = etree.fromstring(text, etree.XMLParser(recover=False))
    files: dict[str, Path] = {}
    for m in root.iter("mesh"):
        path = Path(resolve(m.get("filename", "")))
        m.set("filename", str(path))
        files[path.stem] = path
    for old in root.findall("mujoco"):
        root.remove(old)
    extension = etree.SubElement(root, "mujoco")
    # Keep visuals (they do not collide), full paths, the root as a body, and accept inertias at
    # the triangle-inequality edge (thin slabs).
    etree.SubElement(extension, "compiler", discardvisual="false", strippath="false", fusestatic="false",
                     balanceinertia="true")
    spec = mujoco.MjSpec.from_string(etree.tostring(root).decode())
    materials: dict[str, str] = {}
    for mesh in spec.meshes:
        image = obj_texture(Path(mesh.file))
        if image is None:
            continue
        spec.add_texture(name=f"{mesh.name}_texture", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(image))
        material = spec.add_material(name=f"{mesh.name}_material")
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{mesh.name}_texture"
        materials[mesh.name] = material.name
    for geom in spec.geoms:
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH and geom.meshname in materials:
            geom.material = materials[geom.meshname]
            geom.rgba = [1.0, 1.0, 1.0, 1.0]
    return spec


def write_mujoco_model(urdf: Path) -> Path:
    """Write ``object_mujoco.xml`` beside ``urdf`` (its meshes and textures by paths relative to
    it), as the compiled model writes it."""
    urdf = Path(urdf).resolve()
    folder = urdf.parent
    spec = mujoco_spec(urdf.read_text(), lambda name: folder / name)
    spec.compile()
    xml = spec.to_xml().replace(f'"{folder}/', '"')
    out = folder / MUJOCO_NAME
    out.write_text(xml)
    return out
