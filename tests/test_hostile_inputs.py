"""A corpus of bad and hostile inputs against every command, built from one small capture and
one model. Each case must end in exit code 2 (or, for ``siam verify``, a FAIL row) with a message
naming the problem, leave nothing behind, and leave every input byte-identical. An unexpected
exception propagates out of ``main`` and fails the case: no tracebacks."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from siam.cli import main
from siam.outputs import MARKER


@dataclass
class Ctx:
    """A fresh copy of the capture and the model for one case, in its own folder."""

    root: Path
    cap: Path
    mdl: Path

    def capture_json(self, edit: Callable[[dict], None]) -> Path:
        doc = json.loads((self.cap / "capture.json").read_text())
        edit(doc)
        (self.cap / "capture.json").write_text(json.dumps(doc))
        return self.cap

    def write(self, rel: str, data: bytes | str) -> Path:
        path = self.cap / rel
        path.write_bytes(data.encode() if isinstance(data, str) else data)
        return self.cap


def _snapshot(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(root.rglob("*"))}


def _trajectory_rows(ctx: Ctx) -> list[str]:
    return (ctx.cap / "ee_trajectory.csv").read_text().splitlines()


def _set(path: str, value):
    """An edit of capture.json setting the dotted ``path`` to ``value``."""
    def edit(doc):
        keys = path.split(".")
        for k in keys[:-1]:
            doc = doc[int(k)] if isinstance(doc, list) else doc[k]
        doc[int(keys[-1]) if isinstance(doc, list) else keys[-1]] = value
    return edit


def _delete(path: str):
    def edit(doc):
        keys = path.split(".")
        for k in keys[:-1]:
            doc = doc[k]
        del doc[keys[-1]]
    return edit


def _scale_intrinsics(doc):
    doc["intrinsics"]["fx"] *= 10
    doc["intrinsics"]["fy"] *= 10


def _random_depth(ctx: Ctx, frame: str) -> Path:
    shape = np.array(Image.open(ctx.cap / frame / "depth.png")).shape
    depth = np.random.default_rng(0).integers(150, 2000, shape).astype(np.uint16)
    Image.fromarray(depth).save(ctx.cap / frame / "depth.png")
    return ctx.cap


def _view_as_post(ctx: Ctx) -> Path:
    """The post frame replaced by a view taken from another camera pose (its label kept)."""
    for kind in ("rgb", "depth"):
        shutil.copy(ctx.cap / "views" / f"001_{kind}.png", ctx.cap / "post" / f"{kind}.png")
    return ctx.cap


def _two_parent_urdf(ctx: Ctx) -> Path:
    urdf = ctx.root / "two_parents.urdf"
    urdf.write_text("<robot name='x'><link name='base'/><link name='a'/><link name='part_1'/>"
                    "<joint name='j0' type='fixed'><parent link='base'/><child link='a'/></joint>"
                    "<joint name='j1' type='revolute'><parent link='base'/><child link='part_1'/><axis xyz='0 0 1'/>"
                    "<limit lower='0' upper='1' effort='1' velocity='1'/></joint>"
                    "<joint name='j2' type='revolute'><parent link='a'/><child link='part_1'/><axis xyz='0 0 1'/>"
                    "<limit lower='0' upper='1' effort='1' velocity='1'/></joint></robot>")
    return urdf


def _user_folder(ctx: Ctx) -> Path:
    folder = ctx.root / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("years of work")
    return folder


def _model_with_user_file(ctx: Ctx) -> Path:
    (ctx.mdl / "notes.txt").write_text("mine")
    return ctx.mdl


def _replay_doc(ctx: Ctx, edit) -> Path:
    doc = json.loads((ctx.mdl / "replay.json").read_text())
    edit(doc)
    (ctx.mdl / "replay.json").write_text(json.dumps(doc))
    return ctx.mdl / "object.urdf"


def _urdf_text(ctx: Ctx, old: str, new: str) -> Path:
    urdf = ctx.mdl / "object.urdf"
    text = urdf.read_text()
    assert old in text
    urdf.write_text(text.replace(old, new, 1))
    return urdf


M = ["model"]  # the model cases write to OUT unless they name --out themselves
CASES: dict[str, tuple[Callable[[Ctx], list[str]], list[str]]] = {
    # --- capture folder and capture.json
    "capture missing": (lambda c: M + [str(c.root / "nope")], ["does not exist"]),
    "capture is a file": (lambda c: M + [str(c.cap / "capture.json")], ["got a file"]),
    "capture.json missing": (lambda c: M + [str((c.cap / "capture.json").unlink() or c.cap)], ["capture.json", "missing"]),
    "capture.json not json": (lambda c: M + [str(c.write("capture.json", "{nope"))], ["capture.json", "not valid JSON"]),
    "capture.json not utf-8": (lambda c: M + [str(c.write("capture.json", b"\xff\xfe{}"))], ["capture.json", "UnicodeDecode"]),
    "capture.json a list": (lambda c: M + [str(c.write("capture.json", "[1, 2]"))], ["expected a JSON object", "list"]),
    "capture.json NaN token": (lambda c: M + [str(c.write("capture.json", (c.cap / "capture.json").read_text()
                                                           .replace('"fx": ', '"fx": NaN, "_": ', 1)))], ["NaN"]),
    "format wrong": (lambda c: M + [str(c.capture_json(_set("format", "bag")))], ["format", "'bag'"]),
    "format_version wrong": (lambda c: M + [str(c.capture_json(_set("format_version", 99)))], ["format_version", "99"]),
    "attempts not a list": (lambda c: M + [str(c.capture_json(_set("attempts", 5)))], ["attempts", "list"]),
    "intrinsics missing": (lambda c: M + [str(c.capture_json(_delete("intrinsics")))], ["intrinsics", "missing"]),
    "fx zero": (lambda c: M + [str(c.capture_json(_set("intrinsics.fx", 0)))], ["fx"]),
    "fx a string": (lambda c: M + [str(c.capture_json(_set("intrinsics.fx", "wide")))], ["fx"]),
    "fx fy x10": (lambda c: M + [str(c.capture_json(_scale_intrinsics))], ["held point, pre", "intrinsics"]),
    "depth scale zero": (lambda c: M + [str(c.capture_json(_set("depth_scale_m", 0)))], ["depth_scale_m", "> 0"]),
    "pre entry missing": (lambda c: M + [str(c.capture_json(_delete("frames.pre")))], ["frames.pre", "missing"]),
    "pre depth missing": (lambda c: M + [str((c.cap / "pre" / "depth.png").unlink() or c.cap)], ["frames.pre.depth", "missing"]),
    "pre depth random bytes": (lambda c: M + [str(c.write("pre/depth.png", bytes(range(256)) * 8))],
                               ["frames.pre.depth", "not a readable PNG"]),
    "pre depth 8-bit": (lambda c: M + [str(c.write("pre/depth.png", (c.cap / "pre" / "rgb.png").read_bytes()))],
                        ["frames.pre.depth"]),
    "rgb path escapes": (lambda c: M + [str(c.capture_json(_set("frames.pre.rgb", "../../../etc/passwd")))],
                         ["frames.pre.rgb", "relative to the capture folder"]),
    "rgb path absolute": (lambda c: M + [str(c.capture_json(_set("frames.pre.rgb", "/etc/passwd")))],
                          ["frames.pre.rgb", "relative to the capture folder"]),
    "pose not 4x4": (lambda c: M + [str(c.capture_json(_set("frames.pre.T_world_cam", [[1, 0], [0, 1]])))],
                     ["frames.pre", "T_world_cam"]),
    "pose scaled": (lambda c: M + [str(c.capture_json(_set("frames.pre.T_world_cam.0.0", 2.0)))],
                    ["frames.pre", "T_world_cam"]),
    "post pose elsewhere": (lambda c: M + [str(c.capture_json(_set("frames.post.T_world_cam.0.3", 5.0)))],
                            ["post.T_world_cam", "pre camera pose"]),
    "time a string": (lambda c: M + [str(c.capture_json(_set("frames.pre.t", "noon")))], ["frames.pre.t", "str"]),
    "grasp missing": (lambda c: M + [str(c.capture_json(_delete("grasp")))], ["grasp", "missing"]),
    "grasp point a string": (lambda c: M + [str(c.capture_json(_set("grasp.point", "here")))], ["grasp"]),
    "robot a string": (lambda c: M + [str(c.capture_json(_set("robot", "xarm")))], ["robot.name"]),
    # --- the trajectory
    "trajectory header only": (lambda c: M + [str(c.write("ee_trajectory.csv", _trajectory_rows(c)[0] + "\n"))],
                               ["trajectory", "0 trajectory rows", "--accept-inconsistent"]),
    "trajectory missing": (lambda c: M + [str((c.cap / "ee_trajectory.csv").unlink() or c.cap)],
                           ["ee_trajectory.csv", "missing"]),
    "trajectory null": (lambda c: M + [str(c.capture_json(_set("trajectory", None)))], ["--without-trajectory"]),
    "trajectory path escapes": (lambda c: M + [str(c.capture_json(_set("trajectory", "../../x.csv")))],
                                ["trajectory", "relative to the capture folder"]),
    "trajectory bad number": (lambda c: M + [str(c.write("ee_trajectory.csv", "\n".join(
        _trajectory_rows(c)[:5] + ["1.0,x,0,0,1,0,0,0,0,0"])))], ["ee_trajectory.csv", "numbers"]),
    "trajectory wrong header": (lambda c: M + [str(c.write("ee_trajectory.csv", "a,b,c\n1,2,3\n"))],
                                ["ee_trajectory.csv", "expected header"]),
    "trajectory NUL bytes": (lambda c: M + [str(c.write("ee_trajectory.csv", b"t,x\x00\n"))], ["ee_trajectory.csv"]),
    "trajectory time reversed": (lambda c: M + [str(c.write("ee_trajectory.csv", "\n".join(
        _trajectory_rows(c)[:1] + _trajectory_rows(c)[1:][::-1])))], ["non-decreasing"]),
    # --- frames that do not belong to this capture
    # Random depth is no surface: the flying-pixel filter leaves too few object points in it.
    "post random depth": (lambda c: M + [str(_random_depth(c, "post"))], ["post", "object points"]),
    "post from another pose": (lambda c: M + [str(_view_as_post(c))], ["does not explain"]),
    # --- model options
    "weights random bytes": (lambda c: M + [str(c.cap), "--segment.weights",
                                            str(c.write("w.pt", bytes(range(256)) * 4) / "w.pt")],
                             ["--segment.weights", "does not load"]),
    "weights a folder": (lambda c: M + [str(c.cap), "--segment.weights", str(c.mdl / "meshes")],
                         ["--segment.weights", "folder"]),
    "n-points zero": (lambda c: M + [str(c.cap), "--cloud.n-points", "0"], ["--cloud.n-points", "> 0"]),
    "voxel nan": (lambda c: M + [str(c.cap), "--cloud.voxel", "nan"], ["--cloud.voxel", "finite"]),
    "moving share above one": (lambda c: M + [str(c.cap), "--kinematics.min-moving-share", "2"],
                               ["--kinematics.min-moving-share", "[0, 1]"]),
    "proposal radius zero": (lambda c: M + [str(c.cap), "--segment.proposals.ball-radius", "0"],
                             ["--segment.proposals.ball-radius", "> 0"]),
    "reuse without a model": (lambda c: M + [str(c.cap), "--from", "reconstruct", "--reuse", str(c.root / "none")],
                              ["--reuse", "expected a model folder"]),
    "gt flow without gt": (lambda c: M + [str((shutil.rmtree(c.cap / "gt"), c.cap)[1]), "--gt-flow"], ["gt/"]),
    # --- output folders: never the input, never a user's folder
    "out is the capture": (lambda c: M + [str(c.cap), "--out", str(c.cap), "--overwrite"], ["is the input"]),
    "out holds the capture": (lambda c: M + [str(c.cap), "--out", str(c.root), "--overwrite"], ["contains the input"]),
    "out inside the capture": (lambda c: M + [str(c.cap), "--out", str(c.cap / "model")], ["lies inside the input"]),
    "out a user folder": (lambda c: M + [str(c.cap), "--out", str(_user_folder(c)), "--overwrite"],
                          ["not written by siam"]),
    "out a model with a user file": (lambda c: M + [str(c.cap), "--out", str(_model_with_user_file(c)), "--overwrite"],
                                     ["notes.txt", "did not write"]),
    "out a capture": (lambda c: ["simulate", "--category", "box", "--out", str(c.mdl), "--overwrite"],
                      ["holds a siam model"]),
    "out is a file": (lambda c: M + [str(c.cap), "--out", str(c.cap / "capture.json")], ["is a file"]),
    "out not empty": (lambda c: M + [str(c.cap), "--out", str(c.mdl)], ["--overwrite"]),
    "demo into a user folder": (lambda c: ["demo", "--out", str(_user_folder(c))], ["not written by siam"]),
    "bench into a user folder": (lambda c: ["bench", "--out", str(_user_folder(c)), "--per-category", "1"],
                                 ["not written by siam"]),
    # --- simulate
    "seed negative": (lambda c: ["simulate", "--category", "box", "--seed", "-1", "--out", str(c.root / "o")],
                      ["--seed", ">= 0"]),
    "yaw nan": (lambda c: ["simulate", "--category", "box", "--yaw-deg", "nan", "--out", str(c.root / "o")],
                ["--yaw-deg", "finite"]),
    "width zero": (lambda c: ["simulate", "--category", "box", "--width", "0", "--out", str(c.root / "o")],
                   ["--width"]),
    "views negative": (lambda c: ["simulate", "--category", "box", "--views", "-2", "--out", str(c.root / "o")],
                       ["--views"]),
    "two sources": (lambda c: ["simulate", "--category", "box", "--urdf", str(c.mdl / "object.urdf"),
                               "--out", str(c.root / "o")], ["exactly one"]),
    "urdf a folder": (lambda c: ["simulate", "--urdf", str(c.mdl), "--out", str(c.root / "o")], ["not a file"]),
    "urdf two parents": (lambda c: ["simulate", "--urdf", str(_two_parent_urdf(c)), "--out", str(c.root / "o")],
                         ["part_1"]),
    "out holds the urdf": (lambda c: ["simulate", "--urdf", str(c.mdl / "object.urdf"), "--out", str(c.mdl),
                                      "--overwrite"], ["contains the input"]),
    # --- verify
    "verify missing urdf": (lambda c: ["verify", str(c.root / "none.urdf")], ["none.urdf"]),
    "verify timestep zero": (lambda c: ["verify", str(c.mdl / "object.urdf"), "--timestep-s", "0"], ["--timestep-s"]),
    "verify gravity negative": (lambda c: ["verify", str(c.mdl / "object.urdf"), "--gravity-s", "-1"], ["--gravity-s"]),
    "verify engine timeout zero": (lambda c: ["verify", str(c.mdl / "object.urdf"), "--engine-timeout-s", "0"],
                                   ["--engine-timeout-s"]),
    "verify unknown engine": (lambda c: ["verify", str(c.mdl / "object.urdf"), "--engines", "gazebo"], ["gazebo"]),
    "verify two parents": (lambda c: ["verify", str(_two_parent_urdf(c))], ["part_1"]),
    "verify replay corrupt": (lambda c: ["verify", str((c.mdl / "replay.json").write_text("{") and c.mdl / "object.urdf")],
                              ["replay.json"]),
    "verify replay NaN pose": (lambda c: ["verify", str(_replay_doc(c, _set("T_world_cam.0.3", float("nan"))))],
                               ["T_world_cam"]),
    "verify zero mass": (lambda c: ["verify", str(_urdf_text(c, '<mass value="', '<mass value="0" old="'))], ["mass"]),
    "verify mesh outside": (lambda c: ["verify", str(_urdf_text(c, 'filename="meshes/', 'filename="../../meshes/'))],
                            ["mesh"]),
    # --- the other commands
    "generate zero pairs": (lambda c: ["generate", "--out", str(c.root / "o"), "--n", "0"], ["--n"]),
    "bench zero objects": (lambda c: ["bench", "--out", str(c.root / "o"), "--per-category", "0"], ["--per-category"]),
    "bench unknown split": (lambda c: ["bench", "--out", str(c.root / "o"), "--split", "kitchen", "--per-category", "1",
                                       "--no-model"], ["split", "'kitchen'"]),
    "train unknown name": (lambda c: ["train", "gripper"], ["segmenter"]),
    "train over existing weights": (lambda c: ["train", "segmenter", "--data", str(c.root), "--out",
                                               str(c.mdl / "replay_points.npy")], ["exists", "--overwrite"]),
    "train zero iterations": (lambda c: ["train", "segmenter", "--data", str(c.root), "--iterations", "0", "--out", str(c.root / "w.pt")],
                              ["--iterations"]),
}


def test_corpus_is_large_enough():
    assert len(CASES) >= 40


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input(name, small_capture, small_model, tmp_path, capsys):
    ctx = Ctx(tmp_path, tmp_path / "cap", tmp_path / "mdl")
    shutil.copytree(small_capture.capture_dir, ctx.cap)
    shutil.copytree(small_model, ctx.mdl)
    build, expected = CASES[name]
    argv = build(ctx)
    if argv[0] == "model" and "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    before = _snapshot(tmp_path)
    code = main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    if code == 1 and argv[0] == "verify":  # a FAIL row, not an error
        message = out
        assert "FAIL" in out
    else:
        message = err
        assert code == 2, (code, out, err)
        assert err.startswith("siam: error: "), err
    for fragment in expected:
        assert fragment in message, (fragment, message)
    assert _snapshot(tmp_path) == before, "an input changed, or something was left behind"


def test_overwrite_replaces_own_model_only(small_capture, small_model, tmp_path, capsys):
    """--overwrite replaces a model folder siam wrote, and keeps a user's '.name.old' folder."""
    out = tmp_path / "m"
    shutil.copytree(small_model, out)
    (tmp_path / ".m.old").mkdir()
    (tmp_path / ".m.old" / "keep.txt").write_text("mine")
    code = main(["model", str(small_capture.capture_dir), "--out", str(out), "--overwrite", "--no-shape", "--no-figures"])
    assert code == 0, capsys.readouterr().err
    assert (tmp_path / ".m.old" / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".m.old", "m"]
    marker = json.loads((out / MARKER).read_text())
    assert marker["kind"] == "model" and "model.json" in marker["files"] and "object.urdf" not in marker["files"]


