"""Laptop: a base slab with keyboard and a screen lid hinged along the back edge, half open."""

import numpy as np

from siam.objects.asset import Asset, Link, box_between
from siam.objects.furniture import BODY_COLOURS, GLASS, pick, top_lid


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    """Laptops are tabletop-sized at either ``size``."""
    w, d = rng.uniform(0.28, 0.38), rng.uniform(0.2, 0.26)
    hb, hl = rng.uniform(0.012, 0.02), rng.uniform(0.006, 0.01)
    body = pick(rng, [BODY_COLOURS[2], BODY_COLOURS[3], BODY_COLOURS[4], (0.15, 0.15, 0.16, 1.0)])
    base = Link("base", [box_between((-d / 2, -w / 2, 0.0), (d / 2, w / 2, hb), body)])
    # Keyboard area, slightly proud of the deck.
    base.pieces.append(box_between((-d / 2 + 0.02, -w / 2 + 0.02, hb), (0.02, w / 2 - 0.02, hb + 0.002), GLASS))
    lid, joint = top_lid("lid", "base", d, w, hb + 0.002, hl, body, body, upper=rng.uniform(2.2, 2.6), overhang=0.0)
    # Screen on the inner face of the lid.
    lid.pieces.append(box_between((-d / 2 + 0.015, -w / 2 + 0.015, hb + 0.002 - 0.0015),
                                  (d / 2 - 0.015, w / 2 - 0.015, hb + 0.002), GLASS))
    opening = float(rng.uniform(0.35, 0.9))
    return Asset("laptop", "laptop", [base, lid], [joint], initial_state={joint.name: opening})
