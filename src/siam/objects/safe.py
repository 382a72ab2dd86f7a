"""Safe: a thick-walled box with one revolute front door (left or right hinge) and a dial."""

import numpy as np

from siam.objects.asset import Asset, Link, cylinder
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, carcass, hinged_door, pick

SIZES = {"tabletop": {"w": (0.28, 0.42), "d": (0.26, 0.36), "h": (0.26, 0.42), "t": (0.025, 0.04)},
         "real": {"w": (0.35, 0.5), "d": (0.33, 0.45), "h": (0.3, 0.55), "t": (0.03, 0.05)}}


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    r = SIZES[size]
    w, d, h = rng.uniform(*r["w"]), rng.uniform(*r["d"]), rng.uniform(*r["h"])
    t = rng.uniform(*r["t"])
    body, handle = pick(rng, BODY_COLOURS[2:5]), pick(rng, HANDLE_COLOURS)
    base = Link("base")
    carcass(base, w, d, h, t, body)
    hinge = pick(rng, ("left", "right"))
    door, joint = hinged_door("door", "base", d / 2, -w / 2, w / 2, 0.0, h, hinge, body, handle,
                              pick(rng, ("bar", "knob")), t=0.03, upper=rng.uniform(1.5, 1.9))
    # A combination dial, centred on the door.
    door.pieces.append(cylinder((d / 2 + 0.03 + 0.006, 0.0, h * 0.62), 0.022, 0.012, "x", handle))
    return Asset("safe", "safe", [base, door], [joint])
