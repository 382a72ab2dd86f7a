"""The ``siam`` command: ``siam demo | simulate | import rosbag|folder | export-bag | propose | model | verify |
generate | train segmenter|prior | bench``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Union

import numpy as np
import tyro

from siam.act.train import PriorTrainConfig, train_prior
from siam.bench import BenchConfig, run_bench
from siam.cli_help import group_help, prefixed, prefixes, setting_groups, short_help
from siam.errors import ConfigError, SiamError, format_problems
from siam.export.verify import VerifyConfig, verify
from siam.generate import GenerateConfig, generate_pairs
from siam.ingest.bagwrite import ExportBagConfig, export_bag
from siam.ingest.folder import FolderImportConfig, import_folder
from siam.ingest.rosbag import RosbagImportConfig, import_rosbag
from siam.perceive.train import TrainConfig, train_segmenter
from siam.pipeline import (
    DemoConfig,
    ModelConfig,
    ProposeCommandConfig,
    SimulateConfig,
    demo,
    model,
    propose_command,
    simulate,
)

Command = Union[
    Annotated[DemoConfig, tyro.conf.subcommand("demo")],
    Annotated[SimulateConfig, tyro.conf.subcommand("simulate")],
    Annotated[ProposeCommandConfig, tyro.conf.subcommand("propose")],
    Annotated[ModelConfig, tyro.conf.subcommand("model")],
    Annotated[VerifyConfig, tyro.conf.subcommand("verify")],
    Annotated[GenerateConfig, tyro.conf.subcommand("generate")],
    Annotated[BenchConfig, tyro.conf.subcommand("bench")],
    Annotated[ExportBagConfig, tyro.conf.subcommand("export-bag")],
]
TRAINABLE = {"segmenter": TrainConfig, "prior": PriorTrainConfig}  # siam train <name>
IMPORTERS = {"rosbag": RosbagImportConfig, "folder": FolderImportConfig}  # siam import <name>
SUBCOMMANDS = {"train": TRAINABLE, "import": IMPORTERS}  # commands whose second word names the config
# The short ``--help`` of the commands with many flags: the options people change.
SHORT_HELP = {
    "model": (ModelConfig, ("out", "overwrite", "from", "reuse", "figures", "shape", "without-trajectory",
                            "accept-inconsistent", "segment.weights", "cloud.floor-z"), ("capture",)),
    "simulate": (SimulateConfig, ("out", "category", "urdf", "mjcf", "grasp", "part", "seed", "noise", "pose-error",
                                  "overwrite"), ()),
    "bench": (BenchConfig, ("out", "split", "per-category", "grasp", "workers", "fresh", "isolation", "verify",
                            "noise", "pose-error"), ()),
}


def _print_joints(r) -> None:
    for k, e in r.joints.items():
        value = f"{e.delta:.4f} rad ({np.degrees(e.delta):.1f} deg)" if e.type.value == "revolute" else f"{e.delta:.4f} m"
        origin = "" if e.origin is None else f", through {e.origin.round(3).tolist()}"
        print(f"moving part (proposal {k}): {e.type.value}, axis {e.axis.round(3).tolist()}{origin}, moved {value}, "
              f"residual {e.residual * 1000:.1f} mm")
    if not r.joints:
        print("no proposal follows the observed motion: no joint estimated")
    print(f"flow + segmentation + kinematics: {r.timing_s['flow_segmentation_kinematics']:.2f} s")
    if "reconstruction_export" in r.timing_s:
        print(f"reconstruction + export: {r.timing_s['reconstruction_export']:.2f} s")


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def _print_shape(shape) -> None:
    parts = ", ".join(f"{k} {_mm(v)}" for k, v in shape.chamfer_mm_parts.items())
    print(f"Chamfer distance: whole {_mm(shape.chamfer_mm_whole)} mm; parts {parts} mm")
    if shape.visible is not None:
        v = shape.visible
        print(f"  of the surface the frames saw ({v.visible_share:.0%} of it): {_mm(v.chamfer_mm_visible_whole)} mm; "
              f"of the rest: {_mm(v.chamfer_mm_hidden_whole)} mm")
    if shape.surface is not None:
        u = shape.surface
        parts = ", ".join(f"{k} {_mm(v)}" for k, v in u.chamfer_mm_parts.items())
        print(f"surface Chamfer (samples to the other mesh's surface): whole {_mm(u.chamfer_mm_whole)} mm; parts {parts} mm; "
              f"seen {_mm(u.chamfer_mm_visible_whole)} mm (truth to model {_mm(u.truth_to_model_mm_visible)}, "
              f"model to truth {_mm(u.model_to_truth_mm_visible)}), rest {_mm(u.chamfer_mm_hidden_whole)} mm")
    print(f"watertight: {', '.join(f'{k} {v}' for k, v in shape.watertight.items())}")


def _print_appearance(looks) -> None:
    frames = ", ".join(f"{f.frame} {f.psnr_db:.1f} dB / {f.ssim:.2f}" for f in looks.frames)
    print(f"appearance (the coloured model rendered in MuJoCo vs the RGB, object pixels): PSNR / SSIM {frames}")


def _simulate(cmd: SimulateConfig) -> int:
    r = simulate(cmd)
    print(f"capture: {r.capture_dir}")
    print(f"moved: {r.moved} ({r.reason})")
    print(f"wall time: {r.wall_s:.1f} s")
    return 0


def _print_scores(metrics) -> None:
    seg = metrics.segmentation
    print(f"against ground truth: AP50 moved part {seg.ap50_moved}, all movable parts {seg.ap50_all}")
    for row in metrics.joints:
        if row.pred_type is None:
            print(f"  {row.part}: no moving proposal overlaps it")
            continue
        state = "-" if row.state_error is None else f"{row.state_error:.4f} {row.state_unit}"
        print(f"  {row.part}: type {'right' if row.type_correct else 'wrong'}, axis error "
              f"{row.axis_angle_error_deg:.2f} deg, state error {state}")
    if metrics.shape is not None:
        _print_shape(metrics.shape)
    if metrics.appearance is not None:
        _print_appearance(metrics.appearance)


def _demo(cmd: DemoConfig) -> int:
    out = demo(cmd)
    r = out.pop("result")
    m = out.pop("model_result")
    print(f"simulated: moved {r.moved} ({r.reason}); {r.wall_s:.1f} s")
    _print_joints(m)
    _print_scores(m.evaluation.metrics)
    report = out.pop("verify")
    print(report.table())
    print(f"model URDF:               {out.pop('urdf')}")
    print(f"ground-truth object URDF: {out.pop('gt_urdf')}")
    print(f"capture folder:           {out.pop('capture')}")
    print(f"model:                    {out.pop('model')}")
    print(f"metrics:                  {out.pop('metrics')}")
    for name, path in out.items():
        print(f"picture ({name}): {path}")
    return 0 if report.passed else 1


def _model(cmd: ModelConfig) -> int:
    r = model(cmd)
    print(f"model folder: {r.out}")
    _print_joints(r)
    if r.evaluation is not None:
        seg = r.evaluation.metrics.segmentation
        print(f"metrics: {r.out / 'metrics.json'} (AP50 moved {seg.ap50_moved}, all {seg.ap50_all})")
    if r.shape_metrics is not None:
        _print_shape(r.shape_metrics)
    if r.evaluation is not None and r.evaluation.metrics.appearance is not None:
        _print_appearance(r.evaluation.metrics.appearance)
    if r.urdf is not None:
        print(f"URDF: {r.urdf}  (check it: siam verify {r.urdf})")
    return 0


def _verify(cmd: VerifyConfig) -> int:
    report = verify(cmd)
    print(report.table())
    print(f"{cmd.urdf}: {'all checks passed' if report.passed else 'FAILED'}")
    return 0 if report.passed else 1


def _generate(cmd: GenerateConfig) -> int:
    print(f"dataset: {generate_pairs(cmd)}")
    return 0


def _train(cmd: TrainConfig) -> int:
    print(f"weights: {train_segmenter(cmd)}")
    return 0


def _train_prior(cmd: PriorTrainConfig) -> int:
    print(f"weights: {train_prior(cmd)}")
    return 0


def _propose(cmd: ProposeCommandConfig) -> int:
    doc = propose_command(cmd)
    for c in doc["candidates"]:
        print(f"{c['rank']}. {c['primitive']} at {c['point']} along {c['direction']} (score {c['score']:.3f}, "
              f"joint {c['joint_type']})")
    print(f"proposal time: {doc['propose_s']:.2f} s")
    print(f"proposals: {Path(cmd.out) / 'proposals.json'}")
    print(f"picture:   {Path(cmd.out) / 'proposals.png'}")
    return 0


def _import(cmd: RosbagImportConfig | FolderImportConfig) -> int:
    r = import_rosbag(cmd) if isinstance(cmd, RosbagImportConfig) else import_folder(cmd)
    times = ", ".join(f"{k} {v['t']:.3f} s ({v['how']})" for k, v in r.phases.items())
    print(f"capture: {r.out}")
    print(f"phases (seconds from the pre image): {times}; {r.n_views} views")
    print(f"wall time: {r.wall_s:.1f} s")
    return 0


def _export_bag(cmd: ExportBagConfig) -> int:
    print(f"bag: {export_bag(cmd)}")
    return 0


def _bench(cmd: BenchConfig) -> int:
    summary = run_bench(cmd)
    print((Path(cmd.out) / "table.md").read_text())
    name = "grasp_sources.json" if "grasp_sources" in summary else "summary.json"
    print(f"summary: {Path(cmd.out) / name}")
    plots = sorted(Path(cmd.out).glob("plots/*.png")) + sorted(Path(cmd.out).glob("*/plots/*.png"))
    if plots:
        print(f"plots: {', '.join(str(p) for p in plots)}")
    return 0 if summary["overall"]["errors"] == 0 else 1


RUNNERS = {SimulateConfig: _simulate, DemoConfig: _demo, ModelConfig: _model, VerifyConfig: _verify,
           GenerateConfig: _generate, TrainConfig: _train, PriorTrainConfig: _train_prior, BenchConfig: _bench,
           ProposeCommandConfig: _propose, RosbagImportConfig: _import, FolderImportConfig: _import,
           ExportBagConfig: _export_bag}


def _run(cmd) -> int:
    return RUNNERS[type(cmd)](cmd)


def _help(argv: list[str]) -> tuple[list[str], int | None]:
    """Answer ``siam CMD --help [GROUP]`` for the commands with a short help; ``--help-all`` is
    passed to tyro as ``--help``. Returns the arguments to parse and an exit code when answered."""
    if argv[:1] and argv[0] in SHORT_HELP and "--help-all" in argv:
        return [a if a != "--help-all" else "--help" for a in argv], None
    asks = [i for i, a in enumerate(argv) if a in ("-h", "--help")]
    if not argv[:1] or argv[0] not in SHORT_HELP or not asks:
        return argv, None
    cls, common, positional = SHORT_HELP[argv[0]]
    rest = argv[asks[0] + 1:]
    if not rest or rest[0].startswith("-"):
        print(short_help(cls, argv[0], common, positional), end="")
        return argv, 0
    text = group_help(cls, argv[0], rest[0])
    if text is None:
        groups = ", ".join(setting_groups(cls))
        print(f"siam: error: --help {rest[0]}: expected one of {groups}", file=sys.stderr)
        return argv, 2
    print(text, end="")
    return argv, 0


def _config_message(exc: ConfigError, argv: list[str]) -> str:
    """A nested config's problems under the flags this command gives it (``--cloud.voxel``)."""
    commands = {"train": TrainConfig} | {name: cls for name, (cls, _, _) in SHORT_HELP.items()}
    top = commands.get(argv[0]) if argv else None
    if argv[:1] == ["import"] and len(argv) > 1:
        top = IMPORTERS[argv[1]]
    where = prefixes(top).get(exc.config_type, []) if top is not None else []
    if len(where) != 1:
        return str(exc)
    return format_problems(f"{argv[0]} options", prefixed(exc.problems, where[0]))


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    argv, answered = _help(argv)
    if answered is not None:
        return answered
    named = SUBCOMMANDS.get(argv[0]) if argv else None
    if named is not None and len(argv) > 1 and argv[1] in ("-h", "--help"):
        print(f"usage: siam {argv[0]} {{{','.join(named)}}} [OPTIONS]  (siam {argv[0]} NAME --help for its options)")
        return 0
    if named is not None and (len(argv) < 2 or argv[1] not in named):
        print(f"siam: error: {argv[0]}: expected one of {', '.join(named)}, got {argv[1] if len(argv) > 1 else 'nothing'}",
              file=sys.stderr)
        return 2
    try:
        # Parsing builds the configs, whose __post_init__ checks every value.
        if named is not None:
            cmd = tyro.cli(named[argv[1]], args=argv[2:], prog=f"siam {argv[0]} {argv[1]}")
        else:
            cmd = _parse_command(argv)
        return _run(cmd)
    except ConfigError as exc:
        print(f"siam: error: {_config_message(exc, argv)}", file=sys.stderr)
        return exc.exit_code
    except SiamError as exc:
        print(f"siam: error: {exc}", file=sys.stderr)
        return exc.exit_code


def _parse_command(argv: list[str]):
    """The one-word commands; ``siam --help`` also names the two-word ones (train, import)."""
    try:
        return tyro.cli(Command, args=argv)
    except SystemExit as exit_:
        if exit_.code == 0 and argv[:1] in (["-h"], ["--help"]):
            for word, named in SUBCOMMANDS.items():
                print(f"  siam {word} {{{','.join(named)}}} ...  (siam {word} NAME --help for its options)")
        raise


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
