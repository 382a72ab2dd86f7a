"""Strict reading of object files (URDF, MJCF): one parse and validation in front of every engine.

MuJoCo and PyBullet trust what they are given: a link with two parents crashes them, NaNs and
negative masses go in silently. :func:`validate_urdf` and :func:`validate_mjcf` read a file's
bytes once with a non-recovering XML parser and check what the engines assume, collecting every
problem (file, element, expected, got) into one :class:`~siam.errors.ObjectFormatError`.
No byte content makes them raise anything but a :class:`~siam.errors.SiamError`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yourdfpy
from lxml import etree

from siam.errors import ObjectFormatError, format_problems

JOINT_TYPES = ("fixed", "revolute", "continuous", "prismatic")
"""URDF joint types the engines and the scene builder support."""
MOVABLE_JOINT_TYPES = ("revolute", "continuous", "prismatic")
MeshPolicy = Literal["inside", "resolve"]
"""``inside``: mesh paths relative to the file and inside its folder (an exported model);
``resolve``: ``package://``, ``file://`` and absolute paths allowed, resolved by
:func:`resolve_relative` or a caller's handler (an external object)."""

# Relative slack of the inertia checks: exported thin slabs sit at the triangle-inequality edge
# and their moments are written rounded.
_INERTIA_RTOL = 1e-6
_AXIS_MIN_NORM = 1e-9


@dataclass(frozen=True)
class UrdfJointInfo:
    """One ``<joint>`` as validated; angles in rad, lengths in m."""

    name: str
    type: str
    """One of :data:`JOINT_TYPES`."""
    parent: str
    child: str
    lower: float | None
    """``<limit lower>``, None when absent."""
    upper: float | None
    """``<limit upper>``, None when absent."""


@dataclass(frozen=True)
class UrdfTree:
    """What :func:`validate_urdf` checked: the link tree and the mesh files it references."""

    path: Path
    root: str
    """The one link that is no joint's child."""
    links: tuple[str, ...]
    """Link names, file order."""
    joints: tuple[UrdfJointInfo, ...]
    """Joints, file order."""
    mesh_files: tuple[tuple[str, Path], ...]
    """(filename as written, resolved existing file) for each distinct mesh reference."""


def parse_xml_strict(path: Path, what: str = "file") -> etree._Element:
    """The root element of ``path``; broken XML is an error (no recovering parser).

    Raises:
        ObjectFormatError: the file cannot be read or is not well-formed XML.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ObjectFormatError(f"{path}: {what} cannot be read: {exc}") from exc
    return _parse_bytes(data, path, what)


PACKAGE_SEARCH_DEPTH = 4
"""Folders above a model file searched for the package a ``package://`` path names."""


def resolve_relative(fname: str, root: Path) -> str:
    """A mesh path of a model file in folder ``root`` (relative, file:// or package://) as a path."""
    if fname.startswith("package://"):
        fname = fname[len("package://"):]
        package, _, rest = fname.partition("/")
        # package://<pkg>/rest: the model folder itself, with the package name stripped, then the
        # ROS layout (<pkg>/urdf/model.urdf next to <pkg>/meshes/): a folder above named <pkg>.
        candidates = [root / fname, root / rest]
        for above in list(Path(root).resolve().parents)[:PACKAGE_SEARCH_DEPTH]:
            candidates += [above / fname] + ([above / rest] if above.name == package else [])
        for candidate in candidates:
            if candidate.exists():
                return str(candidate)
        return str(root / fname)
    p = Path(fname.removeprefix("file://"))
    return str(p if p.is_absolute() else root / p)


