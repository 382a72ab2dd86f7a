"""Storage furniture: a carcass with 1-6 parts, drawers (prismatic) and doors (revolute, either hinge)."""

import numpy as np

from siam.errors import InvalidInputError
from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, HANDLE_STYLES, carcass, drawer, hinged_door, pick

PART_KINDS = ("drawer", "door")
MAX_HEIGHT = 0.62


def _random_layout(rng: np.random.Generator) -> list[list[str]]:
    """Rows (bottom to top) of cells, each "drawer", "door" or "double" (two doors)."""
    n_rows = int(rng.integers(1, 4))
    rows = []
    for _ in range(n_rows):
        kind = pick(rng, ("drawer", "door", "double", "drawers2"))
        rows.append(["drawer", "drawer"] if kind == "drawers2" else ["door", "door"] if kind == "double" else [kind])
    return rows


def generate(rng: np.random.Generator, layout: list[list[str]] | None = None) -> Asset:
    """Args:
        layout: rows of cells from the bottom, e.g. ``[["door"], ["drawer"]]``; random when None.
    """
    rows = layout if layout is not None else _random_layout(rng)
    for row in rows:
        for cell in row:
            if cell not in PART_KINDS:
                raise InvalidInputError(f"storage layout: expected cells in {PART_KINDS}, got {cell!r}")
    w, d = rng.uniform(0.38, 0.6), rng.uniform(0.3, 0.4)
    row_h = [rng.uniform(0.12, 0.16) if "drawer" in r else rng.uniform(0.2, 0.3) for r in rows]
    t, plinth = 0.015, rng.uniform(0.02, 0.05)
    # Stay within the arm's workspace: scale rows down so the cabinet is at most MAX_HEIGHT tall.
    fixed = plinth + t * (len(rows) + 1)
    scale = min(1.0, (MAX_HEIGHT - fixed) / sum(row_h))
    row_h = [rh * scale for rh in row_h]
    h = plinth + sum(row_h) + t * (len(rows) + 1)
    body, handle_rgba, style = pick(rng, BODY_COLOURS), pick(rng, HANDLE_COLOURS), pick(rng, HANDLE_STYLES)
    base = Link("base")
    carcass(base, w, d, h, t, body)
    base.pieces.append(box_between((-d / 2, -w / 2, 0.0), (d / 2 - 0.01, w / 2, plinth + t), body))
    links, joints = [base], []
    z = plinth + t
    for r, (row, rh) in enumerate(zip(rows, row_h)):
        if r > 0:  # shelf between rows
            base.pieces.append(box_between((-d / 2, -w / 2, z - t), (d / 2, w / 2, z), body))
        n = len(row)
        inner_w = w - 2 * t
        cell_w = (inner_w - (n - 1) * t) / n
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
                if n == 2:
                    hinge = "right" if c == 0 else "left"
                else:
                    hinge = pick(rng, ("left", "right"))
                # Doors cover the cell's outer edges so the carcass side walls stay behind them.
                y0d = -w / 2 if c == 0 else y0 - t / 2
                y1d = w / 2 if c == n - 1 else y1 + t / 2
                link, joint = hinged_door(name, "base", d / 2, y0d, y1d, z - t / 2, z + rh + t / 2, hinge, body,
                                          handle_rgba, style, upper=rng.uniform(1.5, 2.0))
            links.append(link)
            joints.append(joint)
        z += rh + t
    return Asset("storage", "storage", links, joints)