def test_accept_inconsistent_records_the_failed_check(small_capture, tmp_path, capsys):
    cap = tmp_path / "cap"
    shutil.copytree(small_capture.capture_dir, cap)
    rows = (cap / "ee_trajectory.csv").read_text().splitlines()
    (cap / "ee_trajectory.csv").write_text(rows[0] + "\n")
    out = tmp_path / "m"
    code = main(["model", str(cap), "--out", str(out), "--accept-inconsistent", "--no-shape", "--no-figures"])
    assert code == 0, capsys.readouterr().err
    consistency = json.loads((out / "model.json").read_text())["consistency"]
    assert consistency["passed"] is False and consistency["accepted_inconsistent"] is True
    failed = {c["check"]: c for c in consistency["checks"] if not c["passed"]}
    assert failed["trajectory"]["value"] == 0 and failed["trajectory"]["tolerance"] == 3


def test_without_trajectory_models_a_capture_that_has_none(small_capture, tmp_path, capsys):
    cap = tmp_path / "cap"
    shutil.copytree(small_capture.capture_dir, cap)
    (cap / "ee_trajectory.csv").unlink()
    doc = json.loads((cap / "capture.json").read_text())
    doc["trajectory"] = None
    (cap / "capture.json").write_text(json.dumps(doc))
    out = tmp_path / "m"
    assert main(["model", str(cap), "--out", str(out), "--no-shape", "--no-figures"]) == 2
    assert "--without-trajectory" in capsys.readouterr().err and not out.exists()
    # Without the grasp path this tiny 160x120 capture may model poorly; the replay checks judge it.
    code = main(["model", str(cap), "--out", str(out), "--without-trajectory", "--accept-inconsistent",
                 "--no-shape", "--no-figures"])
    assert code == 0, capsys.readouterr().err
    doc = json.loads((out / "model.json").read_text())
    assert doc["consistency"]["trajectory"].startswith("ignored")
    assert [c["check"] for c in doc["consistency"]["checks"]] == ["post alignment", "depth noise", "replay, pre to post",
                                                                   "replay, post to pre"]
    assert any(p["joint"] for p in doc["parts"])