def validate_urdf(path: Path, *, meshes: MeshPolicy = "inside",
                  filename_handler: Callable[[str], str] | None = None,
                  triangle_inequality: bool = True) -> UrdfTree:
    """Parse the URDF at ``path`` strictly and check everything the engines assume.

    Checks: the path is an existing file; well-formed XML with a ``<robot>`` root; unique link
    and joint names; each joint of a supported type between existing links; each link the child
    of at most one joint; exactly one root and no cycle; every number finite (origins, axes,
    limits, dynamics, inertials, geometry sizes, mesh scales, colours); a nonzero axis on movable
    joints; ``lower <= upper``; masses > 0; inertias with positive diagonals, positive
    semi-definite and (unless ``triangle_inequality`` is off) within the triangle inequality;
    each mesh an existing file (and, with ``meshes="inside"``, a relative path inside the file's
    folder).

    Args:
        path: the URDF file.
        meshes: ``"inside"`` (exported models) or ``"resolve"`` (external objects).
        filename_handler: with ``meshes="resolve"``, maps a mesh filename to a path; default
            :func:`resolve_relative` against the file's folder.
        triangle_inequality: check that the two smaller principal moments add up to at least
            the largest; off for files whose engine balances inertias (MuJoCo's
            ``balanceinertia``), such as the xArm's, which break it.

    Returns:
        The validated tree.

    Raises:
        ObjectFormatError: naming every problem found, each with its element.
    """
    path = Path(path)
    root = _read_root(path, "URDF")
    if root.tag != "robot":
        raise ObjectFormatError(f"{path}: URDF does not parse: expected a <robot> root element, got {_tag(root)}")
    problems: list[str] = []
    links = _named(root.findall("link"), "link", problems)
    joint_elements = _named(root.findall("joint"), "joint", problems)
    materials = {el.get("name"): el for el in root.findall("material")}
    for name, el in materials.items():
        problems += _color_problems(el, f"material {name!r}")
    for name, el in links.items():
        problems += _link_problems(el, f"link {name!r}", triangle_inequality)
    joints = []
    for name, el in joint_elements.items():
        info, found = _joint(el, name, links, joint_elements)
        problems += found
        if info is not None:
            joints.append(info)
    tree_root, found = _tree_problems(list(links), joints)
    problems += found
    mesh_files, found = _mesh_files(path, [m.get("filename") for m in root.iter("mesh")], meshes, filename_handler)
    problems += found
    if problems:
        raise ObjectFormatError(format_problems(str(path), problems))
    return UrdfTree(path=path, root=tree_root, links=tuple(links), joints=tuple(joints), mesh_files=mesh_files)


def load_urdf(path: Path, *, meshes: MeshPolicy = "inside", filename_handler: Callable[[str], str] | None = None,
              triangle_inequality: bool = True) -> tuple[UrdfTree, yourdfpy.URDF]:
    """:func:`validate_urdf`, then yourdfpy's object model of the file (which it parses with
    a recovering parser: only after the strict parse has passed).

    Returns:
        ``(tree, urdf)``: the validated :class:`UrdfTree` and a ``yourdfpy.URDF`` (meshes not
        loaded, no scene graph).

    Raises:
        ObjectFormatError: as :func:`validate_urdf`, or yourdfpy rejects the file.
    """
    path = Path(path)
    tree = validate_urdf(path, meshes=meshes, filename_handler=filename_handler,
                         triangle_inequality=triangle_inequality)
    handler = filename_handler or (lambda fname: resolve_relative(fname, path.parent))
    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False, filename_handler=handler)
    except Exception as exc:  # yourdfpy raises lxml and its own errors; both mean "does not parse"
        raise ObjectFormatError(f"{path}: URDF does not parse: {exc}") from exc
    return tree, urdf


# MJCF attributes that hold names or files, never numbers: a name "inf" is no infinity.
_MJCF_TEXT_ATTRIBUTES = frozenset({
    "name", "class", "childclass", "file", "fileright", "fileleft", "fileup", "filedown", "filefront", "fileback",
    "meshdir", "texturedir", "assetdir", "model", "prefix", "content_type", "joint", "joint1", "joint2", "body",
    "body1", "body2", "site", "site1", "site2", "geom", "geom1", "geom2", "mesh", "material", "texture", "hfield",
    "target", "tendon", "tendon1", "tendon2", "actuator", "objname", "refname", "objtype", "reftype", "type",
    "mode", "slidersite", "cranksite", "jointinparent", "user", "key", "plugin", "instance", "texcoord",
})


