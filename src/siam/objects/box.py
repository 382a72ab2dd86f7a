"""Box: an open-topped container with a lid hinged along its back edge."""

import numpy as np

from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, carcass, pick, top_lid

SIZES = {"tabletop": {"w": (0.25, 0.45), "d": (0.2, 0.35), "h": (0.12, 0.25), "t": (0.008, 0.015)},
         "real": {"w": (0.35, 0.8), "d": (0.28, 0.5), "h": (0.2, 0.45), "t": (0.01, 0.02)}}


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    r = SIZES[size]
    w, d, h = rng.uniform(*r["w"]), rng.uniform(*r["d"]), rng.uniform(*r["h"])
    t = rng.uniform(*r["t"])
    body, handle = pick(rng, BODY_COLOURS), pick(rng, HANDLE_COLOURS)
    base = Link("base")
    carcass(base, w, d, h, t, body, top=False)
    # Close the front too: a box has four walls.
    base.pieces.append(box_between((d / 2 - t, -w / 2, 0.0), (d / 2, w / 2, h), body))
    lid, joint = top_lid("lid", "base", d, w, h, t, body, handle, upper=rng.uniform(1.6, 2.2))
    return Asset("box", "box", [base, lid], [joint])
