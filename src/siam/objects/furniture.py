"""Building blocks shared by the category generators: carcasses, doors, drawers, lids, colours.

Every builder works in the object frame (x forward, y left, z up) at the rest state and returns
the links and joints it made; the category modules only choose dimensions and layouts.
"""

from __future__ import annotations

import numpy as np

from siam.objects.asset import JointSpec, Link, Piece, box_between, cylinder, make_handle
from siam.types import JointType

BODY_COLOURS = [
    (0.82, 0.70, 0.52, 1.0),  # light oak
    (0.55, 0.38, 0.24, 1.0),  # walnut
    (0.92, 0.92, 0.90, 1.0),  # white
    (0.55, 0.57, 0.60, 1.0),  # steel grey
    (0.30, 0.34, 0.40, 1.0),  # slate
    (0.66, 0.20, 0.18, 1.0),  # red
    (0.25, 0.45, 0.35, 1.0),  # green
]
HANDLE_COLOURS = [(0.10, 0.10, 0.10, 1.0), (0.78, 0.78, 0.80, 1.0), (0.70, 0.55, 0.25, 1.0)]
HANDLE_STYLES = ("bar", "knob", "flat")
REAL_HANDLE_STYLES = ("bar", "knob", "flat", "recessed", "edge", "edge")
"""Real fronts: a third have no handle (recessed grips, or none: the free edge is gripped)."""
WORKTOP_COLOURS = [
    (0.45, 0.45, 0.47, 1.0),  # grey stone
    (0.12, 0.12, 0.13, 1.0),  # black
    (0.95, 0.95, 0.93, 1.0),  # white
    (0.70, 0.55, 0.35, 1.0),  # wood
    (0.85, 0.80, 0.70, 1.0),  # beige
]
WALL_COLOURS = [(0.93, 0.92, 0.88, 1.0), (0.85, 0.82, 0.75, 1.0), (0.75, 0.78, 0.80, 1.0)]
EDGE_INSET = 0.012  # an edge grip pinches the front this far in from its free edge (m)
GLASS = (0.08, 0.10, 0.12, 1.0)


def pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def shade(rgba, factor: float):
    r, g, b, a = rgba
    return (min(r * factor, 1.0), min(g * factor, 1.0), min(b * factor, 1.0), a)


def carcass(link: Link, w: float, d: float, h: float, t: float, rgba, z0: float = 0.0, top: bool = True) -> None:
    """A box open at the front (x = +d/2): back, sides, bottom and optionally a top panel."""
    x0, x1, y0, y1 = -d / 2, d / 2, -w / 2, w / 2
    link.pieces += [
        box_between((x0, y0, z0), (x0 + t, y1, h), rgba),
        box_between((x0, y0, z0), (x1, y0 + t, h), rgba),
        box_between((x0, y1 - t, z0), (x1, y1, h), rgba),
        box_between((x0, y0, z0), (x1, y1, z0 + t), rgba),
    ]
    if top:
        link.pieces.append(box_between((x0, y0, h - t), (x1, y1, h), rgba))