def validate_mjcf(path: Path) -> etree._Element:
    """Parse the MJCF at ``path`` strictly: an existing file, well-formed XML, a ``<mujoco>``
    root, and every numeric attribute finite (a value whose tokens are all numbers, outside the
    name and file attributes). Included files are not followed; MuJoCo's compiler checks the rest.

    Returns:
        The root element.

    Raises:
        ObjectFormatError: naming every problem found.
    """
    path = Path(path)
    root = _read_root(path, "MJCF")
    if root.tag != "mujoco":
        raise ObjectFormatError(f"{path}: MJCF does not parse: expected a <mujoco> root element, got {_tag(root)}")
    problems = []
    for el in root.iter(etree.Element):
        for key, value in el.attrib.items():
            if key in _MJCF_TEXT_ATTRIBUTES:
                continue
            numbers = _floats(value)
            if numbers is not None and not all(math.isfinite(v) for v in numbers):
                where = f"<{el.tag} name={el.get('name')!r}>" if el.get("name") else f"<{el.tag}> (line {el.sourceline})"
                problems.append(f"{where} {key}: expected finite numbers, got {value!r}")
    if problems:
        raise ObjectFormatError(format_problems(str(path), problems))
    return root


# --- reading --------------------------------------------------------------------------------


def _read_root(path: Path, what: str) -> etree._Element:
    if not path.exists():
        raise ObjectFormatError(f"{path}: expected an existing {what} file, got a path that does not exist")
    if not path.is_file():
        raise ObjectFormatError(f"{path}: expected an existing {what} file, got a path that is not a file")
    return parse_xml_strict(path, what)


def _parse_bytes(data: bytes, path: Path, what: str) -> etree._Element:
    # No entity expansion and no network: a hostile file cannot pull in other files or URLs.
    parser = etree.XMLParser(recover=False, resolve_entities=False, no_network=True, huge_tree=False)
    try:
        root = etree.fromstring(data, parser, base_url=str(path))
    except (etree.LxmlError, ValueError, LookupError) as exc:  # e.g. an unknown encoding declaration
        raise ObjectFormatError(f"{path}: {what} does not parse: {exc}") from exc
    if root is None:
        raise ObjectFormatError(f"{path}: {what} does not parse: the document is empty")
    if root.getroottree().docinfo.internalDTD is not None:
        # Engines and yourdfpy parse the file again, expanding entities; a model needs no DTD.
        raise ObjectFormatError(f"{path}: {what} does not parse: expected no <!DOCTYPE> declarations, got one")
    return root


def _tag(el) -> str:
    return f"<{el.tag}>" if isinstance(el.tag, str) else "no element"


def _floats(text: str | None) -> list[float] | None:
    """The whitespace- or comma-separated numbers of ``text``, or None when it is not all numbers."""
    if text is None:
        return None
    tokens = text.replace(",", " ").split()
    try:
        return [float(t) for t in tokens] if tokens else None
    except ValueError:
        return None


def _numbers(el, attr: str, where: str, problems: list[str], n: tuple[int, ...] = (1,), *,
             required: bool = False) -> list[float] | None:
    """Attribute ``attr`` of ``el`` as ``n`` finite numbers, or None with a problem noted."""
    if el is None:
        return None
    text = el.get(attr)
    if text is None:
        if required:
            problems.append(f"{where}: expected a {attr} attribute, got none")
        return None
    values = _floats(text)
    expected = f"{' or '.join(str(k) for k in n)} finite number{'' if n == (1,) else 's'}"
    if values is None or len(values) not in n or not all(math.isfinite(v) for v in values):
        problems.append(f"{where} {attr}: expected {expected}, got {text!r}")
        return None
    return values


