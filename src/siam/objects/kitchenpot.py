"""KitchenPot: a pot with side handles and a lid that lifts off along its axis (prismatic)."""

import numpy as np

from siam.objects.asset import Asset, JointSpec, Link, box_between, cylinder, knob_handle
from siam.objects.furniture import HANDLE_COLOURS, pick
from siam.types import JointType

POT_COLOURS = [(0.70, 0.70, 0.72, 1.0), (0.20, 0.20, 0.22, 1.0), (0.75, 0.25, 0.15, 1.0), (0.20, 0.35, 0.60, 1.0)]


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    """Pots are tabletop-sized at either ``size``."""
    r, h = rng.uniform(0.09, 0.15), rng.uniform(0.09, 0.16)
    wall = 0.006
    body, handle_rgba = pick(rng, POT_COLOURS), pick(rng, HANDLE_COLOURS)
    base = Link("base", [
        cylinder((0, 0, h / 2), r, h, "z", body),
        cylinder((0, 0, wall + h / 2), r - wall, h, "z", body, cut=True),
    ])
    for s in (-1, 1):  # side handles
        base.pieces.append(box_between((-0.02, s * r - (0.0 if s > 0 else 0.03), h * 0.7),
                                       (0.02, s * r + (0.03 if s > 0 else 0.0), h * 0.7 + 0.015), handle_rgba))
    lid_t = 0.008
    lid = Link("lid", [cylinder((0, 0, h + lid_t / 2), r + 0.004, lid_t, "z", body)])
    pieces, handle = knob_handle((0, 0, h + lid_t), (0, 0, 1), handle_rgba, radius=0.018, length=0.025)
    lid.pieces += pieces
    lid.handles.append(handle)
    joint = JointSpec("lid_joint", JointType.PRISMATIC, "base", "lid", np.array([0.0, 0.0, h]),
                      np.array([0.0, 0.0, 1.0]), 0.0, float(rng.uniform(0.12, 0.2)), damping=5.0)
    return Asset("kitchenpot", "kitchenpot", [base, lid], [joint])
