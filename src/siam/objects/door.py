"""Door: a door panel in a frame on a plinth, hinged on either side, with a lever or knob."""

import numpy as np

from siam.objects.asset import Asset, JointSpec, Link, box_between, make_handle
from siam.objects.furniture import BODY_COLOURS, HANDLE_COLOURS, pick
from siam.types import JointType

SIZES = {"tabletop": {"w": (0.24, 0.34), "h": (0.42, 0.56), "post": (0.03, 0.05), "depth": (0.06, 0.09), "td": 0.025,
                      "wall": 0.05, "handle": 0.07},
         "real": {"w": (0.7, 0.92), "h": (1.9, 2.1), "post": (0.05, 0.08), "depth": (0.1, 0.16), "td": 0.04,
                  "wall": 0.25, "handle": 0.12}}


def generate(rng: np.random.Generator, size: str = "tabletop") -> Asset:
    """At real size the frame stands in a stretch of wall (``wall`` metres each side and above)."""
    r = SIZES[size]
    w, h = rng.uniform(*r["w"]), rng.uniform(*r["h"])
    post, depth, td = rng.uniform(*r["post"]), rng.uniform(*r["depth"]), r["td"]
    frame, panel, handle_rgba = pick(rng, BODY_COLOURS), pick(rng, BODY_COLOURS), pick(rng, HANDLE_COLOURS)
    base = Link("base", [
        box_between((-0.12, -w / 2 - post - r["wall"], 0.0), (0.12, w / 2 + post + r["wall"], 0.02), frame),  # plinth
        box_between((-depth / 2, -w / 2 - post, 0.02), (depth / 2, -w / 2, h + post), frame),
        box_between((-depth / 2, w / 2, 0.02), (depth / 2, w / 2 + post, h + post), frame),
        box_between((-depth / 2, -w / 2, h), (depth / 2, w / 2, h + post), frame),
    ])
    if size == "real":  # the wall the frame is set in, flush with the frame's back
        wall = pick(rng, BODY_COLOURS[2:4])
        side = r["wall"]
        base.pieces += [
            box_between((-depth / 2, -w / 2 - post - side, 0.02), (-depth / 2 + 0.1, -w / 2 - post, h + post + side), wall),
            box_between((-depth / 2, w / 2 + post, 0.02), (-depth / 2 + 0.1, w / 2 + post + side, h + post + side), wall),
            box_between((-depth / 2, -w / 2 - post, h + post), (-depth / 2 + 0.1, w / 2 + post, h + post + side), wall),
        ]
    gap, z0, z1 = 0.003, 0.02 + 0.005, h - 0.003
    hinge = pick(rng, ("left", "right"))
    door = Link("door", [box_between((-td / 2, -w / 2 + gap, z0), (td / 2, w / 2 - gap, z1), panel)])
    handle_y = (-w / 2 + 0.04) if hinge == "left" else (w / 2 - 0.04)
    handle_z = z0 + (z1 - z0) * rng.uniform(0.42, 0.52)
    style = pick(rng, ("bar", "knob"))
    along = "y" if style == "bar" else "z"
    pieces, handle = make_handle(style, (td / 2, handle_y, handle_z), along, r["handle"], (1, 0, 0), handle_rgba)
    door.pieces += pieces
    door.handles.append(handle)
    # Hinge on the front edge, so the panel swings out of the frame towards +x.
    y_hinge, axis = (w / 2 - gap, (0.0, 0.0, 1.0)) if hinge == "left" else (-w / 2 + gap, (0.0, 0.0, -1.0))
    joint = JointSpec("door_joint", JointType.REVOLUTE, "base", "door", np.array([td / 2, y_hinge, (z0 + z1) / 2]),
                      np.array(axis), 0.0, float(rng.uniform(1.4, 1.9)))
    return Asset("door", "door", [base, door], [joint])
