"""The ``siam`` command: ``siam demo | simulate | model | verify | generate | train segmenter | bench``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Union

import numpy as np
import tyro

from siam.bench import BenchConfig
from siam.errors import SiamError
from siam.export.verify import VerifyConfig
from siam.generate import GenerateConfig
from siam.perceive.train import TrainConfig
from siam.pipeline import DemoConfig, ModelConfig, SimulateConfig

Command = Union[
    Annotated[DemoConfig, tyro.conf.subcommand("demo")],
    Annotated[SimulateConfig, tyro.conf.subcommand("simulate")],
    Annotated[ModelConfig, tyro.conf.subcommand("model")],
    Annotated[VerifyConfig, tyro.conf.subcommand("verify")],
    Annotated[GenerateConfig, tyro.conf.subcommand("generate")],
    Annotated[BenchConfig, tyro.conf.subcommand("bench")],
]
TRAINABLE = {"segmenter": TrainConfig}  # siam train <name>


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
    print(f"watertight: {', '.join(f'{k} {v}' for k, v in shape.watertight.items())}")


def _run(cmd) -> int:
    from siam import pipeline

    if isinstance(cmd, SimulateConfig):
        r = pipeline.simulate(cmd)
        print(f"capture: {r.capture_dir}")
        print(f"moved: {r.moved} ({r.reason})")
        print(f"wall time: {r.wall_s:.1f} s")
        return 0
    if isinstance(cmd, DemoConfig):
        out = pipeline.demo(cmd)
        r = out.pop("result")
        m = out.pop("model_result")
        print(f"simulated: moved {r.moved} ({r.reason}); {r.wall_s:.1f} s")
        _print_joints(m)
        seg = m.evaluation.metrics.segmentation
        print(f"against ground truth: AP50 moved part {seg.ap50_moved}, all movable parts {seg.ap50_all}")
        for row in m.evaluation.metrics.joints:
            if row.pred_type is None:
                print(f"  {row.part}: no moving proposal overlaps it")
                continue
            state = "-" if row.state_error is None else f"{row.state_error:.4f} {row.state_unit}"
            print(f"  {row.part}: type {'right' if row.type_correct else 'wrong'}, axis error "
                  f"{row.axis_angle_error_deg:.2f} deg, state error {state}")
        if m.shape_metrics is not None:
            _print_shape(m.shape_metrics)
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
    if isinstance(cmd, ModelConfig):
        r = pipeline.model(cmd)
        print(f"model folder: {r.out}")
        _print_joints(r)
        if r.evaluation is not None:
            seg = r.evaluation.metrics.segmentation
            print(f"metrics: {r.out / 'metrics.json'} (AP50 moved {seg.ap50_moved}, all {seg.ap50_all})")
        if r.shape_metrics is not None:
            _print_shape(r.shape_metrics)
        if r.urdf is not None:
            print(f"URDF: {r.urdf}  (check it: siam verify {r.urdf})")
        return 0
    if isinstance(cmd, VerifyConfig):
        from siam.export.verify import verify

        report = verify(cmd)
        print(report.table())
        print(f"{cmd.urdf}: {'all checks passed' if report.passed else 'FAILED'}")
        return 0 if report.passed else 1
    if isinstance(cmd, GenerateConfig):
        from siam.generate import generate_pairs

        print(f"training pairs: {generate_pairs(cmd)}")
        return 0
    if isinstance(cmd, TrainConfig):
        from siam.perceive.train import train_segmenter

        print(f"weights: {train_segmenter(cmd)}")
        return 0
    if isinstance(cmd, BenchConfig):
        from siam.bench import run_bench

        summary = run_bench(cmd)
        print((Path(cmd.out) / "table.md").read_text())
        print(f"summary: {Path(cmd.out) / 'summary.json'}")
        return 0 if summary["overall"]["errors"] == 0 else 1
    raise AssertionError(f"unhandled command {type(cmd).__name__}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["train"] and (len(argv) < 2 or argv[1] not in TRAINABLE):
        print(f"siam: error: train: expected one of {', '.join(TRAINABLE)}, got {argv[1] if len(argv) > 1 else 'nothing'}",
              file=sys.stderr)
        return 2
    try:
        # Parsing builds the configs, whose __post_init__ checks every value.
        if argv[:1] == ["train"]:
            cmd = tyro.cli(TRAINABLE[argv[1]], args=argv[2:], prog=f"siam train {argv[1]}")
        else:
            cmd = tyro.cli(Command, args=argv)
        return _run(cmd)
    except SiamError as exc:
        print(f"siam: error: {exc}", file=sys.stderr)
        return exc.exit_code


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
