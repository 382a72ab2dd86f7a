"""Benchmark runner: simulate and model N objects per category with fixed test seeds, summarise.

Three modelling variants per object: the full pipeline, ground-truth flow into segmentation and
kinematics, and ground-truth segmentation into kinematics (stage isolation). Segmentation AP is
pooled over the objects of a category (and of a split), as the paper's per-category AP is.
"""

from __future__ import annotations

import hashlib
import json
import platform
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np

from siam.act import DEFAULT_PRIOR_WEIGHTS
from siam.capture import read_ground_truth
from siam.config_check import check_config
from siam.errors import InvalidInputError, SiamError, UnknownNameError
from siam.evaluate import metrics as M
from siam.evaluate.bench_figures import write_bench_figures
from siam.evaluate.report import ObjectEval
from siam.evaluate.scores import VerifyScore, finite_or_none
from siam.export.verify import VerifyConfig, verify
from siam.objects import CATEGORIES, SEEN, UNSEEN
from siam.objects.external_set import CONVENTIONS, write_external_set
from siam.outputs import (
    add_to_marker,
    config_doc,
    git_commit,
    prepare_run_folder,
    write_config,
    write_json,
    write_marker,
)
from siam.pipeline import (
    InteractionConfig,
    ModelConfig,
    ProposeConfig,
    SimulateConfig,
    StageConfigs,
    model,
    sensor_problems,
    simulate,
    stage_configs,
)
from siam.tasks import RunSummary, Task, default_workers, run_tasks

TEST_SEED_BASE = 1_000_000  # test seeds: disjoint from training seeds, which start at 0
SUCCESS_FRACTION = 0.05  # an interaction succeeds when the part moved >= 5% of its range


@dataclass(frozen=True, kw_only=True)
class BenchConfig(StageConfigs):
    """Benchmark simulation and modelling: ``siam bench --split all --per-category 10``; the
    stage settings (``--cloud.*``, ``--kinematics.*``, ...) apply to every model it makes."""

    POSITIVE: ClassVar[frozenset[str]] = frozenset({"external_seeds", "per_category"})

    out: Path = Path("bench/main")
    """Benchmark folder: captures/, summary.json, table.md."""
    split: str = "all"
    """seen, unseen or all procedural categories, some of them comma-separated (``box,laptop``), or
    external: files in other people's conventions (siam.objects.external_set), each object
    modelled with --external-seeds seeds."""
    external_seeds: int = 1
    """Seeds (placements) per object of the external split."""
    per_category: int = 10
    """Objects per category."""
    depth_noise: bool = True
    """Depth through a sensor model in the simulated captures (off gives exact depth)."""
    noise: Literal["structured", "realistic"] = "structured"
    """The depth sensor model (``siam simulate --noise``): structured, or the D435-like realistic one."""
    pose_error: bool = False
    """Camera poses with a hand-eye calibration and repeatability error (``siam simulate --pose-error``)."""
    align_post: bool = True
    """Model with the post frame laid onto the pre frame (``siam model --align-post``)."""
    keep_captures: bool = True
    """Keep every capture and model folder (else only the summary)."""
    model: bool = True
    """Model every capture (off: the simulation benchmark alone)."""
    isolation: bool = True
    """Also run the stage-isolation variants (ground-truth flow, ground-truth segmentation)."""
    trajectoryless: bool = True
    """Also model every capture as if the robot had logged no end-effector trajectory
    (``siam model --without-trajectory``): what a robot without one can expect."""
    ablation: bool = False
    """Also run the energy ablation (paper Table 3): the full pipeline with one term switched off."""
    verify: bool = True
    """Check every exported URDF with ``siam verify`` (MuJoCo and PyBullet)."""
    size: Literal["real", "tabletop"] = "real"
    """Procedural objects at real dimensions, or at the tabletop size of earlier versions."""
    robot: Literal["mobile", "fixed"] = "mobile"
    """The xArm6 on a mobile base, or fixed on the floor (with tabletop objects: the earlier world)."""
    survey: bool = False
    """The mobile robot looks from every side before its first grasp (``siam simulate
    --interaction.survey``)."""
    other_views_m: float = 0.0
    """The learned proposer averages what the prior made of the robot's earlier frames into each
    new one, within this distance (m; ``siam simulate --propose.other-views-m``; 0: each frame alone)."""
    grasp: str = "learned"
    """Who decides where to grasp: learned (the interaction prior), heuristic, random or oracle;
    several, comma-separated (``learned,heuristic,random,oracle``), run one after another into
    ``out/<source>/`` and are compared in ``out/table.md`` (the paper's Table 2)."""
    reuse_runs: bool = False
    """With several grasp sources: take a source's finished run already in ``out/<source>/`` (same
    settings, same prior weights) instead of running it again; the others run. A run made with
    other settings is refused, naming them."""
    reuse_captures: bool = False
    """Model the captures already in out/captures (an earlier run with the same seeds) instead of
    simulating them again; their simulation times are then not re-measured."""
    workers: int = field(default_factory=default_workers)
    """Worker processes of the local dask cluster (on 127.0.0.1), one object each at a time; 0 runs
    every object in this process, without dask. Results do not depend on it."""
    scheduler: str | None = None
    """Address of an existing dask scheduler (``tcp://host:8786``) to run the objects on instead of a
    local cluster; its workers must see this run folder."""
    fresh: bool = False
    """Recompute every object, replacing the results in ``out/objects`` (default: a re-run keeps the
    objects already done with the same settings and computes only the missing and failed ones)."""

    def __post_init__(self) -> None:
        check_config(self, sensor_problems(self.depth_noise, self.noise))


