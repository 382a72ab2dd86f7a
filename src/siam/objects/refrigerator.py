"""Refrigerator: a tall carcass with one or two revolute doors (side by side or freezer on top)."""

import numpy as np

from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, carcass, hinged_door, pick

SIZES = {"tabletop": {"w": (0.3, 0.42), "d": (0.28, 0.36), "h": (0.5, 0.66), "t": 0.02, "door": 0.025,
                      "styles": ("bar",)},
         "real": {"w": (0.6, 0.9), "d": (0.6, 0.75), "h": (1.5, 2.0), "t": 0.04, "door": 0.05,
                  "styles": ("bar", "recessed", "edge")}}


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    r = SIZES[size]
    w, d, h = rng.uniform(*r["w"]), rng.uniform(*r["d"]), rng.uniform(*r["h"])
    t = r["t"]
    body, handle_rgba = pick(rng, BODY_COLOURS[2:5]), pick(rng, HANDLE_COLOURS)
    base = Link("base")
    carcass(base, w, d, h, t, body)
    layout = pick(rng, ("single", "side_by_side", "freezer_top"))
    links, joints = [base], []
    upper = float(rng.uniform(1.5, 1.9))
    if layout == "single":
        hinge = pick(rng, ("left", "right"))
        specs = [("door", -w / 2, w / 2, 0.0, h, hinge)]
    elif layout == "side_by_side":
        base.pieces.append(box_between((-d / 2, -t / 2, 0), (d / 2, t / 2, h), body))
        specs = [("door_right", -w / 2, 0.0, 0.0, h, "right"), ("door_left", 0.0, w / 2, 0.0, h, "left")]
    else:
        split = h * rng.uniform(0.62, 0.72)
        base.pieces.append(box_between((-d / 2, -w / 2, split - t / 2), (d / 2, w / 2, split + t / 2), body))
        hinge = pick(rng, ("left", "right"))
        specs = [("door_bottom", -w / 2, w / 2, 0.0, split, hinge), ("door_top", -w / 2, w / 2, split, h, hinge)]
    style = "bar" if size == "tabletop" else pick(rng, r["styles"])
    for name, y0, y1, z0, z1, hinge in specs:
        link, joint = hinged_door(name, "base", d / 2, y0, y1, z0, z1, hinge, body, handle_rgba, style,
                                  t=r["door"], upper=upper)
        links.append(link)
        joints.append(joint)
    return Asset("refrigerator", "refrigerator", links, joints)
