"""`siam model` end to end on a small simulated capture, stage isolation, and its bad inputs."""

import json
import shutil

import numpy as np
import pytest

from siam.cli import main
from siam.evaluate.scores import VerifyScore
from siam.perceive.stage import SHIPPED_WEIGHTS
from siam.pipeline import ModelConfig, model


def test_shipped_weights_and_recipe():
    assert SHIPPED_WEIGHTS.is_file(), "the package ships the segmenter weights"
    assert SHIPPED_WEIGHTS.stat().st_size < 20 * 2**20
    recipe = json.loads(SHIPPED_WEIGHTS.with_suffix(".json").read_text())
    assert recipe["command"].startswith("siam generate") and "siam train segmenter" in recipe["command"]


def test_model_writes_folder_and_metrics(small_capture, small_model):
    out = small_model
    doc = json.loads((out / "model.json").read_text())
    assert doc["n_points"] == 2048 and set(doc["timing_s"]) >= {"flow", "segmentation", "kinematics"}
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"segmentation", "joints", "flow", "timing_s", "chamfer_mm", "chamfer_l2_unit_x1000",
                            "watertight", "matched_gt_part", "chamfer_visible_hidden", "chamfer_surface_mm", "appearance",
                            "consistency"}
    # The coloured model, rendered from the pre and post cameras, against their RGB.
    looks = metrics["appearance"]
    assert [f["frame"] for f in looks["frames"]] == ["pre", "post"] and all(f["covered"] > 0.9 for f in looks["frames"])
    assert 10 < looks["psnr_db"] < 40 and 0.4 < looks["ssim"] <= 1.0  # 160 x 120: the silhouette's misses weigh
    assert (out / "object_mujoco.xml").is_file() and (out / "meshes" / "base.png").is_file()
    split = metrics["chamfer_visible_hidden"]
    # pre, post, the two views and the looks round it (their joint states are in gt/joints.json); a
    # cabinet seen from one side: its front and top seen, its back, bottom and insides not.
    n_looks = len(json.loads((small_capture.capture_dir / "capture.json").read_text())["frames"]["looks"])
    assert split["frames_used"] == 4 + n_looks and split["views_left_out"] == 0
    assert 0.05 < split["visible_share"] < 0.6  # a cabinet's insides, back and bottom are most of its area
    assert 0 < split["chamfer_mm_visible_whole"] < metrics["chamfer_mm"]["whole"] < split["chamfer_mm_hidden_whole"]
    assert set(split["chamfer_mm_visible_parts"]) == {"base", "part_1"}
    assert metrics["watertight"] and all(metrics["watertight"].values())
    assert set(metrics["chamfer_mm"]["parts"]) == set(metrics["watertight"]) == {"base", "part_1"}
    assert 0 < metrics["chamfer_mm"]["whole"] < 40  # a 160 x 120 capture: coarse, but the right object
    assert metrics["matched_gt_part"]["part_1"] == "drawer_1_0"
    assert (out / "object.urdf").is_file() and (out / "replay.json").is_file()
    assert {"reconstruction", "export"} <= set(doc["timing_s"])
    assert {"ap50_moved", "ap50_all"} <= set(metrics["segmentation"])
    assert metrics["flow"]["epe3d_moving_m"] < 0.03
    for name in ("segmentation", "flow", "axes"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000
    assert json.loads((out / "config.json").read_text())["config"]["capture"] == str(small_capture.capture_dir)


def test_ground_truth_segmentation_isolates_kinematics(small_gt_segmentation):
    (joint,) = small_gt_segmentation.evaluation.metrics.joints
    assert joint.type_correct and joint.pred_type == "prismatic"
    assert joint.axis_angle_error_deg < 3.0
    assert joint.state_error < 0.01


def test_ground_truth_flow_is_exact(small_capture, tmp_path):
    r = model(ModelConfig(capture=small_capture.capture_dir, out=tmp_path / "m", gt_flow=True, figures=False,
                          shape=False))
    assert r.evaluation.metrics.flow.epe3d_moving_m == pytest.approx(0.0, abs=1e-12)


def test_nothing_moved_is_no_motion_error(small_capture, tmp_path, capsys):
    cap = tmp_path / "still"
    shutil.copytree(small_capture.capture_dir, cap)
    for name in ("rgb.png", "depth.png"):
        shutil.copy(cap / "pre" / name, cap / "post" / name)
    out = tmp_path / "m"
    assert main(["model", str(cap), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "nothing moved" in err and "object points" in err
    assert not out.exists()


def test_missing_capture_and_isolation_without_gt(small_capture, tmp_path, capsys):
    assert main(["model", str(tmp_path / "nope"), "--out", str(tmp_path / "m")]) == 2
    assert "does not exist" in capsys.readouterr().err
    cap = tmp_path / "real"
    shutil.copytree(small_capture.capture_dir, cap)
    shutil.rmtree(cap / "gt")
    assert main(["model", str(cap), "--out", str(tmp_path / "m2"), "--gt-flow"]) == 2
    assert "gt/" in capsys.readouterr().err
    # Without gt/ (a real robot's folder) the model is still written, without metrics.
    assert main(["model", str(cap), "--out", str(tmp_path / "m3"), "--no-figures", "--no-shape"]) == 0
    assert (tmp_path / "m3" / "model.json").is_file() and not (tmp_path / "m3" / "metrics.json").exists()


def test_model_refuses_to_overwrite(small_capture, tmp_path, capsys):
    out = tmp_path / "m"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert main(["model", str(small_capture.capture_dir), "--out", str(out)]) == 2
    assert (out / "keep.txt").read_text() == "mine"


def test_train_segmenter_cli_rejects_unknown(capsys):
    assert main(["train", "flow"]) == 2
    assert "segmenter" in capsys.readouterr().err


def test_generate_and_train_tiny(tmp_path):
    from siam.generate import GenerateConfig, generate_pairs
    from siam.perceive.segment import Segmenter
    from siam.perceive.train import TrainConfig, train_segmenter
    from siam.types import SceneFlow

    data = generate_pairs(GenerateConfig(out=tmp_path / "pairs", n=3, pairs_per_object=3, width=160, height=120,
                                               workers=0))
    with np.load(data / "pairs.npz") as z:
        assert z["points"].shape == (3, 2048, 3) and z["semantic"].max() > 0
        assert (np.linalg.norm(z["flow"], axis=2) > 0).sum(axis=1).min() >= 20
        points, flow = z["points"][0].astype(float), z["flow"][0].astype(float)
    weights = train_segmenter(TrainConfig(data=data, out=tmp_path / "w.pt", iterations=3, batch=2, score_start=0.0))
    proposals, semantic = Segmenter.load(weights).predict(SceneFlow(points=points, flow=flow))
    assert semantic.shape == (2048,) and proposals.masks.shape[1] == 2048
    # Fine-tuning starts from those weights, and its recipe chains the command that made them.
    tuned = train_segmenter(TrainConfig(data=data, out=tmp_path / "tuned.pt", iterations=1, batch=2, init=weights))
    recipe = json.loads(tuned.with_suffix(".json").read_text())
    assert recipe["command"].count("siam train segmenter") == 2 and f"--init {weights}" in recipe["command"]


def test_bench_summary_counts_failures(small_gt_segmentation):
    from dataclasses import replace

    from siam.bench import summarise

    r = small_gt_segmentation
    s = summarise([r.evaluation, None])
    assert s["n"] == 2 and s["failed"] == 1 and s["type_accuracy"] == 0.5
    assert s["ap50_all"] == pytest.approx(1.0)
    # The shape rows come from the objects that were reconstructed, the verify rows from those checked.
    metrics = r.evaluation.metrics
    assert s["chamfer_whole_mm"]["mean"] == pytest.approx(metrics.shape.chamfer_mm_whole)
    assert s["watertight_rate"] == 1.0 and s["verify_mujoco_rate"] is None
    checked = replace(metrics, verify=VerifyScore(True, False, 4.0, ["pybullet sweep"]))
    s = summarise([replace(r.evaluation, metrics=checked)])
    assert s["verify_mujoco_rate"] == 1.0 and s["verify_pybullet_rate"] == 0.0 and s["replay_mm"]["mean"] == 4.0
    assert s["time_reconstruction_export_s"]["max"] == pytest.approx(metrics.timing_s["reconstruction_export"])


def test_empty_depth_and_wrong_intrinsics_are_named(small_capture, tmp_path, capsys):
    from PIL import Image

    cap = tmp_path / "empty"
    shutil.copytree(small_capture.capture_dir, cap)
    Image.fromarray(np.zeros((120, 160), np.uint16)).save(cap / "pre" / "depth.png")
    assert main(["model", str(cap), "--out", str(tmp_path / "m")]) == 2
    assert "object points" in capsys.readouterr().err

    cap = tmp_path / "intrinsics"
    shutil.copytree(small_capture.capture_dir, cap)
    doc = json.loads((cap / "capture.json").read_text())
    doc["intrinsics"]["width"] = 320
    (cap / "capture.json").write_text(json.dumps(doc))
    assert main(["model", str(cap), "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert "320" in err and "160" in err


def test_a_failed_export_leaves_no_model_folder(small_capture, small_model, tmp_path, capsys, monkeypatch):
    from siam.errors import ExportError
    from siam.export import stage

    def broken(*args, **kwargs):
        raise ExportError("object.urdf: the re-loaded URDF does not validate (injected)")

    monkeypatch.setattr(stage, "export_urdf", broken)
    out = tmp_path / "model"
    assert main(["model", str(small_capture.capture_dir), "--out", str(out), "--from", "export",
                 "--reuse", str(small_model)]) == 2
    assert "does not validate (injected)" in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == []  # no temporary sibling either


def test_verify_cli_exit_codes(small_model, tmp_path, capsys):
    out = tmp_path / "model"
    shutil.copytree(small_model, out)
    assert main(["verify", str(out / "object.urdf")]) == 0
    table = capsys.readouterr().out
    assert table.count(" pass ") >= 8 and "all checks passed" in table
    assert main(["verify", str(tmp_path / "nothing.urdf")]) == 2
    assert "nothing.urdf" in capsys.readouterr().err
    # A mesh reference leaving the model folder is refused before any engine runs.
    urdf = out / "object.urdf"
    urdf.write_text(urdf.read_text().replace('filename="meshes/base.obj"', 'filename="../base.obj"'))
    assert main(["verify", str(urdf)]) == 2
    assert "../base.obj" in capsys.readouterr().err
