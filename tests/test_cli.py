"""Bad input through the CLI: a named problem, exit code 2, no output folder left behind."""

from pathlib import Path

import numpy as np
import pytest

from siam.cli import main


def run(argv, capsys):
    code = main(argv)
    return code, capsys.readouterr().err


def test_unknown_category(tmp_path, capsys):
    code, err = run(["simulate", "--category", "sofa", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "category" in err and "'sofa'" in err
    assert not (tmp_path / "o").exists() and list(tmp_path.iterdir()) == []


def test_malformed_urdf(tmp_path, capsys):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    code, err = run(["simulate", "--urdf", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "bad.urdf" in err and "does not parse" in err
    assert not (tmp_path / "o").exists()


def test_missing_mesh_is_named(tmp_path, capsys):
    urdf = tmp_path / "m.urdf"
    urdf.write_text("<robot name='m'><link name='a'><visual><geometry><mesh filename='meshes/gone.obj'/></geometry></visual></link>"
                    "<link name='b'/><joint name='j' type='revolute'><parent link='a'/><child link='b'/>"
                    "<limit lower='0' upper='1' effort='1' velocity='1'/></joint></robot>")
    code, err = run(["simulate", "--urdf", str(urdf), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "gone.obj" in err and "does not exist" in err


def test_unreachable_object(tmp_path, capsys):
    # A 3 m wardrobe: no wrist-camera pose of the mobile xArm6 sees it whole within the sensor's range.
    urdf = tmp_path / "big.urdf"
    urdf.write_text("<robot name='big'><link name='a'><visual><geometry><box size='1.5 3 3'/></geometry>"
                    "<origin xyz='0 0 1.5'/></visual></link><link name='b'><visual><geometry><box size='0.02 1.4 2.8'/>"
                    "</geometry><origin xyz='0 -0.7 0'/></visual></link><joint name='j' type='revolute'><parent link='a'/>"
                    "<child link='b'/><origin xyz='0.76 1.5 1.5'/><axis xyz='0 0 1'/>"
                    "<limit lower='0' upper='1.5' effort='1' velocity='1'/></joint></robot>")
    code, err = run(["simulate", "--urdf", str(urdf), "--out", str(tmp_path / "o"), "--width", "160", "--height", "120"], capsys)
    assert code == 2 and "no observation pose reachable" in err and "1.52 x 3.00 x 3.00 m" in err, err
    assert "sides" in err and "lift" in err and not (tmp_path / "o").exists()
    assert code == 2
    assert not (tmp_path / "o").exists()


def test_existing_output_is_kept(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    code, err = run(["simulate", "--category", "box", "--out", str(out)], capsys)
    assert code == 2 and "--overwrite" in err
    assert (out / "keep.txt").read_text() == "mine"


def test_unknown_part_lists_movable_parts(tmp_path, capsys):
    code, err = run(["simulate", "--category", "box", "--grasp", "oracle", "--part", "handle", "--out", str(tmp_path / "o"),
                     "--width", "160", "--height", "120", "--views", "0"], capsys)
    assert code == 2 and "'handle'" in err and "lid" in err
    assert not (tmp_path / "o").exists()
    assert np.all([p.name.startswith(".") is False for p in tmp_path.iterdir()])


def test_demo_end_to_end(tmp_path, capsys):
    """The reduced end-to-end run: `siam demo` simulates, models, exports, verifies, and writes
    every file it prints."""
    from pathlib import Path

    import yourdfpy

    from siam.capture import validate_capture

    code = main(["demo", "--out", str(tmp_path / "demo"), "--views", "2"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "simulated: moved True" in out
    assert "moving part (proposal" in out and "prismatic" in out
    assert "Chamfer distance: whole" in out and "watertight: base True" in out
    assert "PASSED: 8 of 8 checks passed" in out  # load, gravity, sweep, replay in both engines
    printed = [line.split(": ", 1)[1].strip() for line in out.splitlines()
               if line.startswith(("picture", "ground-truth", "model:", "model URDF:", "metrics:"))]
    assert len(printed) == 15
    # segmentation, flow, axes, 2 mesh renders and the coloured model rendered in MuJoCo
    assert sum("model " in line for line in out.splitlines() if line.startswith("picture")) == 6
    assert "appearance (the coloured model rendered in MuJoCo" in out
    urdf = Path([line for line in out.splitlines() if line.startswith("model URDF:")][0].split(": ", 1)[1].strip())
    robot = yourdfpy.URDF.load(str(urdf), load_meshes=False, build_scene_graph=False)
    assert [j.type for j in robot.robot.joints] == ["prismatic"]  # the drawer, as the oracle grasps it
    for path in printed:
        assert (tmp_path / "demo").as_posix() in path
        assert Path(path).is_file() and Path(path).stat().st_size > 500
    assert validate_capture(tmp_path / "demo" / "capture") == []


COMMANDS = ["demo", "simulate", "propose", "model", "verify", "generate", "bench"]


def _configs():
    from siam.act.train import PriorTrainConfig
    from siam.bench import BenchConfig
    from siam.export.verify import VerifyConfig
    from siam.generate import GenerateConfig
    from siam.perceive.train import TrainConfig
    from siam.pipeline import DemoConfig, ModelConfig, ProposeCommandConfig, SimulateConfig

    return [DemoConfig, SimulateConfig, ProposeCommandConfig, ModelConfig, VerifyConfig, GenerateConfig, BenchConfig,
            TrainConfig, PriorTrainConfig]


@pytest.mark.parametrize("cls", _configs(), ids=lambda c: c.__name__)
def test_every_flag_has_its_own_help(cls):
    from siam.cli_help import options

    rows = options(cls)
    assert rows and [r[0] for r in rows if not r[3]] == []
    docs = [r[3] for r in rows]
    repeated = {d for d in docs if docs.count(d) > 1}
    assert not repeated, f"flags sharing one help text: {repeated}"


@pytest.mark.parametrize("command", ["model", "simulate", "bench"])
def test_short_help_lists_the_common_options_and_they_parse(command, capsys):
    import tyro

    from siam.cli import SHORT_HELP, Command

    assert main([command, "--help"]) == 0
    text = capsys.readouterr().out
    cls, common, _ = SHORT_HELP[command]
    assert len(common) <= 10 and len(text.splitlines()) < 80
    for flag in common:
        assert f"--{flag}" in text
    # Each listed flag is one tyro accepts (with a value where it takes one).
    from siam.cli_help import options

    rows = {r[0].split(",")[0]: r for r in options(cls)}
    for flag in common:
        name, metavar = f"--{flag}", rows[f"--{flag}"][1]
        args = [command] + (["CAP"] if command == "model" else []) + [name]
        if metavar:
            args.append({"PATH": "x", "INT": "1", "FLOAT": "0.1"}.get(metavar.split("|")[0], metavar.strip("{}").split(",")[0]))
        if command == "simulate":
            args += ["--out", "x"]
        tyro.cli(Command, args=args)


def test_help_of_one_group_and_of_everything(capsys):
    assert main(["model", "--help", "reconstruct"]) == 0
    text = capsys.readouterr().out
    assert "--reconstruct.min-voxel FLOAT" in text and "--flow." not in text
    assert main(["model", "--help", "nonsense"]) == 2
    assert "expected one of cloud, flow, segment" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        main(["model", "--help-all"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert "--flow.grasp-pin" in text and "--segment.proposals.ball-radius" in text
    import siam

    root = str(Path(siam.__file__).resolve().parents[2])
    assert root not in text and str(Path.home()) not in text, "a default shows a path of this machine"


def test_top_level_help_names_every_command(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    for word in ("demo", "simulate", "propose", "model", "verify", "bench", "siam train {segmenter,prior}",
                 "siam import {rosbag,folder}"):
        assert word in text
