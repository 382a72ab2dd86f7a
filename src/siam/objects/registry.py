"""The category registry: name -> generator, deterministic per seed."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from siam.errors import UnknownNameError
from siam.objects import box, dishwasher, door, kitchenpot, laptop, oven, refrigerator, safe, storage, table
from siam.objects.asset import Asset

# Objects are generated at tabletop scale: an xArm6 on the floor reaches their handles and its
# wrist camera sees them whole. Larger draws are scaled down uniformly to this bounding-box
# diagonal, as PartNet-Mobility normalises its objects.
MAX_DIAGONAL_M = 0.7

SEEN = ("safe", "box", "dishwasher", "laptop", "storage")
UNSEEN = ("door", "kitchenpot", "refrigerator", "table", "oven")
CATEGORIES: dict[str, Callable[..., Asset]] = {
    "safe": safe.generate, "box": box.generate, "dishwasher": dishwasher.generate, "laptop": laptop.generate,
    "storage": storage.generate, "door": door.generate, "kitchenpot": kitchenpot.generate,
    "refrigerator": refrigerator.generate, "table": table.generate, "oven": oven.generate,
}


def generate(category: str, seed: int, **options) -> Asset:
    """Generate one object of ``category``; the same seed always gives the same object."""
    key = category.lower()
    if key not in CATEGORIES:
        raise UnknownNameError(f"category: expected one of {', '.join(CATEGORIES)}; got {category!r}")
    asset = CATEGORIES[key](np.random.default_rng(seed), **options)
    lo, hi = asset.extent
    diagonal = float(np.linalg.norm(hi - lo))
    if diagonal > MAX_DIAGONAL_M:
        asset = asset.scaled(MAX_DIAGONAL_M / diagonal)
    asset.name = f"{key}_{seed}"
    return asset
