"""Dishwasher: a down-hinged front door and a prismatic rack inside."""

import numpy as np

from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, carcass, drawer, hinged_door, knobs, pick, worktop

SIZES = {"tabletop": {"w": (0.32, 0.45), "d": (0.3, 0.4), "h": (0.36, 0.5), "panel": (0.04, 0.07),
                      "styles": ("bar", "flat")},
         "real": {"w": (0.44, 0.6), "d": (0.55, 0.62), "h": (0.82, 0.9), "panel": (0.08, 0.12),
                  "styles": ("bar", "flat", "recessed", "edge")}}


def generate(rng: np.random.Generator, size: str = "tabletop", worktop_seed: int | None = None) -> Asset:
    """A dishwasher; with ``worktop_seed``, built in under a kitchen worktop (``furniture.worktop``)
    drawn from that seed (its own generator: the dishwasher is the one ``rng`` gives without it)."""
    r = SIZES[size]
    w, d, h = rng.uniform(*r["w"]), rng.uniform(*r["d"]), rng.uniform(*r["h"])
    t = 0.015
    body, handle = pick(rng, BODY_COLOURS[2:5]), pick(rng, HANDLE_COLOURS)
    panel_h = rng.uniform(*r["panel"])
    base = Link("base")
    carcass(base, w, d, h, t, body)
    # Control panel across the top of the front, with buttons.
    base.pieces.append(box_between((d / 2 - t, -w / 2, h - panel_h), (d / 2 + 0.02, w / 2, h), body))
    knobs(base, d / 2 + 0.02, np.linspace(-w / 4, w / 4, int(rng.integers(2, 5))), h - panel_h / 2, handle, 0.008)
    door, door_joint = hinged_door("door", "base", d / 2, -w / 2, w / 2, 0.0, h - panel_h, "bottom", body, handle,
                                   pick(rng, r["styles"]), t=0.02, upper=rng.uniform(1.4, 1.57))
    rack_h = (h - panel_h) * 0.35
    rack, rack_joint = drawer("rack", "base", d / 2 - 0.03, d - 0.08, -w / 2 + t, w / 2 - t,
                              t + 0.04, t + 0.04 + rack_h, (0.75, 0.75, 0.78, 1.0), (0.6, 0.6, 0.62, 1.0),
                              "bar", t=0.01, travel=0.7)
    if worktop_seed is not None:
        worktop(base, d, w, h, np.random.default_rng(worktop_seed))
    return Asset("dishwasher", "dishwasher", [base, door, rack], [door_joint, rack_joint])
