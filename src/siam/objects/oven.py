"""Oven: a carcass with a control panel of knobs and a down-hinged door with a window."""

import numpy as np

from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, carcass, hinged_door, knobs, pick

SIZES = {"tabletop": {"w": (0.34, 0.5), "d": (0.3, 0.4), "h": (0.3, 0.42), "panel": (0.05, 0.08)},
         "real": {"w": (0.5, 0.76), "d": (0.55, 0.65), "h": (0.82, 0.95), "panel": (0.1, 0.16)}}


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    r = SIZES[size]
    w, d, h = rng.uniform(*r["w"]), rng.uniform(*r["d"]), rng.uniform(*r["h"])
    t = 0.02
    body, handle_rgba = pick(rng, BODY_COLOURS[2:5] + [(0.12, 0.12, 0.13, 1.0)]), pick(rng, HANDLE_COLOURS)
    panel_h = rng.uniform(*r["panel"])
    base = Link("base")
    carcass(base, w, d, h, t, body)
    base.pieces.append(box_between((d / 2 - t, -w / 2, h - panel_h), (d / 2 + 0.025, w / 2, h), body))
    n_knobs = int(rng.integers(2, 6))
    knobs(base, d / 2 + 0.025, np.linspace(-w * 0.35, w * 0.35, n_knobs), h - panel_h / 2, handle_rgba,
          radius=min(0.016 if size == "tabletop" else 0.022, panel_h * 0.3))
    door, joint = hinged_door("door", "base", d / 2, -w / 2, w / 2, 0.0, h - panel_h, "bottom", body, handle_rgba,
                              "bar", t=0.025, upper=rng.uniform(1.4, 1.57), window=True)
    return Asset("oven", "oven", [base, door], [joint])
