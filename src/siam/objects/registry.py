"""The category registry: name -> generator, deterministic per seed.

Objects come at their real dimensions by default, as people have them: full-size furniture and
appliances, some against a wall, small objects on a counter or desk. ``size="tabletop"`` gives
the tabletop world of earlier versions (every object scaled to at most ``MAX_DIAGONAL_M``), for
comparison with earlier numbers.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from siam.errors import InvalidInputError, UnknownNameError
from siam.objects import box, dishwasher, door, kitchenpot, laptop, oven, refrigerator, safe, storage, table
from siam.objects.asset import Asset, box_between
from siam.objects.furniture import BODY_COLOURS, WALL_COLOURS, back_wall, pick, surround

# Tabletop objects: an xArm6 on the floor reaches their handles and its wrist camera sees them
# whole. Larger draws are scaled down uniformly to this bounding-box diagonal, as
# PartNet-Mobility normalises its objects.
MAX_DIAGONAL_M = 0.7
SIZES = ("real", "tabletop")

SEEN = ("safe", "box", "dishwasher", "laptop", "storage")
UNSEEN = ("door", "kitchenpot", "refrigerator", "table", "oven")
CATEGORIES: dict[str, Callable[..., Asset]] = {
    "safe": safe.generate, "box": box.generate, "dishwasher": dishwasher.generate, "laptop": laptop.generate,
    "storage": storage.generate, "door": door.generate, "kitchenpot": kitchenpot.generate,
    "refrigerator": refrigerator.generate, "table": table.generate, "oven": oven.generate,
}
ON_COUNTER = {"laptop": 0.8, "kitchenpot": 0.8, "box": 0.4, "safe": 0.3}
"""Real size: the chance that a small object stands on a counter or desk (else on the floor)."""
AGAINST_WALL = {"dishwasher": 0.5, "oven": 0.5, "refrigerator": 0.5}
"""Real size: the chance that an appliance stands against a wall (storage draws its own)."""


def generate(category: str, seed: int, size: str = "real", built_in_seed: int | None = None, **options) -> Asset:
    """Generate one object of ``category`` at ``size`` ("real" or "tabletop"); the same seed
    always gives the same object. With ``built_in_seed`` (real size), the object is built into a
    stretch of wall (``furniture.surround``, drawn from that seed) instead of standing where
    ``_in_a_room`` would put it; it is otherwise the object its seed gives."""
    key = category.lower()
    if key not in CATEGORIES:
        raise UnknownNameError(f"category: expected one of {', '.join(CATEGORIES)}; got {category!r}")
    if size not in SIZES:
        raise UnknownNameError(f"size: expected one of {', '.join(SIZES)}; got {size!r}")
    if built_in_seed is not None and size != "real":
        raise InvalidInputError(f"built_in_seed: only real-size objects are built into a wall, got size {size!r}")
    rng = np.random.default_rng(seed)
    asset = CATEGORIES[key](rng, size=size, **options)
    if size == "tabletop":
        lo, hi = asset.extent
        diagonal = float(np.linalg.norm(hi - lo))
        if diagonal > MAX_DIAGONAL_M:
            asset = asset.scaled(MAX_DIAGONAL_M / diagonal)
    elif built_in_seed is not None:
        surround(asset.links, np.random.default_rng(built_in_seed))
    else:
        asset = _in_a_room(asset, key, rng)
    asset.name = f"{key}_{seed}"
    return asset


def _in_a_room(asset: Asset, key: str, rng: np.random.Generator) -> Asset:
    """Put a real-size object where such objects stand: on a counter, or against a wall."""
    lo, hi = asset.extent
    if rng.uniform() < ON_COUNTER.get(key, 0.0):
        height = rng.uniform(0.72, 0.92)
        asset = asset.translated([0.0, 0.0, height])
        front = hi[0] + rng.uniform(0.05, 0.15)
        y0, y1 = lo[1] - rng.uniform(0.1, 0.3), hi[1] + rng.uniform(0.1, 0.3)
        asset.links[0].pieces.append(box_between((front - max(0.6, hi[0] - lo[0] + 0.2), y0, 0.0), (front, y1, height),
                                                 pick(rng, BODY_COLOURS)))
    elif rng.uniform() < AGAINST_WALL.get(key, 0.0):
        back_wall(asset.links[0], lo[0], lo[1] - 0.15, hi[1] + 0.15, hi[2] + 0.2, pick(rng, WALL_COLOURS))
    return asset