def split_categories(split: str) -> tuple[str, ...]:
    """The columns of ``--split``: a split's categories, or the procedural categories listed."""
    splits = {"seen": SEEN, "unseen": UNSEEN, "all": tuple(CATEGORIES), "external": CONVENTIONS}
    if split in splits:
        return splits[split]
    names = [n.strip() for n in split.split(",") if n.strip()]
    if not names or any(n not in CATEGORIES for n in names) or len(set(names)) != len(names):
        raise UnknownNameError(f"split: expected one of {', '.join(splits)}, or distinct categories from "
                               f"{', '.join(CATEGORIES)}, comma-separated; got {split!r}")
    return tuple(names)


@dataclass(frozen=True)
class _Job:
    """One object to simulate: its column, seed, folder name and ``SimulateConfig`` fields."""

    category: str
    seed: int
    name: str
    source: dict


def _jobs(cfg: BenchConfig, out: Path) -> list[_Job]:
    if cfg.split != "external":
        return [_Job(c, s, f"{c}_{s}", {"category": c}) for c in split_categories(cfg.split)
                for s in test_seeds(cfg.per_category)]
    folder = out / "external_objects"
    folder.mkdir(exist_ok=True)
    jobs = []
    for obj in write_external_set(folder):
        for s in test_seeds(cfg.external_seeds):
            source = {obj.kind: folder / obj.path, "scale": obj.scale, "yaw_deg": obj.yaw_deg}
            jobs.append(_Job(obj.convention, s, f"{obj.name}_{s}", source))
    return jobs


def test_seeds(n: int) -> list[int]:
    return [TEST_SEED_BASE + i for i in range(n)]


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "median": None, "min": None, "max": None}
    a = np.asarray(values, float)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "min": float(a.min()), "max": float(a.max())}


GRASP_SOURCES = ("learned", "heuristic", "random", "oracle")


def grasp_sources(text: str) -> list[str]:
    """The grasp sources of ``--grasp`` (comma-separated), checked."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in GRASP_SOURCES]
    if not names or bad or len(set(names)) != len(names):
        raise UnknownNameError(f"grasp: expected distinct names from {', '.join(GRASP_SOURCES)}, comma-separated; "
                               f"got {text!r}")
    return names


def run_bench(cfg: BenchConfig) -> dict:
    """Simulate every object, then write ``summary.json`` and ``table.md`` into ``cfg.out``; with
    several grasp sources, one such run per source in ``out/<source>/`` and the comparison
    (``grasp_sources.json``, ``table.md``) in ``out``."""
    sources = grasp_sources(cfg.grasp)
    split_categories(cfg.split)
    if len(sources) == 1:
        return _run_one(cfg)
    out = prepare_run_folder(Path(cfg.out), kind="bench")
    summaries, reused = {}, []
    for s in sources:
        sub = replace(cfg, grasp=s, out=out / s)
        if cfg.reuse_runs and (sub.out / "summary.json").is_file():
            summaries[s] = _finished_run(sub)
            reused.append(s)
        else:
            summaries[s] = _run_one(sub)
    combined = {"date": time.strftime("%Y-%m-%d"), "split": cfg.split, "reused_runs": reused,
                "git_commits": {s: json.loads((out / s / "config.json").read_text()).get("git_commit") for s in sources},
                "overall": {"errors": sum(v["overall"]["errors"] for v in summaries.values())},
                "grasp_sources": {s: _grasp_row(v) for s, v in summaries.items()}}
    write_json(out / "grasp_sources.json", combined)
    (out / "table.md").write_text("\n".join(format_grasp_table(combined)) + "\n")
    write_config(out, cfg, None)
    write_marker(out, "bench")
    return combined


# Settings that change where and how a run goes, not its per-object results.
IGNORED_FOR_REUSE = ("out", "reuse_runs", "reuse_captures", "keep_captures", "workers", "scheduler", "fresh")
# ... and those that only choose which objects run: a larger run keeps the objects done.
WHICH_OBJECTS = ("split", "per_category", "external_seeds")


def _weights_digest(source: str) -> str | None:
    """sha256 of the interaction-prior weights a learned run uses (None for the other sources)."""
    return hashlib.sha256(DEFAULT_PRIOR_WEIGHTS.read_bytes()).hexdigest() if source == "learned" else None


def _finished_run(cfg: BenchConfig) -> dict:
    """The summary of a finished sub-run in ``cfg.out``, once its settings are known to be these."""
    done = json.loads((Path(cfg.out) / "config.json").read_text())["config"]
    want = config_doc(cfg)
    differ = [f"{k} (run {done.get(k)!r}, asked {want[k]!r})" for k in want
              if k not in IGNORED_FOR_REUSE and done.get(k) != want[k]]
    summary = json.loads((Path(cfg.out) / "summary.json").read_text())
    if summary.get("prior_weights_sha256") != _weights_digest(cfg.grasp):
        differ.append("the interaction-prior weights")
    if differ:
        raise InvalidInputError(f"--reuse-runs: {cfg.out} was made with other settings: {'; '.join(differ)}; "
                                "run it again (without --reuse-runs, or move it away)")
    return summary


def _grasp_row(summary: dict) -> dict:
    """One grasp source's interaction and downstream numbers, per split group."""
    groups = {}
    for g, by_variant in summary["overall"]["model"].items():
        cats = [c for c in summary["per_category"] if g == "all" or (c in SEEN) == (g == "seen")]
        rows = [x for x in summary["objects"] if x["category"] in cats]
        groups[g] = {**_simulation_stats(rows), "n": len(rows), "model": by_variant.get("siam")}
    if not groups:  # simulation only
        groups["all"] = {**summary["overall"], "n": summary["n_objects"], "model": None}
    return groups