def _named(elements: list, kind: str, problems: list[str]) -> dict:
    """Elements by name; unnamed and repeated names are problems (the first one is kept)."""
    out = {}
    for k, el in enumerate(elements):
        name = el.get("name")
        if not name:
            problems.append(f"{kind} #{k + 1} (line {el.sourceline}): expected a non-empty name attribute, got {name!r}")
        elif name in out:
            problems.append(f"{kind} {name!r}: expected a unique name, got it again at line {el.sourceline}")
        else:
            out[name] = el
    return out


def _origin_problems(el, where: str) -> list[str]:
    problems: list[str] = []
    for origin in el.findall("origin"):
        _numbers(origin, "xyz", f"{where} origin", problems, (3,))
        _numbers(origin, "rpy", f"{where} origin", problems, (3,))
    return problems


def _color_problems(material, where: str) -> list[str]:
    problems: list[str] = []
    for color in material.findall("color"):
        _numbers(color, "rgba", f"{where} color", problems, (4,))
    return problems


def _link_problems(link, where: str, triangle_inequality: bool) -> list[str]:
    problems: list[str] = []
    for inertial in link.findall("inertial"):
        problems += _origin_problems(inertial, f"{where} inertial")
        problems += _inertial_problems(inertial, f"{where} inertial", triangle_inequality)
    for kind in ("visual", "collision"):
        for k, el in enumerate(link.findall(kind)):
            here = f"{where} {kind} {el.get('name')!r}" if el.get("name") else f"{where} {kind} #{k + 1}"
            problems += _origin_problems(el, here)
            problems += _geometry_problems(el.find("geometry"), here)
            for material in el.findall("material"):
                problems += _color_problems(material, f"{here} material")
    return problems


def _inertial_problems(inertial, where: str, triangle_inequality: bool) -> list[str]:
    problems: list[str] = []
    mass_el = inertial.find("mass")
    if mass_el is None:
        problems.append(f"{where}: expected a <mass value> element, got none")
    else:
        mass = _numbers(mass_el, "value", f"{where} mass", problems, required=True)
        if mass is not None and not mass[0] > 0:
            problems.append(f"{where} mass: expected a mass > 0 kg, got {mass[0]}")
    el = inertial.find("inertia")
    if el is None:
        return problems
    values = {}
    for key in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"):
        v = _numbers(el, key, f"{where} inertia", problems, required=key in ("ixx", "iyy", "izz"))
        values[key] = v[0] if v is not None else (None if key in ("ixx", "iyy", "izz") else 0.0)
    if any(v is None for v in values.values()):
        return problems
    diagonal = [values["ixx"], values["iyy"], values["izz"]]
    if not all(d > 0 for d in diagonal):
        problems.append(f"{where} inertia: expected ixx, iyy, izz > 0 kg m^2, got {diagonal}")
        return problems
    I = np.array([[values["ixx"], values["ixy"], values["ixz"]],
                  [values["ixy"], values["iyy"], values["iyz"]],
                  [values["ixz"], values["iyz"], values["izz"]]])
    principal = np.linalg.eigvalsh(I)  # ascending
    slack = _INERTIA_RTOL * principal[-1]
    if principal[0] < -slack:
        problems.append(f"{where} inertia: expected a positive semi-definite tensor, got principal moments "
                        f"{principal.tolist()}")
    elif triangle_inequality and principal[0] + principal[1] < principal[2] - slack:
        # A rigid body's two smaller principal moments add up to at least the largest.
        problems.append(f"{where} inertia: expected principal moments within the triangle inequality "
                        f"(I1 + I2 >= I3), got {principal.tolist()}")
    return problems


