"""Storage furniture: a carcass with 1-6 parts, drawers (prismatic) and doors (revolute, either hinge)."""

import numpy as np

from siam.errors import InvalidInputError
from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import (
    BODY_COLOURS,
    HANDLE_COLOURS,
    HANDLE_STYLES,
    REAL_HANDLE_STYLES,
    WALL_COLOURS,
    back_wall,
    carcass,
    drawer,
    hinged_door,
    pick,
    worktop,
)

PART_KINDS = ("drawer", "door")
MAX_HEIGHT = 0.62
MAX_FRONTS = 8
TALL_HEIGHT_M = (1.8, 2.2)
"""``tall_seed``: a tall unit's height (a pantry cabinet, a wardrobe, a broom cupboard)."""


def _random_layout(rng: np.random.Generator) -> list[list[str]]:
    """Rows (bottom to top) of cells, each "drawer", "door" or "double" (two doors)."""
    n_rows = int(rng.integers(1, 4))
    rows = []
    for _ in range(n_rows):
        kind = pick(rng, ("drawer", "door", "double", "drawers2"))
        rows.append(["drawer", "drawer"] if kind == "drawers2" else ["door", "door"] if kind == "double" else [kind])
    return rows


def _real_layout(rng: np.random.Generator, w: float, mounted: bool) -> list[list[str]]:
    """Rows of a real cabinet ``w`` wide: each row as many fronts as its width takes (drawers
    about 0.45 m, doors about 0.5 m), at most ``MAX_FRONTS`` in all; a wall cabinet has doors."""
    if mounted:
        return [["door"] * max(1, min(4, int(round(w / 0.45))))]
    rows: list[list[str]] = []
    for _ in range(int(rng.integers(1, 5))):
        kind = "door" if (rows and rows[-1][0] == "door") else pick(rng, PART_KINDS)
        n = max(1, min(4, int(round(w / (0.45 if kind == "drawer" else 0.5)))))
        if sum(map(len, rows)) + n > MAX_FRONTS:
            break
        rows.append([kind] * n)
    return rows or [["door"]]


def _tall_unit(rng: np.random.Generator) -> tuple[list[list[str]], list[float], float, float, float]:
    """A tall unit from its own generator: 0.4-1.2 m wide, 1.8-2.2 m tall, one or two full-height
    doors, sometimes a row of drawers below them or a short row of doors above (as a pantry or a
    wardrobe has). Returns the rows (bottom to top), their heights, the width, depth and plinth."""
    w, d, height = rng.uniform(0.4, 1.2), rng.uniform(0.4, 0.62), rng.uniform(*TALL_HEIGHT_M)
    n = 1 if w < 0.6 else 2
    rows, row_h = [["door"] * n], [1.0]
    below = rng.uniform()
    if below < 0.25:
        rows, row_h = [["drawer"] * n] + rows, [0.2] + row_h
    elif below < 0.5:
        rows, row_h = rows + [["door"] * n], row_h + [0.35]
    plinth, t = rng.uniform(0.05, 0.1), 0.018
    scale = (height - plinth - t * (len(rows) + 1)) / sum(row_h)
    return rows, [rh * scale for rh in row_h], w, d, plinth


def _dimensions(rng: np.random.Generator, rows, size: str, mounted: bool, w: float):
    """Width, depth, row heights, panel thickness and plinth of the cabinet (tabletop: all drawn
    here, in the order earlier versions drew them; real: ``w`` is given)."""
    if size == "tabletop":
        w, d = rng.uniform(0.38, 0.6), rng.uniform(0.3, 0.4)
        row_h = [rng.uniform(0.12, 0.16) if "drawer" in r else rng.uniform(0.2, 0.3) for r in rows]
        t, plinth = 0.015, rng.uniform(0.02, 0.05)
        # Stay within the arm's workspace: scale rows down so the cabinet is at most MAX_HEIGHT tall.
        fixed = plinth + t * (len(rows) + 1)
        scale = min(1.0, (MAX_HEIGHT - fixed) / sum(row_h))
    else:
        d = rng.uniform(0.3, 0.38) if mounted else rng.uniform(0.45, 0.6)
        row_h = [rng.uniform(0.14, 0.25) if "drawer" in r else rng.uniform(0.4, 0.7) for r in rows]
        t, plinth = 0.018, (0.0 if mounted else rng.uniform(0.08, 0.12))
        height = rng.uniform(0.5, 0.75) if mounted else rng.uniform(0.7, 0.9)
        scale = (height - plinth - t * (len(rows) + 1)) / sum(row_h)
    return w, d, [rh * scale for rh in row_h], t, plinth