def format_grasp_table(combined: dict) -> list[str]:
    """The paper's Table 2 layout: a row per grasp source and split group."""
    lines = ["| grasp source | split | n | first attempt | within the attempts | attempts, mean | model produced | "
             "AP50 moved | AP50 all | axis angle, mean | revolute axis distance, mean | joint state (deg / m) | "
             "Chamfer whole, mean (mm) |", "|---" * 13 + "|"]
    for source, groups in combined["grasp_sources"].items():
        for g, s in groups.items():
            m = s.get("model") or {}

            def stat(key, spec, scale=1.0):
                v = (m.get(key) or {}).get("mean") if isinstance(m.get(key), dict) else m.get(key)
                return _fmt(None if v is None else v * scale, spec)
            lines.append(f"| {source} | {g} | {s['n']} | {_fmt(s.get('first_attempt_rate'), '.0%')} | "
                         f"{_fmt(s.get('success_rate'), '.0%')} | {_fmt(s.get('attempts', {}).get('mean'), '.2f')} | "
                         f"{_fmt(s.get('model_rate'), '.0%')} | {stat('ap50_moved', '.1f', 100)} | "
                         f"{stat('ap50_all', '.1f', 100)} | {stat('axis_angle_error_deg', '.2f')}° | "
                         f"{stat('axis_distance_error_m', '.1f', 1000)} mm | {stat('state_error_deg', '.2f')}° / "
                         f"{stat('state_error_m', '.4f')} m | {stat('chamfer_whole_mm', '.1f')} |")
    return lines


def _run_one(cfg: BenchConfig) -> dict:
    """One grasp source's benchmark run into ``cfg.out``: one task per object (resumable, see
    :mod:`siam.tasks`), then the summary, table and plots from the per-object results alone."""
    cats = split_categories(cfg.split)
    out = prepare_run_folder(Path(cfg.out), kind="bench")
    (out / "captures").mkdir(exist_ok=True)
    jobs = _jobs(cfg, out)
    run = run_tasks([Task(job.name, bench_object, (cfg, job, out)) for job in jobs], out / "objects", run_key(cfg),
                    workers=cfg.workers, scheduler=cfg.scheduler, desc="simulate + model", fresh=cfg.fresh,
                    log=_run_log(out))
    summary = summary_from_records(cfg, cats, jobs, run.records)
    summary["run"] = _run_account(cfg, run)
    write_json(out / "summary.json", summary)
    (out / "table.md").write_text(format_table(summary))
    write_bench_figures(summary, out / "plots")
    write_config(out, cfg, None)
    write_marker(out, "bench")
    return summary


def run_key(cfg: BenchConfig) -> dict:
    """The settings that decide an object's result: the configuration without where and how it
    runs, and the digests of the weights it uses."""
    doc = {k: v for k, v in config_doc(cfg).items() if k not in IGNORED_FOR_REUSE + WHICH_OBJECTS}
    weights = cfg.segment.weights_file
    doc["segmenter_weights_sha256"] = hashlib.sha256(weights.read_bytes()).hexdigest() if weights.is_file() else None
    doc["prior_weights_sha256"] = _weights_digest(cfg.grasp)
    return doc


def _run_log(out: Path):
    """A log function: the line to the terminal and appended to ``out/run.log``."""
    def log(line: str) -> None:
        print(line, flush=True)
        with open(out / "run.log", "a") as f:
            f.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {line}\n")
        add_to_marker(out, "bench", ["run.log"])
    return log


