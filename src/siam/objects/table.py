"""Table: a top on four legs with one or two drawers in the apron (prismatic)."""

import numpy as np

from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, drawer, pick

SIZES = {"tabletop": {"w": (0.42, 0.6), "d": (0.32, 0.42), "h": (0.3, 0.42), "top": (0.02, 0.03), "leg": (0.025, 0.04),
                      "apron": (0.08, 0.11), "styles": ("bar", "knob", "flat")},
         "real": {"w": (0.8, 1.6), "d": (0.6, 0.9), "h": (0.7, 0.78), "top": (0.025, 0.04), "leg": (0.04, 0.07),
                  "apron": (0.1, 0.14), "styles": ("bar", "knob", "flat", "recessed", "edge")}}


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    r = SIZES[size]
    w, d, h = rng.uniform(*r["w"]), rng.uniform(*r["d"]), rng.uniform(*r["h"])
    top_t, leg, apron_h, t = rng.uniform(*r["top"]), rng.uniform(*r["leg"]), rng.uniform(*r["apron"]), 0.012
    body, handle_rgba = pick(rng, BODY_COLOURS[:2] + BODY_COLOURS[2:4]), pick(rng, HANDLE_COLOURS)
    base = Link("base", [box_between((-d / 2, -w / 2, h - top_t), (d / 2, w / 2, h), body)])
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (d / 2 - leg / 2 - 0.01), sy * (w / 2 - leg / 2 - 0.01)
            base.pieces.append(box_between((x - leg / 2, y - leg / 2, 0.0), (x + leg / 2, y + leg / 2, h - top_t), body))
    # Drawer housing under the top: bottom, back and side panels.
    xa0, xa1 = -d / 2 + 0.01, d / 2 - 0.01
    ya0, ya1 = -w / 2 + 0.01 + leg, w / 2 - 0.01 - leg
    za0 = h - top_t - apron_h
    base.pieces += [
        box_between((xa0, ya0, za0), (xa1, ya1, za0 + t), body),
        box_between((xa0, ya0, za0), (xa0 + t, ya1, h - top_t), body),
        box_between((xa0, ya0 - 0.0, za0), (xa1, ya0 + t, h - top_t), body),
        box_between((xa0, ya1 - t, za0), (xa1, ya1, h - top_t), body),
    ]
    n = int(rng.integers(1, 3))
    links, joints = [base], []
    cell = (ya1 - ya0 - 2 * t - (n - 1) * t) / n
    for k in range(n):
        y0 = ya0 + t + k * (cell + t)
        if k > 0:
            base.pieces.append(box_between((xa0, y0 - t, za0), (xa1, y0, h - top_t), body))
        link, joint = drawer(f"drawer_{k}", "base", xa1, xa1 - xa0 - 0.03, y0, y0 + cell, za0 + t, h - top_t,
                             body, handle_rgba, pick(rng, r["styles"]), t=0.012 if size == "tabletop" else 0.018)
        links.append(link)
        joints.append(joint)
    return Asset("table", "table", links, joints)