def _hinge(rng: np.random.Generator, n: int, c: int, size: str) -> str:
    """Doors side by side open away from each other in pairs; a door alone takes either side."""
    if n == 2 or (size == "real" and c < n - n % 2):
        return "right" if c % 2 == 0 else "left"
    return pick(rng, ("left", "right"))


def generate(rng: np.random.Generator, layout: list[list[str]] | None = None, size: str = "tabletop",
             worktop_seed: int | None = None, tall_seed: int | None = None) -> Asset:
    """Args:
        layout: rows of cells from the bottom, e.g. ``[["door"], ["drawer"]]``; random when None.
        size: ``tabletop`` (at most ``MAX_HEIGHT`` tall) or ``real``: base cabinets 0.7-0.9 m
            tall and 0.4-1.8 m wide with up to ``MAX_FRONTS`` fronts, a third of them without a
            handle, half against a wall; or (a quarter) wall cabinets hung at 1.4-1.5 m.
        worktop_seed: a base cabinet carries a kitchen worktop (``furniture.worktop``) drawn from
            this seed (its own generator: the cabinet is the one ``rng`` gives without it); None: none.
        tall_seed: real size only: a tall unit instead (``_tall_unit``, drawn from this seed), its
            colours, handles and wall still drawn from ``rng``; it takes no worktop.
    """
    if tall_seed is not None and (size != "real" or layout is not None):
        raise InvalidInputError(f"storage tall_seed: only a real-size cabinet of random layout, got size {size!r}")
    mounted, w, wall = False, 0.0, False
    if size == "real":
        mounted = layout is None and rng.uniform() < 0.25
        w = rng.uniform(0.5, 1.2) if mounted else rng.uniform(0.4, 1.8)
        wall = mounted or rng.uniform() < 0.5
    rows = layout if layout is not None else (_random_layout(rng) if size == "tabletop" else _real_layout(rng, w, mounted))
    for row in rows:
        for cell in row:
            if cell not in PART_KINDS:
                raise InvalidInputError(f"storage layout: expected cells in {PART_KINDS}, got {cell!r}")
    w, d, row_h, t, plinth = _dimensions(rng, rows, size, mounted, w)
    if tall_seed is not None:
        rows, row_h, w, d, plinth = _tall_unit(np.random.default_rng(tall_seed))
        mounted, worktop_seed = False, None
    h = plinth + sum(row_h) + t * (len(rows) + 1)
    styles = HANDLE_STYLES if size == "tabletop" else REAL_HANDLE_STYLES
    body, handle_rgba, style = pick(rng, BODY_COLOURS), pick(rng, HANDLE_COLOURS), pick(rng, styles)
    base = Link("base")
    carcass(base, w, d, h, t, body)
    base.pieces.append(box_between((-d / 2, -w / 2, 0.0), (d / 2 - 0.01, w / 2, plinth + t), body))
    links, joints = [base], []
    z = plinth + t
    for r, (row, rh) in enumerate(zip(rows, row_h)):
        if r > 0:  # shelf between rows
            base.pieces.append(box_between((-d / 2, -w / 2, z - t), (d / 2, w / 2, z), body))
        n = len(row)
        cell_w = (w - 2 * t - (n - 1) * t) / n
        for c, cell in enumerate(row):
            y0 = -w / 2 + t + c * (cell_w + t)
            y1 = y0 + cell_w
            if c > 0:  # vertical divider
                base.pieces.append(box_between((-d / 2, y0 - t, z), (d / 2, y0, z + rh), body))
            name = f"{cell}_{r}_{c}"
            if cell == "drawer":
                link, joint = drawer(name, "base", d / 2, d - 0.04, y0, y1, z, z + rh, body, handle_rgba,
                                     "knob" if style == "knob" and cell_w < 0.25 else ("bar" if style == "knob" else style))
            else:
                hinge = _hinge(rng, n, c, size)
                # Doors cover the cell's outer edges so the carcass side walls stay behind them.
                y0d = -w / 2 if c == 0 else y0 - t / 2
                y1d = w / 2 if c == n - 1 else y1 + t / 2
                link, joint = hinged_door(name, "base", d / 2, y0d, y1d, z - t / 2, z + rh + t / 2, hinge, body,
                                          handle_rgba, style, upper=rng.uniform(1.5, 2.0))
            links.append(link)
            joints.append(joint)
        z += rh + t
    if worktop_seed is not None and not mounted:
        worktop(base, d, w, h, np.random.default_rng(worktop_seed))
    asset = Asset("storage", "storage", links, joints)
    if mounted:
        asset = asset.translated([0.0, 0.0, rng.uniform(1.4, 1.5)])
    if wall:
        top = float(asset.extent[1, 2]) + 0.2
        back_wall(asset.links[0], -d / 2, -w / 2 - 0.15, w / 2 + 0.15, top, pick(rng, WALL_COLOURS))
    return asset