def _run_account(cfg: BenchConfig, run: RunSummary) -> dict:
    return {"workers": cfg.workers, "scheduler": cfg.scheduler, "kept_from_earlier_runs": run.reused,
            "computed": run.computed, "failed_tasks": run.failed, "wall_s": run.wall_s,
            "dask_startup_s": run.startup_s, "addresses": run.addresses}


def bench_object(cfg: BenchConfig, job: _Job, out: Path) -> dict:
    """Simulate and model one object: its row and every variant's evaluation (None where the model
    failed). The one function that runs an object, in this process and on a dask worker."""
    dst = out / "captures" / job.name
    row = _simulation_row(cfg, dst, job)
    row["git_commit"] = git_commit()
    evals = {}
    if cfg.model and row["error"] is None:
        row["model"], evals = _model_variants(cfg, dst, out, job.name)
    if not cfg.keep_captures:
        shutil.rmtree(dst, ignore_errors=True)
        for variant in evals:
            shutil.rmtree(out / "models" / variant / job.name, ignore_errors=True)
    return {"row": row, "evals": {v: None if e is None else e.to_json() for v, e in evals.items()}}


def summary_from_records(cfg: BenchConfig, cats: tuple[str, ...], jobs: list[_Job], records: dict[str, dict]) -> dict:
    """``summary.json`` from the per-object records (a failed task is a failed object)."""
    rows, evals = [], {v: [] for v in VARIANTS}
    for job in jobs:
        rec = records[job.name]
        if rec["status"] != "done":
            rows.append({"category": job.category, "seed": job.seed, "name": job.name, "wall_s": None, "moved": False,
                         "fraction": None, "reason": "", "error": f"task failed: {rec['error']}", "success": False,
                         "first_attempt_success": False, "task_failed": True})
            continue
        rows.append(rec["result"]["row"])
        for variant, doc in rec["result"]["evals"].items():
            evals[variant].append((job.category, None if doc is None else ObjectEval.from_json(doc)))
    summary = _summary(cfg, cats, rows, evals)
    summary["git_commits"] = sorted({r["git_commit"] for r in rows if r.get("git_commit")})
    return summary


def simulate_config(cfg: BenchConfig, dst: Path, job: _Job) -> SimulateConfig:
    """How the benchmark simulates one object into ``dst``."""
    return SimulateConfig(out=dst, seed=job.seed, depth_noise=cfg.depth_noise, noise=cfg.noise,
                          pose_error=cfg.pose_error, overwrite=True, size=cfg.size, robot=cfg.robot, grasp=cfg.grasp,
                          interaction=InteractionConfig(survey=cfg.survey),
                          propose=ProposeConfig(other_views_m=cfg.other_views_m), **job.source)


def _simulation_row(cfg: BenchConfig, dst: Path, job: _Job) -> dict:
    """Simulate one object (or reuse its capture): whether and how far the part moved."""
    t0 = time.perf_counter()
    cat, seed = job.category, job.seed
    try:
        if cfg.reuse_captures and (dst / "capture.json").is_file():
            row = _reused_row(dst, cat, seed)
        else:
            r = simulate(simulate_config(cfg, dst, job))
            row = {"category": cat, "seed": seed, "wall_s": r.wall_s, "moved": r.moved, "fraction": r.moved_fraction,
                   "reason": r.reason, "error": None}
        row["attempts"] = len(json.loads((dst / "capture.json").read_text()).get("attempts", [])) or 1
    except SiamError as exc:
        row = {"category": cat, "seed": seed, "wall_s": time.perf_counter() - t0, "moved": False, "fraction": None,
               "reason": "", "error": f"{type(exc).__name__}: {exc}"}
    row["name"] = job.name
    row["success"] = bool(row["fraction"] is not None and row["fraction"] >= SUCCESS_FRACTION)
    row["first_attempt_success"] = row["success"] and row.get("attempts") == 1
    return row


def _model_variants(cfg: BenchConfig, capture: Path, out: Path, name: str) -> tuple[dict, dict]:
    """Model one capture with every variant asked for: their metrics (or errors) and their
    evaluations (None where the model failed), by variant."""
    variants = ["siam"] + (list(ISOLATION) if cfg.isolation else []) \
        + (list(ROBUSTNESS) if cfg.trajectoryless else []) + (list(ABLATION) if cfg.ablation else [])
    results, evals = {}, {}
    for variant in variants:
        try:
            res = model(_variant_config(cfg, VARIANTS[variant], capture, out / "models" / variant / name,
                                        shape=variant == "siam"))
            evaluation = res.evaluation
            if variant == "siam" and cfg.verify and res.urdf is not None:
                evaluation = replace(evaluation, metrics=replace(evaluation.metrics, verify=_verify_row(res.urdf)))
            evals[variant] = evaluation
            results[variant] = {**evaluation.metrics.to_json(), "movable_joints": len(res.joints)}
        except SiamError as exc:
            evals[variant] = None
            results[variant] = {"error": f"{type(exc).__name__}: {exc}"}
    return results, evals