def hinged_door(name: str, parent: str, x_front: float, y0: float, y1: float, z0: float, z1: float,
                hinge: str, rgba, handle_rgba, style: str, t: float = 0.018,
                upper: float = 1.7, window: bool = False) -> tuple[Link, JointSpec]:
    """A door panel in front of an opening, hinged on a vertical edge ("left"/"right") or the
    bottom edge ("bottom"); positive joint motion swings it outward (+x)."""
    gap = 0.002
    y0, y1, z0, z1 = y0 + gap, y1 - gap, z0 + gap, z1 - gap
    door = Link(name, [box_between((x_front, y0, z0), (x_front + t, y1, z1), rgba)])
    face = x_front + t
    if window:
        iy, iz = (y1 - y0) * 0.18, (z1 - z0) * 0.2
        door.pieces.append(box_between((face, y0 + iy, z0 + iz), (face + 0.002, y1 - iy, z1 - iz * 1.6), GLASS))
        face += 0.002
    inset = EDGE_INSET if style == "edge" else 0.035
    if hinge == "left":  # hinge at y1, handle near y0
        origin, axis = np.array([x_front, y1, (z0 + z1) / 2]), np.array([0.0, 0.0, 1.0])
        pieces, handle = make_handle(style, (face, y0 + inset, (z0 + z1) / 2), "z", min(0.12, (z1 - z0) * 0.5), (1, 0, 0), handle_rgba)
    elif hinge == "right":  # hinge at y0, handle near y1
        origin, axis = np.array([x_front, y0, (z0 + z1) / 2]), np.array([0.0, 0.0, -1.0])
        pieces, handle = make_handle(style, (face, y1 - inset, (z0 + z1) / 2), "z", min(0.12, (z1 - z0) * 0.5), (1, 0, 0), handle_rgba)
    elif hinge == "bottom":  # hinge along y at z0, handle near the top edge
        origin, axis = np.array([x_front, (y0 + y1) / 2, z0]), np.array([0.0, 1.0, 0.0])
        pieces, handle = make_handle("bar" if style == "knob" else style, (face, (y0 + y1) / 2, z1 - inset), "y",
                                     min(0.6 * (y1 - y0), 0.25), (1, 0, 0), handle_rgba)
    else:
        raise ValueError(f"hinge: expected left, right or bottom, got {hinge!r}")
    door.pieces += pieces
    door.handles.append(handle)
    joint = JointSpec(f"{name}_joint", JointType.REVOLUTE, parent, name, origin, axis, 0.0, float(upper))
    return door, joint


def drawer(name: str, parent: str, x_front: float, depth: float, y0: float, y1: float, z0: float, z1: float,
           rgba, handle_rgba, style: str, t: float = 0.015, travel: float = 0.75) -> tuple[Link, JointSpec]:
    """A drawer whose front closes the opening at ``x_front``; it slides out along +x."""
    gap = 0.003
    y0, y1, z0, z1 = y0 + gap, y1 - gap, z0 + gap, z1 - gap
    inner = shade(rgba, 0.85)
    tw = 0.01  # tray wall
    xb = x_front - depth
    link = Link(name, [
        box_between((x_front, y0, z0), (x_front + t, y1, z1), rgba),  # front panel
        box_between((xb, y0 + gap, z0), (x_front, y1 - gap, z0 + tw), inner),  # tray bottom
        box_between((xb, y0 + gap, z0), (x_front, y0 + gap + tw, z1 - 0.02), inner),
        box_between((xb, y1 - gap - tw, z0), (x_front, y1 - gap, z1 - 0.02), inner),
        box_between((xb, y0 + gap, z0), (xb + tw, y1 - gap, z1 - 0.02), inner),  # tray back
    ])
    z_grip = z1 - EDGE_INSET if style == "edge" else (z1 - 0.03 if style == "recessed" else (z0 + z1) / 2)
    pieces, handle = make_handle(style, (x_front + t, (y0 + y1) / 2, z_grip), "y",
                                 min(0.5 * (y1 - y0), 0.16), (1, 0, 0), handle_rgba)
    link.pieces += pieces
    link.handles.append(handle)
    origin = np.array([x_front, (y0 + y1) / 2, (z0 + z1) / 2])
    joint = JointSpec(f"{name}_joint", JointType.PRISMATIC, parent, name, origin, np.array([1.0, 0, 0]),
                      0.0, float(travel * depth), damping=5.0)
    return link, joint


def top_lid(name: str, parent: str, d: float, w: float, z: float, t: float, rgba, handle_rgba,
            upper: float = 1.9, overhang: float = 0.005) -> tuple[Link, JointSpec]:
    """A lid lying on top (at height ``z``), hinged along its back edge; it lifts up."""
    x0, x1 = -d / 2 - overhang, d / 2 + overhang
    lid = Link(name, [box_between((x0, -w / 2 - overhang, z), (x1, w / 2 + overhang, z + t), rgba)])
    pieces, handle = make_handle("flat", (x1, 0.0, z + t / 2), "y", min(0.4 * w, 0.12), (1, 0, 0), handle_rgba)
    lid.pieces += pieces
    lid.handles.append(handle)
    joint = JointSpec(f"{name}_joint", JointType.REVOLUTE, parent, name, np.array([x0, 0.0, z]),
                      np.array([0.0, -1.0, 0.0]), 0.0, float(upper))
    return lid, joint


