"""Stages as functions of artifacts: each artifact reads back bit-identical, ``siam model --from
STAGE`` gives the result of a full run, and an artifact made with other settings is refused."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from siam.artifacts import (
    read_kinematics,
    read_perception,
    read_reconstruction,
    write_kinematics,
    write_perception,
    write_reconstruction,
)
from siam.cli import main


def _model_doc(folder):
    doc = json.loads((folder / "model.json").read_text())
    doc.pop("timing_s"), doc.pop("stages")
    doc["reconstruction"].pop("timing_s")
    doc["export"].pop("decomposition_s")
    return doc


def _metrics(folder):
    doc = json.loads((folder / "metrics.json").read_text())
    doc.pop("timing_s")
    return doc


@pytest.mark.parametrize("stage", ["kinematics", "reconstruct", "export"])
def test_from_a_stage_gives_the_full_run(small_capture, small_model, tmp_path, stage):
    out = tmp_path / "again"
    assert main(["model", str(small_capture.capture_dir), "--out", str(out), "--from", stage,
                 "--reuse", str(small_model), "--no-figures"]) == 0
    assert _model_doc(out) == _model_doc(small_model)
    assert _metrics(out) == _metrics(small_model)
    for mesh in sorted((small_model / "meshes").glob("*.obj")):
        a = trimesh.load(mesh, force="mesh", process=False)
        b = trimesh.load(out / "meshes" / mesh.name, force="mesh", process=False)
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
    doc = json.loads((out / "model.json").read_text())
    assert doc["stages"]["from"] == stage and doc["stages"]["reused_from"] == str(small_model)


def test_artifacts_read_back_bit_identical(small_model, tmp_path):
    p, k, r = read_perception(small_model), read_kinematics(small_model), read_reconstruction(small_model)
    write_perception(tmp_path, p), write_kinematics(tmp_path, k), write_reconstruction(tmp_path, r)
    p2, k2, r2 = read_perception(tmp_path), read_kinematics(tmp_path), read_reconstruction(tmp_path)
    for a, b in [(p.points, p2.points), (p.flow, p2.flow), (p.dense_post, p2.dense_post),
                 (p.proposals.masks, p2.proposals.masks), (k.part_labels, k2.part_labels),
                 (r.whole.vertices, r2.whole.vertices), (r.parts[0].faces, r2.parts[0].faces)]:
        np.testing.assert_array_equal(a, b)
    assert k.joints.keys() == k2.joints.keys() and k.groups == k2.groups
    for i, e in k.joints.items():
        np.testing.assert_array_equal(e.axis, k2.joints[i].axis)
        assert e.delta == k2.joints[i].delta and e.type is k2.joints[i].type
    assert p.cut == p2.cut and p.config == p2.config and r.config == r2.config


def test_an_artifact_made_with_other_settings_is_refused(small_capture, small_model, tmp_path, capsys):
    out = tmp_path / "other"
    args = ["model", str(small_capture.capture_dir), "--out", str(out), "--reuse", str(small_model)]
    assert main([*args, "--from", "reconstruct", "--kinematics.min-moving-share", "0.6"]) == 2
    err = capsys.readouterr().err
    assert "kinematics.min_moving_share: artifact 0.5, asked 0.6" in err and "--from kinematics" in err
    assert main([*args, "--from", "kinematics", "--cloud.voxel", "0.005"]) == 2
    assert "cloud.voxel" in capsys.readouterr().err
    assert not out.exists()


def test_from_needs_a_model_folder_of_this_capture(small_capture, small_model, tmp_path, capsys):
    args = ["model", str(small_capture.capture_dir), "--out", str(tmp_path / "m"), "--from", "export"]
    assert main([*args, "--reuse", str(tmp_path / "nothing")]) == 2
    assert "expected a model folder" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(small_model, broken)
    (broken / "stages" / "reconstruction.npz").unlink()
    assert main([*args, "--reuse", str(broken)]) == 2
    assert "reconstruction.npz" in capsys.readouterr().err
    other = tmp_path / "other_capture"
    shutil.copytree(small_capture.capture_dir, other)
    assert main(["model", str(other), "--out", str(tmp_path / "m"), "--from", "export", "--reuse",
                 str(small_model)]) == 2
    assert "was made from" in capsys.readouterr().err
    # Re-running in place replaces the reused folder, which needs --overwrite.
    assert main(["model", str(small_capture.capture_dir), "--out", str(broken), "--from", "export"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()
