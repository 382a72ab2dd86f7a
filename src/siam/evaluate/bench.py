"""Benchmark runner: simulate N objects per category with fixed test seeds and summarise."""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from siam.errors import SiamError, UnknownNameError
from siam.objects import CATEGORIES, SEEN, UNSEEN

TEST_SEED_BASE = 1_000_000  # test seeds: disjoint from training seeds, which start at 0
SUCCESS_FRACTION = 0.05  # an interaction succeeds when the part moved >= 5% of its range


@dataclass(frozen=True)
class BenchConfig:
    """Benchmark the simulated interaction (wall time, success with the oracle grasp)."""

    out: Path = Path("bench/main")
    """Benchmark folder: captures/, summary.json, table.md."""
    split: str = "all"
    """seen, unseen or all categories."""
    per_category: int = 10
    """Objects per category."""
    depth_noise: bool = True
    keep_captures: bool = True
    """Keep every capture folder (else only the summary)."""


def split_categories(split: str) -> tuple[str, ...]:
    splits = {"seen": SEEN, "unseen": UNSEEN, "all": tuple(CATEGORIES)}
    if split not in splits:
        raise UnknownNameError(f"split: expected one of {', '.join(splits)}; got {split!r}")
    return splits[split]


def test_seeds(n: int) -> list[int]:
    return [TEST_SEED_BASE + i for i in range(n)]


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "median": None, "min": None, "max": None}
    a = np.asarray(values, float)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "min": float(a.min()), "max": float(a.max())}


def run_bench(cfg: BenchConfig) -> dict:
    """Simulate every object, then write ``summary.json`` and ``table.md`` into ``cfg.out``."""
    import shutil

    from siam.pipeline import SimulateConfig, simulate, write_config

    cats = split_categories(cfg.split)
    out = Path(cfg.out)
    (out / "captures").mkdir(parents=True, exist_ok=True)
    rows = []
    jobs = [(c, s) for c in cats for s in test_seeds(cfg.per_category)]
    for cat, seed in tqdm(jobs, desc="simulate", unit="object"):
        dst = out / "captures" / f"{cat}_{seed}"
        t0 = time.perf_counter()
        try:
            r = simulate(SimulateConfig(out=dst, category=cat, seed=seed, depth_noise=cfg.depth_noise, overwrite=True))
            row = {"category": cat, "seed": seed, "wall_s": r.wall_s, "moved": r.moved, "fraction": r.moved_fraction,
                   "reason": r.reason, "error": None}
        except SiamError as exc:
            row = {"category": cat, "seed": seed, "wall_s": time.perf_counter() - t0, "moved": False, "fraction": None,
                   "reason": "", "error": f"{type(exc).__name__}: {exc}"}
        row["success"] = bool(row["fraction"] is not None and row["fraction"] >= SUCCESS_FRACTION)
        rows.append(row)
        if not cfg.keep_captures:
            shutil.rmtree(dst, ignore_errors=True)
    per_cat = {}
    for cat in cats:
        r = [x for x in rows if x["category"] == cat]
        per_cat[cat] = {
            "n": len(r),
            "success_rate": float(np.mean([x["success"] for x in r])) if r else None,
            "errors": sum(x["error"] is not None for x in r),
            "wall_s": _stats([x["wall_s"] for x in r]),
            "moved_fraction": _stats([x["fraction"] for x in r if x["fraction"] is not None]),
        }
    summary = {
        "stage": "simulate",
        "n_objects": len(rows),
        "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores, {platform.python_version()}",
        "date": time.strftime("%Y-%m-%d"),
        "overall": {
            "success_rate": float(np.mean([x["success"] for x in rows])) if rows else None,
            "errors": sum(x["error"] is not None for x in rows),
            "wall_s": _stats([x["wall_s"] for x in rows]),
            "moved_fraction": _stats([x["fraction"] for x in rows if x["fraction"] is not None]),
        },
        "per_category": per_cat,
        "objects": rows,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "table.md").write_text(format_table(summary))
    write_config(out, cfg, None)
    return summary


def format_table(summary: dict) -> str:
    lines = ["| category | n | success (moved >= 5% of range) | moved fraction, mean | wall s, median | wall s, max | errors |",
             "|---|---|---|---|---|---|---|"]

    def fmt(v, spec):
        return "-" if v is None else format(v, spec)

    for cat, s in [*summary["per_category"].items(), ("**all**", {**summary["overall"], "n": summary["n_objects"]})]:
        lines.append(f"| {cat} | {s['n']} | {fmt(s['success_rate'], '.0%')} | {fmt(s['moved_fraction']['mean'], '.2f')} | "
                     f"{fmt(s['wall_s']['median'], '.1f')} | {fmt(s['wall_s']['max'], '.1f')} | {s['errors']} |")
    failures = [x for x in summary["objects"] if not x["success"]]
    if failures:
        lines += ["", "Failures:", ""]
        lines += [f"- {x['category']} seed {x['seed']}: {x['error'] or x['reason']}" for x in failures]
    return "\n".join(lines) + "\n"
