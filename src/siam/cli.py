"""The ``siam`` command: ``siam demo | simulate | bench`` (modeling stages arrive with later issues)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Union

import tyro

from siam.errors import SiamError
from siam.evaluate.bench import BenchConfig
from siam.pipeline import DemoConfig, SimulateConfig

Command = Union[
    Annotated[DemoConfig, tyro.conf.subcommand("demo")],
    Annotated[SimulateConfig, tyro.conf.subcommand("simulate")],
    Annotated[BenchConfig, tyro.conf.subcommand("bench")],
]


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
        print(f"moved: {r.moved} ({r.reason}); {r.wall_s:.1f} s")
        print(f"ground-truth object URDF: {out.pop('urdf')}")
        print(f"capture folder:           {out.pop('capture')}")
        for name, path in out.items():
            print(f"picture ({name}): {path}")
        return 0
    if isinstance(cmd, BenchConfig):
        from siam.evaluate.bench import run_bench

        summary = run_bench(cmd)
        print((Path(cmd.out) / "table.md").read_text())
        print(f"summary: {Path(cmd.out) / 'summary.json'}")
        return 0 if summary["overall"]["errors"] == 0 else 1
    raise AssertionError(f"unhandled command {type(cmd).__name__}")


def main(argv: list[str] | None = None) -> int:
    cmd = tyro.cli(Command, args=argv, config=(tyro.conf.OmitArgPrefixes,))
    try:
        return _run(cmd)
    except SiamError as exc:
        print(f"siam: error: {exc}", file=sys.stderr)
        return exc.exit_code


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
