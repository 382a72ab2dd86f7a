"""How the pipeline fares as an object grows: the PartNet-style objects of the external split,
simulated and modelled at several sizes (a multiple of their normal scale), depth noise on.

    .venv/bin/python scripts/scale_sweep.py --out bench/scale_sweep [--factors 1 1.7 2.3]

Writes ``OUT/sweep.json`` and prints one row per object and size: whether the capture could be
made, whether the model was written, the moved part's axis angle and distance errors.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from siam.errors import SiamError
from siam.objects.external_set import write_external_set
from siam.pipeline import ModelConfig, SimulateConfig, model, simulate


def _one(obj, folder: Path, factor: float, out: Path) -> dict:
    name = f"{obj.name}_x{factor:g}"
    row = {"object": obj.name, "factor": factor, "scale": obj.scale * factor}
    try:
        sim = simulate(SimulateConfig(out=out / "captures" / name, urdf=folder / obj.path, scale=obj.scale * factor,
                                      yaw_deg=obj.yaw_deg, seed=1_000_000, overwrite=True))
        row["moved_fraction"] = sim.moved_fraction
        res = model(ModelConfig(capture=sim.capture_dir, out=out / "models" / name, figures=False, overwrite=True,
                                accept_inconsistent=True))
        (joint,) = res.evaluation.metrics.joints
        row |= {"self_check": res.evaluation.metrics.consistency.passed, "type_correct": joint.type_correct,
                "axis_angle_error_deg": joint.axis_angle_error_deg, "axis_distance_error_m": joint.axis_distance_error_m}
    except SiamError as exc:
        row["error"] = f"{type(exc).__name__}: {str(exc)[:160]}"
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench/scale_sweep"))
    parser.add_argument("--factors", type=float, nargs="+", default=[1.0, 1.7, 2.3])
    args = parser.parse_args()
    if args.out.exists():
        raise SystemExit(f"siam: error: --out {args.out}: exists; choose a new folder")
    folder = args.out / "objects"
    folder.mkdir(parents=True)
    objects = [o for o in write_external_set(folder) if o.convention == "urdf-partnet"]
    rows = [_one(o, folder, f, args.out) for o in objects for f in args.factors]
    (args.out / "sweep.json").write_text(json.dumps(rows, indent=2))
    for r in rows:
        err = r.get("error") or (f"check {'ok' if r['self_check'] else 'FAILED'}, axis {r['axis_angle_error_deg']:.2f} deg"
                                 + ("" if r["axis_distance_error_m"] is None else f", {1000 * r['axis_distance_error_m']:.0f} mm"))
        print(f"{r['object']:20s} x{r['factor']:<4g} scale {r['scale']:.3f}: {err}")


if __name__ == "__main__":
    main()