def _modelled(row: dict) -> bool:
    """``siam model`` wrote a model of the object with at least one movable joint (one that
    explains a capture in which nothing moved has none; records from before the count was kept
    count as modelled)."""
    m = row["model"].get("siam", {"error": ""})
    return "error" not in m and m.get("movable_joints", 1) > 0


def _simulation_stats(rows: list[dict]) -> dict:
    modelled = [x for x in rows if "model" in x]
    return {"success_rate": float(np.mean([x["success"] for x in rows])) if rows else None,
            "first_attempt_rate": float(np.mean([x.get("first_attempt_success", False) for x in rows])) if rows else None,
            "attempts": _stats([x["attempts"] for x in rows if x.get("attempts")]),
            "model_rate": float(np.mean([_modelled(x) for x in modelled])) if modelled else None,
            "errors": sum(x["error"] is not None for x in rows),
            "wall_s": _stats([x["wall_s"] for x in rows if x["wall_s"] is not None]),
            "moved_fraction": _stats([x["fraction"] for x in rows if x["fraction"] is not None])}


def _summary(cfg: BenchConfig, cats: tuple[str, ...], rows: list[dict], evals: dict[str, list]) -> dict:
    """``summary.json``: per category, per split, and every object's row."""
    per_cat = {}
    for cat in cats:
        r = [x for x in rows if x["category"] == cat]
        per_cat[cat] = {"n": len(r), **_simulation_stats(r),
                        "model": {v: summarise([e for c, e in evals[v] if c == cat]) for v in evals if evals[v]}}
    groups = {"seen": [c for c in cats if c in SEEN], "unseen": [c for c in cats if c in UNSEEN], "all": list(cats)}
    return {
        "stage": "simulate + model" if cfg.model else "simulate",
        "n_objects": len(rows),
        "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores, {platform.python_version()}",
        "captures": "reused from an earlier run" if cfg.reuse_captures else "simulated",
        "date": time.strftime("%Y-%m-%d"),
        "grasp": cfg.grasp,
        "prior_weights_sha256": _weights_digest(cfg.grasp),
        "depth_noise": cfg.depth_noise,
        "noise": cfg.noise if cfg.depth_noise else None,
        "pose_error": cfg.pose_error,
        "overall": {
            **_simulation_stats(rows),
            "model": {g: {v: summarise([e for c, e in evals[v] if c in members]) for v in evals if evals[v]}
                      for g, members in groups.items() if members},
        },
        "per_category": per_cat,
        "objects": rows,
    }


def _reused_row(capture: Path, cat: str, seed: int) -> dict:
    """A simulation row for a capture written by an earlier run (no wall time)."""
    doc = json.loads((capture / "capture.json").read_text())
    gt = read_ground_truth(capture, load_meshes=False)
    fraction = None
    if gt.moved_part is not None:
        j = gt.joint_of(gt.moved_part)
        fraction = abs(j.delta) / j.range if j.range > 0 else None
    return {"category": cat, "seed": seed, "wall_s": None, "moved": bool(doc["moved"]), "fraction": fraction,
            "reason": doc.get("moved_reason", ""), "error": None}


def _variant_config(cfg: BenchConfig, flags: dict, capture: Path, out: Path, shape: bool) -> ModelConfig:
    """The model configuration of one variant: the benchmark's stage settings, with the
    variant's switches (a ``kinematics`` entry changes those fields of the kinematics settings)."""
    stages = stage_configs(cfg)
    flags = dict(flags)
    if "kinematics" in flags:
        stages = replace(stages, kinematics=replace(stages.kinematics, **flags.pop("kinematics")))
    return ModelConfig(capture=capture, out=out, figures=False, overwrite=True, shape=shape, align_post=cfg.align_post,
                       **vars(stages), **flags)


def _verify_row(urdf: Path) -> VerifyScore:
    """``siam verify`` of one exported URDF: pass per engine, the replay distance, what failed."""
    try:
        report = verify(VerifyConfig(urdf=urdf))
    except SiamError as exc:
        return VerifyScore(False, False, None, [f"{type(exc).__name__}: {exc}"])
    passed = {engine: all(r.passed for r in report.rows if r.engine == engine) for engine in ("mujoco", "pybullet")}
    replay = [r.value for r in report.rows if r.check == "replay" and r.value is not None]
    return VerifyScore(passed["mujoco"], passed["pybullet"], float(np.mean(replay)) if replay else None,
                       [f"{r.engine} {r.check}: {r.detail}" for r in report.rows if not r.passed])


