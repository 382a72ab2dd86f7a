"""The picture of the proposals: candidates drawn on the pre frame's RGB with their directions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from siam.act.propose import Candidate
from siam.types import RGBDFrame

COLORS = ((230, 40, 40), (250, 150, 20), (240, 220, 30), (60, 200, 80), (40, 140, 240), (170, 80, 220))
ARROW_M = 0.12  # drawn length of a direction, metres in the scene


def _pixel(frame: RGBDFrame, p: np.ndarray) -> tuple[float, float] | None:
    T = np.linalg.inv(frame.T_world_cam)
    c = T[:3, :3] @ p + T[:3, 3]
    if c[2] <= 1e-3:
        return None
    K = frame.K
    return K.fx * c[0] / c[2] + K.cx, K.fy * c[1] / c[2] + K.cy


def draw_candidates(frame: RGBDFrame, candidates: list[Candidate], path: Path) -> Path:
    """Each candidate: a ring at its contact point, an arrow along its direction, its rank."""
    img = Image.fromarray(frame.rgb).convert("RGB")
    draw = ImageDraw.Draw(img)
    r = max(3, frame.K.width // 100)
    for rank, c in reversed(list(enumerate(candidates, 1))):  # the best drawn last, on top
        color = COLORS[(rank - 1) % len(COLORS)]
        a, b = _pixel(frame, c.point), _pixel(frame, c.point + ARROW_M * c.direction)
        if a is None:
            continue
        draw.ellipse([a[0] - r, a[1] - r, a[0] + r, a[1] + r], outline=color, width=2)
        if b is not None:
            draw.line([a, b], fill=color, width=2)
            d = np.subtract(b, a)
            n = float(np.hypot(*d))
            if n > 1:
                u, v = d / n, np.array([-d[1], d[0]]) / n
                for s in (1, -1):
                    tip = np.asarray(b) - 6 * u + s * 4 * v
                    draw.line([b, tuple(tip)], fill=color, width=2)
        draw.text((a[0] + r + 2, a[1] - r - 2), f"{rank} {c.primitive}", fill=color)
    path = Path(path)
    img.save(path)
    return path
