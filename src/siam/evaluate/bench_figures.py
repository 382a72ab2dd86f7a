"""Plots of a benchmark run, drawn from its ``summary.json`` alone (PNG, next to ``table.md``).

* ``axis_errors.png``: cumulative distributions of the axis angle and the revolute axis distance
  errors of the full pipeline, one curve per split (seen, unseen, external).
* ``ap50_per_category.png``: AP50 of the moved part and of all movable parts, per category.
* ``stage_times.png``: mean seconds per stage (simulation, then each modelling stage), per split.
* ``attempts.png``: how many interaction attempts the objects took, successes and failures.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from siam.objects import SEEN, UNSEEN  # noqa: E402

STAGES = ("read", "cloud", "flow", "segmentation", "kinematics", "reconstruction", "export")


def split_of(category: str) -> str:
    """The split a benchmark column belongs to (an external convention is its own split)."""
    return "seen" if category in SEEN else "unseen" if category in UNSEEN else "external"


def write_bench_figures(summary: dict, folder: Path) -> dict[str, Path]:
    """Draw every plot of ``summary`` into ``folder``; returns name -> path (a plot with no data is skipped)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name, draw in (("axis_errors", _axis_errors), ("ap50_per_category", _ap50), ("stage_times", _stage_times),
                       ("attempts", _attempts)):
        fig = draw(summary)
        if fig is None:
            continue
        paths[name] = folder / f"{name}.png"
        fig.savefig(paths[name], dpi=110, bbox_inches="tight")
        plt.close(fig)
    return paths


def _joints_by_split(summary: dict) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for row in summary["objects"]:
        joints = (row.get("model") or {}).get("siam", {}).get("joints", [])
        out.setdefault(split_of(row["category"]), []).extend(joints)
    return out


def _cdf(ax, values: list[float], label: str) -> None:
    v = np.sort(np.asarray(values, float))
    ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=f"{label} (n={len(v)})")


def _axis_errors(summary: dict):
    by_split = _joints_by_split(summary)
    if not any(j.get("axis_angle_error_deg") is not None for js in by_split.values() for j in js):
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for split, joints in sorted(by_split.items()):
        angles = [j["axis_angle_error_deg"] for j in joints if j.get("axis_angle_error_deg") is not None]
        dists = [1000 * j["axis_distance_error_m"] for j in joints if j.get("axis_distance_error_m") is not None]
        if angles:
            _cdf(a, angles, split)
        if dists:
            _cdf(b, dists, split)
    for ax, title in ((a, "axis angle error (deg)"), (b, "revolute axis distance error (mm)")):
        ax.set_xscale("symlog", linthresh=1.0)
        ax.set_xlabel(title)
        ax.set_ylabel("share of moved parts")
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle("Kinematic induction, cumulative distribution (full pipeline)")
    return fig


def _ap50(summary: dict):
    cats = [c for c, s in summary["per_category"].items() if (s.get("model") or {}).get("siam")]
    if not cats:
        return None
    x = np.arange(len(cats))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(cats) + 2), 3.8))
    for k, (key, label) in enumerate((("ap50_moved", "moved part"), ("ap50_all", "all movable parts"))):
        vals = [summary["per_category"][c]["model"]["siam"][key] for c in cats]
        ax.bar(x + (k - 0.5) * 0.38, [100 * (v or 0.0) for v in vals], 0.38, label=label)
    ax.set_xticks(x, cats, rotation=30, ha="right")
    ax.set_ylabel("AP50")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    ax.set_title("Part segmentation per category (full pipeline)")
    return fig


def _stage_means(rows: list[dict]) -> list[float]:
    sims = [r["wall_s"] for r in rows if r.get("wall_s") is not None]
    timings = [(r.get("model") or {}).get("siam", {}).get("timing_s") or {} for r in rows]
    means = [float(np.mean(sims)) if sims else 0.0]
    for stage in STAGES:
        vals = [t[stage] for t in timings if stage in t]
        means.append(float(np.mean(vals)) if vals else 0.0)
    return means


def _stage_times(summary: dict):
    by_split: dict[str, list[dict]] = {}
    for row in summary["objects"]:
        by_split.setdefault(split_of(row["category"]), []).append(row)
    if not by_split:
        return None
    names = ("simulate",) + STAGES
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(names) + 1.5))
    height = 0.8 / len(by_split)
    for k, (split, rows) in enumerate(sorted(by_split.items())):
        ax.barh(y + k * height, _stage_means(rows), height, label=f"{split} (n={len(rows)})")
    ax.set_yticks(y + 0.4 - height / 2, names)
    ax.invert_yaxis()
    ax.set_xlabel("seconds per object, mean")
    ax.legend(fontsize=8)
    ax.set_title("Time per stage")
    return fig


def _attempts(summary: dict):
    rows = [r for r in summary["objects"] if r.get("attempts")]
    if not rows:
        return None
    top = max(r["attempts"] for r in rows)
    bins = np.arange(1, top + 2) - 0.5
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ok = [r["attempts"] for r in rows if r["success"]]
    bad = [r["attempts"] for r in rows if not r["success"]]
    ax.hist([ok, bad], bins=bins, stacked=True, label=["part moved", "did not move"], color=["tab:green", "tab:red"])
    ax.set_xticks(range(1, top + 1))
    ax.set_xlabel("interaction attempts")
    ax.set_ylabel("objects")
    ax.legend(fontsize=8)
    ax.set_title(f"Attempts per object (grasp: {summary.get('grasp')})")
    return fig