ISOLATION = {
    "gt_flow": {"gt_flow": True},
    "gt_segmentation": {"gt_segmentation": True},
}
ABLATION = {
    f"no_{term}": {"kinematics": {f"use_{term}": False}}
    for term in ("ev", "ec", "ek_revolute", "eg", "ek_prismatic")
} | {"no_rigid_init": {"kinematics": {"rigid_init": False}}}
# A robot that logs no end-effector path; every model is kept and scored, and the self-check
# failures (which `siam model` would refuse without --accept-inconsistent) are counted.
ROBUSTNESS = {"no_trajectory": {"without_trajectory": True, "accept_inconsistent": True}}
VARIANTS = {"siam": {}, **ISOLATION, **ROBUSTNESS, **ABLATION}
VARIANT_NAMES = {"siam": "siam (ours)", "gt_flow": "GT flow -> seg + kin", "gt_segmentation": "GT seg -> kinematics",
                 "no_trajectory": "siam, no trajectory logged",
                 **{v: f"ablation: {v.replace('_', ' ', 1)}" for v in ABLATION}}


def summarise(evals: list[ObjectEval | None]) -> dict:
    """Pooled AP and joint, flow and timing statistics over objects (None = the model failed)."""
    ok = [e for e in evals if e is not None]
    classes = ["revolute", "prismatic"]
    ap_all = M.average_precision([e.predictions_all for e in ok], [e.gt_all for e in ok], classes=classes)
    ap_moved = M.average_precision([e.predictions_moved for e in ok], [e.gt_moved for e in ok], classes=classes)
    joints = [j for e in ok for j in e.metrics.joints]
    failed = len(evals) - len(ok)

    def vals(key, cond=lambda j: True):
        return [getattr(j, key) for j in joints if getattr(j, key) is not None and cond(j)]

    def timing(key):
        return _stats([e.metrics.timing_s[key] for e in ok])

    def flow(key):
        return _stats([getattr(e.metrics.flow, key) for e in ok if getattr(e.metrics.flow, key) is not None])

    n_joints = len(joints) + failed
    return {
        "n": len(evals),
        "failed": failed,
        "ap50_moved": finite_or_none(ap_moved["mean"]),
        "ap50_all": finite_or_none(ap_all["mean"]),
        "ap50_all_per_class": {k: finite_or_none(v) for k, v in ap_all["per_class"].items()},
        "type_accuracy": (sum(bool(j.type_correct) for j in joints) / n_joints) if n_joints else None,
        "unmatched_joints": sum(j.pred_type is None for j in joints) + failed,
        "self_check_failed": sum(e.metrics.consistency is not None and not e.metrics.consistency.passed for e in ok),
        "axis_angle_error_deg": _stats(vals("axis_angle_error_deg")),
        "axis_distance_error_m": _stats(vals("axis_distance_error_m")),
        "state_error_deg": _stats(vals("state_error", lambda j: j.gt_type == "revolute")),
        "state_error_m": _stats(vals("state_error", lambda j: j.gt_type == "prismatic")),
        "flow_epe3d_moving_m": flow("epe3d_moving_m"),
        "flow_epe3d_all_m": flow("epe3d_all_m"),
        "flow_acc_0.05_moving": flow("acc_005_moving"),
        "flow_acc_0.1_moving": flow("acc_01_moving"),
        "flow_acc_0.05_all": flow("acc_005_all"),
        "flow_acc_0.1_all": flow("acc_01_all"),
        "time_flow_s": timing("flow"),
        "time_segmentation_s": timing("segmentation"),
        "time_kinematics_s": timing("kinematics"),
        "time_flow_segmentation_kinematics_s": timing("flow_segmentation_kinematics"),
        **_shape_summary(ok),
    }


def _shape_summary(ok: list[ObjectEval]) -> dict:
    """Chamfer, watertightness, verify pass rates and reconstruction time over the objects that
    have them (the full pipeline only)."""
    shaped = [e.metrics for e in ok if e.metrics.shape is not None]
    if not shaped:
        return {}
    parts = [v for m in shaped for k, v in m.shape.chamfer_mm_parts.items() if k != "base" and v is not None]
    water = [w for m in shaped for w in m.shape.watertight.values()]
    checked = [m.verify for m in shaped if m.verify is not None]
    split = [m.shape.visible for m in shaped if m.shape.visible is not None]

    def pooled(field: str) -> dict:
        return _stats([getattr(v, field) for v in split if getattr(v, field) is not None])

    return _surface_summary([m.shape.surface for m in shaped if m.shape.surface is not None]) | {
        "chamfer_visible_mm": pooled("chamfer_mm_visible_whole"),
        "chamfer_hidden_mm": pooled("chamfer_mm_hidden_whole"),
        "chamfer_visible_moving_parts_mm": _stats([x for v in split for k, x in v.chamfer_mm_visible_parts.items()
                                                   if k != "base" and x is not None]),
        "chamfer_l2_unit_x1000_visible": pooled("chamfer_l2_unit_x1000_visible_whole"),
        "chamfer_l2_unit_x1000_hidden": pooled("chamfer_l2_unit_x1000_hidden_whole"),
        "visible_share": pooled("visible_share"),
        "appearance_psnr_db": _stats([m.appearance.psnr_db for m in shaped if m.appearance is not None
                                      and m.appearance.psnr_db is not None]),
        "appearance_ssim": _stats([m.appearance.ssim for m in shaped if m.appearance is not None
                                   and m.appearance.ssim is not None]),
        "chamfer_whole_mm": _stats([m.shape.chamfer_mm_whole for m in shaped if m.shape.chamfer_mm_whole is not None]),
        "chamfer_moving_parts_mm": _stats(parts),
        "chamfer_base_mm": _stats([m.shape.chamfer_mm_parts["base"] for m in shaped
                                   if m.shape.chamfer_mm_parts.get("base") is not None]),
        "chamfer_l2_unit_x1000_whole": _stats([m.shape.chamfer_l2_unit_x1000_whole for m in shaped
                                               if m.shape.chamfer_l2_unit_x1000_whole is not None]),
        "watertight_rate": float(np.mean(water)) if water else None,
        "verify_mujoco_rate": float(np.mean([v.mujoco for v in checked])) if checked else None,
        "verify_pybullet_rate": float(np.mean([v.pybullet for v in checked])) if checked else None,
        "replay_mm": _stats([v.replay_mm for v in checked if v.replay_mm is not None]),
        "time_reconstruction_export_s": _stats([m.timing_s["reconstruction_export"] for m in shaped
                                                if "reconstruction_export" in m.timing_s]),
    }