def _geometry_problems(geometry, where: str) -> list[str]:
    problems: list[str] = []
    if geometry is None:
        return problems
    shapes = [el for el in geometry if isinstance(el.tag, str)]
    if len(shapes) != 1:
        problems.append(f"{where} geometry: expected one of <box>, <cylinder>, <sphere>, <mesh>, "
                        f"got {[el.tag for el in shapes] or 'none'}")
    for el in shapes:
        sizes = []
        if el.tag == "box":
            sizes = _numbers(el, "size", f"{where} box", problems, (3,), required=True) or []
        elif el.tag == "cylinder":
            sizes = [v for key in ("radius", "length")
                     for v in _numbers(el, key, f"{where} cylinder", problems, required=True) or []]
        elif el.tag == "sphere":
            sizes = _numbers(el, "radius", f"{where} sphere", problems, required=True) or []
        elif el.tag == "mesh":
            if not el.get("filename"):
                problems.append(f"{where} mesh: expected a non-empty filename attribute, got {el.get('filename')!r}")
            sizes = _numbers(el, "scale", f"{where} mesh", problems, (1, 3)) or []
            if any(s == 0 for s in sizes):
                problems.append(f"{where} mesh scale: expected nonzero factors, got {el.get('scale')!r}")
            continue
        else:
            problems.append(f"{where} geometry: expected <box>, <cylinder>, <sphere> or <mesh>, got <{el.tag}>")
        if not all(s > 0 for s in sizes):
            problems.append(f"{where} {el.tag}: expected sizes > 0 m, got {sizes}")
    return problems


def _joint(el, name: str, links: dict, joints: dict) -> tuple[UrdfJointInfo | None, list[str]]:
    """The joint ``name`` and its problems; None when it cannot take part in the tree."""
    where = f"joint {name!r}"
    problems = _origin_problems(el, where)
    jtype = el.get("type")
    if jtype not in JOINT_TYPES:
        problems.append(f"{where}: expected type one of {list(JOINT_TYPES)}, got {jtype!r}")
    ends = {}
    for end in ("parent", "child"):
        tags = el.findall(end)
        link = tags[0].get("link") if len(tags) == 1 else None
        if len(tags) != 1:
            problems.append(f"{where}: expected one <{end} link=...> element, got {len(tags)}")
        elif not link:
            problems.append(f"{where} {end}: expected a link name, got {link!r}")
        elif link not in links:
            problems.append(f"{where} {end}: expected an existing link, got {link!r}")
        else:
            ends[end] = link
    axis_el = el.find("axis")
    axis = _numbers(axis_el, "xyz", f"{where} axis", problems, (3,))
    if jtype in MOVABLE_JOINT_TYPES and axis is not None and math.hypot(*axis) < _AXIS_MIN_NORM:
        problems.append(f"{where} axis: expected a nonzero direction, got {axis_el.get('xyz')!r}")
    lower = upper = None
    limit = el.find("limit")
    if limit is not None:
        lo = _numbers(limit, "lower", f"{where} limit", problems)
        hi = _numbers(limit, "upper", f"{where} limit", problems)
        _numbers(limit, "effort", f"{where} limit", problems)
        _numbers(limit, "velocity", f"{where} limit", problems)
        lower = lo[0] if lo is not None else None
        upper = hi[0] if hi is not None else None
        if jtype in ("revolute", "prismatic") and lower is not None and upper is not None and lower > upper:
            problems.append(f"{where} limit: expected lower <= upper, got lower {lower} > upper {upper}")
    dynamics = el.find("dynamics")
    for key in ("damping", "friction"):
        v = _numbers(dynamics, key, f"{where} dynamics", problems)
        if v is not None and v[0] < 0:
            problems.append(f"{where} dynamics {key}: expected >= 0, got {v[0]}")
    mimic = el.find("mimic")
    if mimic is not None:
        if mimic.get("joint") not in joints:
            problems.append(f"{where} mimic: expected an existing joint, got {mimic.get('joint')!r}")
        _numbers(mimic, "multiplier", f"{where} mimic", problems)
        _numbers(mimic, "offset", f"{where} mimic", problems)
    if len(ends) != 2:
        return None, problems
    return UrdfJointInfo(name, jtype, ends["parent"], ends["child"], lower, upper), problems