def worktop(link: Link, d: float, w: float, h: float, rng: np.random.Generator) -> None:
    """A kitchen worktop on a cabinet ``d`` deep and ``w`` wide whose top is at ``h``: a slab
    2-4 cm thick overhanging the front by 1-3 cm (and the sides by up to 2 cm), in a colour of
    its own; part of the static base, as a kitchen's is."""
    front, side, thick = rng.uniform(0.01, 0.03), rng.uniform(0.0, 0.02), rng.uniform(0.02, 0.04)
    link.pieces.append(box_between((-d / 2, -w / 2 - side, h), (d / 2 + front, w / 2 + side, h + thick),
                                   pick(rng, WORKTOP_COLOURS)))


def back_wall(link: Link, x_back: float, y0: float, y1: float, top: float, rgba, t: float = 0.05) -> None:
    """A stretch of wall behind the object, from the floor to ``top`` (part of its static base)."""
    link.pieces.append(box_between((x_back - t, y0, 0.0), (x_back, y1, top), rgba))


def surround(links: list[Link], rng: np.random.Generator) -> None:
    """A stretch of wall the object is built into (a wall safe, an integrated dishwasher, a unit set
    in a niche): plain static panels to its left and right, above it and, when it hangs, below
    it, their faces 2 cm behind to 1 cm proud of the carcass front (the base link's, ``links[0]``,
    frontmost face), 3-10 mm clear of the outline of what reaches the front (a wall behind the
    object is not), 10-60 cm wide, no seams and no handles; added to the static base. The wall's
    colour is a wall's or a cabinet's."""
    front = max(p.mesh().bounds[1, 0] for p in links[0].pieces if not p.cut)
    bounds = np.array([b for link in links for p in link.pieces if not p.cut
                       for b in [p.mesh().bounds] if b[1, 0] > front - 0.05])
    lo, hi = bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)
    x_face = front + rng.uniform(-0.02, 0.01)
    gap, rgba = rng.uniform(0.003, 0.01), pick(rng, WALL_COLOURS + BODY_COLOURS)
    left, right = lo[1] - gap - rng.uniform(0.1, 0.6), hi[1] + gap + rng.uniform(0.1, 0.6)
    top = min(hi[2] + gap + rng.uniform(0.1, 0.6), max(2.4, hi[2] + gap + 0.1))
    bottom = 0.0 if lo[2] < 0.05 else max(0.0, lo[2] - gap - rng.uniform(0.1, 0.6))
    x0 = x_face - 0.1
    base = links[0]
    base.pieces += [box_between((x0, left, bottom), (x_face, lo[1] - gap, top), rgba),
                    box_between((x0, hi[1] + gap, bottom), (x_face, right, top), rgba),
                    box_between((x0, lo[1] - gap, hi[2] + gap), (x_face, hi[1] + gap, top), rgba)]
    if lo[2] - gap > bottom + 0.01:
        base.pieces.append(box_between((x0, lo[1] - gap, bottom), (x_face, hi[1] + gap, lo[2] - gap), rgba))


def knobs(link: Link, x_face: float, ys, z: float, rgba, radius: float = 0.012) -> None:
    """Decorative knobs (fixed to the body) on a front face."""
    for y in ys:
        link.pieces.append(cylinder((x_face + 0.008, y, z), radius, 0.016, "x", rgba))


__all__ = ["BODY_COLOURS", "HANDLE_COLOURS", "HANDLE_STYLES", "REAL_HANDLE_STYLES", "WALL_COLOURS", "Piece",
           "WORKTOP_COLOURS", "back_wall", "carcass", "drawer", "hinged_door", "knobs", "pick", "shade", "surround", "top_lid",
           "worktop"]