def _surface_summary(surfaces: list) -> dict:
    """The sample-to-surface Chamfer distances (mm) over the objects that have them."""
    if not surfaces:
        return {}

    def pooled(field: str) -> dict:
        return _stats([getattr(v, field) for v in surfaces if getattr(v, field) is not None])

    def moving(field: str) -> dict:
        return _stats([x for v in surfaces for k, x in getattr(v, field).items() if k != "base" and x is not None])

    return {"surface_chamfer_whole_mm": pooled("chamfer_mm_whole"),
            "surface_chamfer_moving_parts_mm": moving("chamfer_mm_parts"),
            "surface_chamfer_visible_mm": pooled("chamfer_mm_visible_whole"),
            "surface_chamfer_hidden_mm": pooled("chamfer_mm_hidden_whole"),
            "surface_chamfer_visible_moving_parts_mm": moving("chamfer_mm_visible_parts"),
            "surface_truth_to_model_visible_mm": pooled("truth_to_model_mm_visible"),
            "surface_model_to_truth_visible_mm": pooled("model_to_truth_mm_visible")}


def _surface_cell(s: dict) -> str:
    if not s or s.get("surface_chamfer_whole_mm", {}).get("mean") is None:
        return "-"
    mean = lambda key: _fmt(s.get(key, {}).get("mean"), ".1f")  # noqa: E731
    return (f"{mean('surface_chamfer_moving_parts_mm')}, {mean('surface_chamfer_whole_mm')}; seen "
            f"{mean('surface_chamfer_visible_mm')} ({mean('surface_truth_to_model_visible_mm')} / "
            f"{mean('surface_model_to_truth_visible_mm')}), rest {mean('surface_chamfer_hidden_mm')}")


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _visible_cell(s: dict) -> str:
    if not s or s.get("chamfer_visible_mm", {}).get("mean") is None:
        return "-"
    return (f"{_fmt(s['chamfer_visible_mm']['mean'], '.1f')} / {_fmt(s['chamfer_hidden_mm']['mean'], '.1f')} "
            f"({_fmt(s['visible_share']['mean'], '.0%')})")


def format_table(summary: dict) -> str:
    """Markdown tables: the paper's Table 1 layout (categories as columns), then simulation."""
    lines = _model_table(summary) if summary["stage"] != "simulate" else []
    lines += _simulation_table(summary)
    if summary.get("grasp") and summary.get("per_category"):
        lines += ["", f"Grasp source: {summary['grasp']}", ""]
        lines += format_grasp_table({"grasp_sources": {summary["grasp"]: _grasp_row(summary)}})
    return "\n".join(lines) + "\n"