def _tree_problems(links: list[str], joints: list[UrdfJointInfo]) -> tuple[str, list[str]]:
    """The root link and the problems of the joint graph: two parents, no or several roots, cycles."""
    problems = []
    parents: dict[str, list[UrdfJointInfo]] = {}
    for j in joints:
        parents.setdefault(j.child, []).append(j)
    for link, js in parents.items():
        if len(js) > 1:
            got = ", ".join(f"joint {j.name!r} (parent {j.parent!r})" for j in js)
            problems.append(f"link {link!r}: expected at most one parent joint, got {len(js)}: {got}")
    roots = [name for name in links if name not in parents]
    if not links:
        problems.append("expected at least one <link>, got none")
    elif len(roots) != 1:
        problems.append(f"expected exactly one root link (a link that is no joint's child), got "
                        f"{len(roots)}{': ' + ', '.join(map(repr, roots)) if roots else ''}")
    # Walk down from the roots; a link never reached hangs below a cycle of parent links.
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j.child)
    reached, stack = set(roots), list(roots)
    while stack:
        for child in children.get(stack.pop(), []):
            if child not in reached:
                reached.add(child)
                stack.append(child)
    seen_cycles: set[frozenset] = set()
    for link in links:
        if link in reached:
            continue
        # Follow first parents upwards until a link repeats: that loop is the cycle.
        path: list[str] = []
        while link not in path:
            path.append(link)
            link = parents[link][0].parent
        cycle = path[path.index(link):]
        if frozenset(cycle) not in seen_cycles:
            seen_cycles.add(frozenset(cycle))
            loop = " -> ".join(repr(x) for x in [*reversed(cycle), cycle[-1]])
            problems.append(f"expected a tree of links, got a cycle: {loop}")
    return (roots[0] if len(roots) == 1 else ""), problems


def _mesh_files(path: Path, filenames: list[str | None], policy: MeshPolicy,
                handler: Callable[[str], str] | None) -> tuple[tuple[tuple[str, Path], ...], list[str]]:
    """Each distinct mesh filename with its resolved file, and the problems of those references."""
    folder = path.resolve().parent
    files, problems = [], []
    for fname in dict.fromkeys(f for f in filenames if f):
        if policy == "inside":
            if "://" in fname or Path(fname).is_absolute():
                problems.append(f"mesh {fname!r}: expected a path relative to the URDF's folder, got "
                                f"{'a URL' if '://' in fname else 'an absolute path'}")
                continue
            try:
                resolved = (folder / fname).resolve()
            except (OSError, ValueError) as exc:  # a name too long or holding NUL
                problems.append(f"mesh {fname!r}: expected a path inside {folder}, got one that does not resolve: {exc}")
                continue
            if not resolved.is_relative_to(folder):
                problems.append(f"mesh {fname!r}: expected a path inside {folder}, got one resolving to {resolved}")
                continue
        else:
            try:
                resolved = Path(handler(fname) if handler is not None else resolve_relative(fname, path.parent))
            except (OSError, ValueError) as exc:
                problems.append(f"mesh {fname!r}: expected a path the file handler resolves, got {exc}")
                continue
        try:
            state = "ok" if resolved.is_file() else "is not a file" if resolved.exists() else "does not exist"
        except (OSError, ValueError) as exc:  # a name too long or holding NUL
            state = f"cannot be read ({exc})"
        if state != "ok":
            problems.append(f"mesh {fname!r}: expected an existing file, got {resolved}, which {state}")
            continue
        files.append((fname, resolved))
    return tuple(files), problems
