"""Door: a door panel in a frame on a plinth, hinged on either side, with a lever or knob."""

import numpy as np

from siam.objects.asset import Asset, JointSpec, Link, box_between, make_handle
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, pick
from siam.types import JointType


def generate(rng: np.random.Generator) -> Asset:
    w, h = rng.uniform(0.24, 0.34), rng.uniform(0.42, 0.56)
    post, depth, td = rng.uniform(0.03, 0.05), rng.uniform(0.06, 0.09), 0.025
    frame, panel, handle_rgba = pick(rng, BODY_COLOURS), pick(rng, BODY_COLOURS), pick(rng, HANDLE_COLOURS)
    base = Link("base", [
        box_between((-0.12, -w / 2 - post - 0.05, 0.0), (0.12, w / 2 + post + 0.05, 0.02), frame),  # plinth
        box_between((-depth / 2, -w / 2 - post, 0.02), (depth / 2, -w / 2, h + post), frame),
        box_between((-depth / 2, w / 2, 0.02), (depth / 2, w / 2 + post, h + post), frame),
        box_between((-depth / 2, -w / 2, h), (depth / 2, w / 2, h + post), frame),
    ])
    gap, z0, z1 = 0.003, 0.02 + 0.005, h - 0.003
    hinge = pick(rng, ("left", "right"))
    door = Link("door", [box_between((-td / 2, -w / 2 + gap, z0), (td / 2, w / 2 - gap, z1), panel)])
    handle_y = (-w / 2 + 0.04) if hinge == "left" else (w / 2 - 0.04)
    handle_z = z0 + (z1 - z0) * rng.uniform(0.42, 0.52)
    style = pick(rng, ("bar", "knob"))
    along = "y" if style == "bar" else "z"
    pieces, handle = make_handle(style, (td / 2, handle_y, handle_z), along, 0.07, (1, 0, 0), handle_rgba)
    door.pieces += pieces
    door.handles.append(handle)
    # Hinge on the front edge, so the panel swings out of the frame towards +x.
    y_hinge, axis = (w / 2 - gap, (0.0, 0.0, 1.0)) if hinge == "left" else (-w / 2 + gap, (0.0, 0.0, -1.0))
    joint = JointSpec("door_joint", JointType.REVOLUTE, "base", "door", np.array([td / 2, y_hinge, (z0 + z1) / 2]),
                      np.array(axis), 0.0, float(rng.uniform(1.4, 1.9)))
    return Asset("door", "door", [base, door], [joint])