def _cell_formats() -> list[tuple[str, object]]:
    """The model table's sections: a title and how a summary becomes its cell."""

    def ap(key):
        return lambda s: "-" if not s else _fmt(None if s[key] is None else 100 * s[key], ".1f")

    def axis(s):
        if not s:
            return "-"
        a, d = s["axis_angle_error_deg"]["mean"], s["axis_distance_error_m"]["mean"]
        return f"{_fmt(a, '.2f')}°, {_fmt(d, '.3f')} m"

    return [
        ("Part segmentation, AP50 of the moved part", ap("ap50_moved")),
        ("Part segmentation, AP50 of all movable parts", ap("ap50_all")),
        ("Kinematic induction, mean axis angle error and revolute axis distance error", axis),
        ("Joint type accuracy (moved part)", lambda s: "-" if not s else _fmt(s["type_accuracy"], ".0%")),
        ("Models failing the self-check (`siam model` refuses them) / modelled", lambda s: "-" if not s else
         f"{s.get('self_check_failed', 0)} / {s['n'] - s['failed']}"),
        ("Joint state error, mean (revolute deg / prismatic m)", lambda s: "-" if not s else
         f"{_fmt(s['state_error_deg']['mean'], '.2f')}° / {_fmt(s['state_error_m']['mean'], '.4f')} m"),
        ("Scene flow EPE3D on moving points, mean (m)", lambda s: "-" if not s else
         _fmt(s["flow_epe3d_moving_m"]["mean"], ".4f")),
        ("Time, flow + segmentation + kinematics, median (s)", lambda s: "-" if not s else
         _fmt(s["time_flow_segmentation_kinematics_s"]["median"], ".2f")),
        ("Shape reconstruction, Chamfer distance mean (mm): moving parts, whole", lambda s: "-" if not s or
         "chamfer_whole_mm" not in s else
         f"{_fmt(s['chamfer_moving_parts_mm']['mean'], '.1f')}, {_fmt(s['chamfer_whole_mm']['mean'], '.1f')}"),
        ("Chamfer distance mean (mm) of the surface the frames saw / of the rest (share seen)", _visible_cell),
        ("Surface Chamfer mean (mm; samples to the other mesh's surface, no sampling floor): moving parts, whole; "
         "the surface the frames saw (truth to model / model to truth), the rest", _surface_cell),
        ("Appearance: the coloured model rendered from the pre and post cameras, PSNR mean (dB) / SSIM",
         lambda s: "-" if not s or s.get("appearance_psnr_db", {}).get("mean") is None else
         f"{_fmt(s['appearance_psnr_db']['mean'], '.1f')} / {_fmt(s['appearance_ssim']['mean'], '.2f')}"),
        ("Part meshes watertight", lambda s: "-" if not s or "watertight_rate" not in s else
         _fmt(s["watertight_rate"], ".0%")),
        ("siam verify passed: MuJoCo / PyBullet", lambda s: "-" if not s or s.get("verify_mujoco_rate") is None
         else f"{_fmt(s['verify_mujoco_rate'], '.0%')} / {_fmt(s['verify_pybullet_rate'], '.0%')}"),
        ("Time, reconstruction + export, median (s)", lambda s: "-" if not s or "time_reconstruction_export_s" not in s
         else _fmt(s["time_reconstruction_export_s"]["median"], ".1f")),
    ]


def _model_table(summary: dict) -> list[str]:
    """The paper's Table 1 layout: a section per metric, a row per variant, categories as columns."""
    cats = list(summary["per_category"])
    head = "| method | " + " | ".join(cats) + " | seen | unseen | all |"
    sep = "|---" * (len(cats) + 4) + "|"
    groups = summary["overall"]["model"]

    def cells(variant, fn):
        per = [fn(summary["per_category"][c]["model"].get(variant)) for c in cats]
        tot = [fn(groups[g].get(variant)) if g in groups else "-" for g in ("seen", "unseen", "all")]
        return " | ".join(per + tot)

    variants = [v for v in VARIANT_NAMES if any(v in g for g in groups.values())]
    lines = [head, sep]
    for title, fn in _cell_formats():
        lines.append(f"| **{title}** |" + " |" * (len(cats) + 3))
        for v in variants:
            if v != "siam" and (("flow" in title.lower() and "EPE" in title) or title.startswith(
                    ("Shape", "Part meshes", "siam verify", "Time, reconstruction"))):
                continue
            lines.append(f"| {VARIANT_NAMES[v]} | {cells(v, fn)} |")
    lines.append("")
    return lines


def _object_name(row: dict) -> str:
    return row.get("name") or f"{row['category']} seed {row['seed']}"


def _simulation_table(summary: dict) -> list[str]:
    """Per category: how often the interaction moved the part, and how long simulation took."""
    lines = ["| category | n | success (moved >= 5% of range within the attempts) | first attempt | attempts, mean | "
             "model produced | moved fraction, mean | simulate s, median | simulate s, max | errors |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for cat, s in [*summary["per_category"].items(), ("**all**", {**summary["overall"], "n": summary["n_objects"]})]:
        lines.append(f"| {cat} | {s['n']} | {_fmt(s['success_rate'], '.0%')} | {_fmt(s.get('first_attempt_rate'), '.0%')} | "
                     f"{_fmt(s.get('attempts', {}).get('mean'), '.2f')} | {_fmt(s.get('model_rate'), '.0%')} | "
                     f"{_fmt(s['moved_fraction']['mean'], '.2f')} | "
                     f"{_fmt(s['wall_s']['median'], '.1f')} | {_fmt(s['wall_s']['max'], '.1f')} | {s['errors']} |")
    failures = [x for x in summary["objects"] if not x["success"]]
    model_errors = [(x, v, m["error"]) for x in summary["objects"] for v, m in x.get("model", {}).items() if "error" in m]
    if failures or model_errors:
        lines += ["", "Failures:", ""]
        lines += [f"- {_object_name(x)}: {x['error'] or x['reason']}" for x in failures]
        lines += [f"- {_object_name(x)} ({v}): {err}" for x, v, err in model_errors]
    return lines

