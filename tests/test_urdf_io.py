"""Strict URDF/MJCF validation in front of the engines, and verify's engine-process isolation."""

import math
import re
import signal
import sys
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine_children import LOADED, abort_on_load, finish, hang_in_gravity, raise_format_error, segfault_in_sweep
from siam.cli import main
from siam.errors import InvalidInputError, ObjectFormatError, SiamError, UnknownNameError
from siam.export.verify import CheckRow, VerifyConfig, _check_engine, _read_model, run_isolated, verify
from siam.urdf_io import UrdfJointInfo, load_urdf, validate_mjcf, validate_urdf

INERTIA = 'ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"'


def _link(name: str, mass: str = "0.5", inertia: str = INERTIA, extra: str = "") -> str:
    return (f'<link name="{name}"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia {inertia}/></inertial>'
            f'<visual><geometry><box size="0.2 0.2 0.02"/></geometry></visual>{extra}</link>')


def _joint(name: str, parent: str, child: str, jtype: str = "revolute", axis: str = "0 1 0",
           limit: str = 'lower="0" upper="1.5"', origin: str = "0.1 0 0.2") -> str:
    return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{origin}" rpy="0 0 0"/><axis xyz="{axis}"/>'
            f'<limit {limit} effort="10" velocity="1"/><dynamics damping="0.1" friction="0"/></joint>')


def _robot(*elements: str) -> str:
    return '<?xml version="1.0"?>\n<robot name="box">' + "".join(elements) + "</robot>\n"


# A base, one revolute joint, a lid with an inertial and a box visual: the fuzzing seed.
VALID = _robot(_link("base", mass="2.0"), _link("lid"), _joint("hinge", "base", "lid"))


def _write(tmp_path, text, name="object.urdf"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def _problems(path, **kw) -> str:
    with pytest.raises(ObjectFormatError) as err:
        validate_urdf(path, **kw)
    message = str(err.value)
    assert message.startswith(str(path)), "every message names the file"
    return message


# --- the valid seed -------------------------------------------------------------------------


def test_a_valid_urdf_gives_its_tree(tmp_path):
    tree = validate_urdf(_write(tmp_path, VALID))
    assert tree.root == "base" and tree.links == ("base", "lid")
    assert tree.joints == (UrdfJointInfo("hinge", "revolute", "base", "lid", 0.0, 1.5),)
    assert tree.mesh_files == ()
    tree, urdf = load_urdf(tmp_path / "object.urdf")
    assert [j.name for j in urdf.robot.joints] == ["hinge"]


# --- the link tree --------------------------------------------------------------------------


def test_a_link_with_two_parents_names_the_link_and_both_joints(tmp_path):
    path = _write(tmp_path, _robot(_link("base"), _link("part_0"), _link("part_1"),
                                   _joint("joint_0", "base", "part_0"), _joint("joint_1", "base", "part_1"),
                                   _joint("joint_2", "part_0", "part_1")))
    message = _problems(path)
    assert ("link 'part_1': expected at most one parent joint, got 2: joint 'joint_1' (parent 'base'), "
            "joint 'joint_2' (parent 'part_0')") in message
    assert message.count("\n") == 0, f"exactly one problem: {message}"


def test_a_cycle_is_named(tmp_path):
    path = _write(tmp_path, _robot(_link("base"), _link("a"), _link("b"), _joint("ab", "a", "b"), _joint("ba", "b", "a")))
    message = _problems(path)
    assert "expected a tree of links, got a cycle" in message and "'a'" in message and "'b'" in message
    self_loop = _write(tmp_path, _robot(_link("base"), _link("a"), _joint("aa", "a", "a")), "loop.urdf")
    assert "cycle: 'a' -> 'a'" in _problems(self_loop)


def test_two_roots_and_unknown_links_and_repeated_names(tmp_path):
    message = _problems(_write(tmp_path, _robot(_link("base"), _link("other"))))
    assert "expected exactly one root link (a link that is no joint's child), got 2: 'base', 'other'" in message
    message = _problems(_write(tmp_path, _robot(_link("base"), _link("base"), _link("lid"),
                                                _joint("hinge", "base", "lid"), _joint("hinge", "base", "ghost")),
                               "names.urdf"))
    assert "link 'base': expected a unique name" in message and "joint 'hinge': expected a unique name" in message
    message = _problems(_write(tmp_path, _robot(_link("base"), _joint("hinge", "base", "ghost")), "ghost.urdf"))
    assert "joint 'hinge' child: expected an existing link, got 'ghost'" in message


def test_unsupported_joint_types_and_inverted_limits(tmp_path):
    message = _problems(_write(tmp_path, _robot(_link("base"), _link("lid"), _link("cap"),
                                                _joint("hinge", "base", "lid", jtype="floating"),
                                                _joint("slide", "lid", "cap", jtype="prismatic",
                                                       limit='lower="0.3" upper="0.1"'))))
    assert "joint 'hinge': expected type one of ['fixed', 'revolute', 'continuous', 'prismatic'], got 'floating'" in message
    assert "joint 'slide' limit: expected lower <= upper, got lower 0.3 > upper 0.1" in message


# --- numbers --------------------------------------------------------------------------------


def test_every_non_finite_number_is_named(tmp_path):
    lid = _link("lid", mass="inf", inertia='ixx="nan" iyy="0.001" izz="0.001"',
                extra='<collision><geometry><cylinder radius="1e999" length="0.1"/></geometry></collision>')
    joint = _joint("hinge", "base", "lid", origin="NaN 0 0", limit='lower="0" upper="1e999"')
    message = _problems(_write(tmp_path, _robot(_link("base"), lid, joint)))
    for expected in ("link 'lid' inertial mass value: expected 1 finite number, got 'inf'",
                     "link 'lid' inertial inertia ixx: expected 1 finite number, got 'nan'",
                     "link 'lid' collision #1 cylinder radius: expected 1 finite number, got '1e999'",
                     "joint 'hinge' origin xyz: expected 3 finite numbers, got 'NaN 0 0'",
                     "joint 'hinge' limit upper: expected 1 finite number, got '1e999'"):
        assert expected in message
    assert "5 problems" in message


@pytest.mark.parametrize("value", ["", "abc", "1 2", "0x10"])
def test_malformed_and_empty_numbers(tmp_path, value):
    path = _write(tmp_path, _robot(_link("base", mass=value), _link("lid"), _joint("hinge", "base", "lid")))
    assert f"link 'base' inertial mass value: expected 1 finite number, got {value!r}" in _problems(path)


def test_missing_attributes_are_named(tmp_path):
    text = VALID.replace('<box size="0.2 0.2 0.02"/>', "<box/>", 1).replace(' upper="1.5"', "")
    text = text.replace('<parent link="base"/>', "<parent/>")
    message = _problems(_write(tmp_path, text))
    assert "link 'base' visual #1 box: expected a size attribute, got none" in message
    assert "joint 'hinge' parent: expected a link name, got None" in message


@pytest.mark.parametrize("mass", ["0", "-1.5"])
def test_zero_and_negative_masses_are_rejected(tmp_path, mass):
    path = _write(tmp_path, _robot(_link("base"), _link("lid", mass=mass), _joint("hinge", "base", "lid")))
    assert f"link 'lid' inertial mass: expected a mass > 0 kg, got {float(mass)}" in _problems(path)


@pytest.mark.parametrize("inertia, message", [
    ('ixx="0.01" ixy="0.02" ixz="0" iyy="0.01" iyz="0" izz="0.01"', "expected a positive semi-definite tensor, got principal moments"),
    ('ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"', "expected principal moments within the triangle inequality (I1 + I2 >= I3), got [0.01, 0.01, 0.05]"),
    ('ixx="0" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"', "expected ixx, iyy, izz > 0 kg m^2, got [0.0, 0.01, 0.01]"),
])
def test_non_physical_inertias_are_rejected(tmp_path, inertia, message):
    path = _write(tmp_path, _robot(_link("base"), _link("lid", inertia=inertia), _joint("hinge", "base", "lid")))
    assert f"link 'lid' inertial inertia: {message}" in _problems(path)


def test_the_triangle_inequality_can_be_left_to_the_engine(tmp_path):
    """The xArm's shipped inertias break it; MuJoCo's balanceinertia takes care of them."""
    inertia = 'ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"'
    path = _write(tmp_path, _robot(_link("base"), _link("lid", inertia=inertia), _joint("hinge", "base", "lid")))
    assert validate_urdf(path, triangle_inequality=False).root == "base"


def test_a_zero_axis_is_rejected_and_a_nan_axis_is_called_non_finite(tmp_path):
    zero = _write(tmp_path, _robot(_link("base"), _link("lid"), _joint("hinge", "base", "lid", axis="0 0 0")))
    assert "joint 'hinge' axis: expected a nonzero direction, got '0 0 0'" in _problems(zero)
    nan = _write(tmp_path, _robot(_link("base"), _link("lid"), _joint("hinge", "base", "lid", axis="nan 0 1")), "nan.urdf")
    message = _problems(nan)
    assert "joint 'hinge' axis xyz: expected 3 finite numbers, got 'nan 0 1'" in message
    assert "movable part" not in message
    fixed = _write(tmp_path, _robot(_link("base"), _link("lid"), _joint("hinge", "base", "lid", jtype="fixed",
                                                                          axis="0 0 0")), "fixed.urdf")
    assert validate_urdf(fixed).root == "base", "a fixed joint's axis is unused"


# --- meshes ---------------------------------------------------------------------------------


def _with_mesh(filename: str) -> str:
    mesh = f'<visual><geometry><mesh filename="{filename}" scale="1 1 1"/></geometry></visual>'
    return _robot(_link("base", extra=mesh), _link("lid"), _joint("hinge", "base", "lid"))


def test_mesh_references_inside_outside_absolute_and_missing(tmp_path):
    model = tmp_path / "model"
    (model / "meshes").mkdir(parents=True)
    (model / "meshes" / "base.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    (tmp_path / "outside.obj").write_text("v 0 0 0\n")
    tree = validate_urdf(_write(model, _with_mesh("meshes/base.obj")))
    assert tree.mesh_files == (("meshes/base.obj", (model / "meshes" / "base.obj").resolve()),)
    cases = {
        "../outside.obj": "expected a path inside",
        str(tmp_path / "outside.obj"): "expected a path relative to the URDF's folder, got an absolute path",
        "meshes/missing.obj": f"expected an existing file, got {(model / 'meshes' / 'missing.obj').resolve()}, "
                              "which does not exist",
        "meshes": f"expected an existing file, got {(model / 'meshes').resolve()}, which is not a file",
        "package://model/meshes/base.obj": "expected a path relative to the URDF's folder, got a URL",
    }
    for filename, expected in cases.items():
        message = _problems(_write(model, _with_mesh(filename)))
        assert f"mesh {filename!r}: {expected}" in message


def test_external_objects_may_use_package_paths_that_resolve(tmp_path):
    model = tmp_path / "model"
    (model / "meshes").mkdir(parents=True)
    (model / "meshes" / "base.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    path = _write(model, _with_mesh("package://model/meshes/base.obj"))
    tree = validate_urdf(path, meshes="resolve")
    assert tree.mesh_files[0][1] == model / "meshes" / "base.obj"
    missing = _write(model, _with_mesh("package://model/meshes/gone.obj"), "missing.urdf")
    assert "mesh 'package://model/meshes/gone.obj': expected an existing file" in _problems(missing, meshes="resolve")


# --- files and bytes ------------------------------------------------------------------------


def test_a_directory_is_not_a_file_and_a_missing_path_does_not_exist(tmp_path):
    with pytest.raises(ObjectFormatError, match="got a path that is not a file"):
        validate_urdf(tmp_path)
    with pytest.raises(ObjectFormatError, match="got a path that does not exist"):
        validate_urdf(tmp_path / "nope.urdf")


@pytest.mark.parametrize("data, message", [
    (b"", "does not parse"),
    (b"\xff\xfe\x00<robot name='x'/>", "does not parse"),
    (VALID.encode().replace(b"box", b"b\xe9x", 1), "does not parse"),
    (VALID.encode()[:-20], "does not parse"),
    (b"<mujoco/>", "expected a <robot> root element, got <mujoco>"),
    (b'<!DOCTYPE r [<!ENTITY e SYSTEM "file:///etc/passwd">]><robot name="x">&e;</robot>', "expected no <!DOCTYPE>"),
])
def test_bad_bytes_are_a_format_error(tmp_path, data, message):
    assert message in _problems(_write(tmp_path, data))


# --- MJCF -----------------------------------------------------------------------------------


def test_mjcf_needs_a_mujoco_root_and_finite_numbers(tmp_path):
    good = '<mujoco><worldbody><body name="inf" pos="0 0 1"><geom type="box" size=".1 .1 .1"/></body></worldbody></mujoco>'
    assert validate_mjcf(_write(tmp_path, good, "ok.xml")).tag == "mujoco", "a body named 'inf' is a name"
    bad = good.replace('pos="0 0 1"', 'pos="0 nan 1"').replace('size=".1 .1 .1"', 'size="1e999 .1 .1"')
    with pytest.raises(ObjectFormatError) as err:
        validate_mjcf(_write(tmp_path, bad, "bad.xml"))
    assert "<body name='inf'> pos: expected finite numbers, got '0 nan 1'" in str(err.value)
    assert "size: expected finite numbers, got '1e999 .1 .1'" in str(err.value)
    with pytest.raises(ObjectFormatError, match="expected a <mujoco> root element, got <robot>"):
        validate_mjcf(_write(tmp_path, VALID, "robot.xml"))


# --- the commands ---------------------------------------------------------------------------


TWO_PARENTS = _robot(_link("base"), _link("part_0"), _link("part_1"), _joint("joint_0", "base", "part_0"),
                     _joint("joint_1", "base", "part_1"), _joint("joint_2", "part_0", "part_1"))


def test_verify_stops_a_two_parent_urdf_before_any_engine(tmp_path, capsys):
    path = _write(tmp_path, TWO_PARENTS)
    assert main(["verify", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("siam: error: ")
    assert "link 'part_1': expected at most one parent joint" in err and "'joint_1'" in err and "'joint_2'" in err


def test_simulate_stops_a_two_parent_urdf_and_writes_nothing(tmp_path, capsys):
    path = _write(tmp_path, TWO_PARENTS)
    out = tmp_path / "capture"
    assert main(["simulate", "--urdf", str(path), "--out", str(out), "--width", "160", "--height", "120"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("siam: error: ") and "link 'part_1'" in err and "'joint_2'" in err
    assert not out.exists()


@pytest.mark.parametrize("flag, value", [("--timestep-s", "0"), ("--gravity-s", "-1"), ("--sweep-s", "nan"),
                                         ("--limit-tolerance", "-0.1"), ("--max-speed", "inf")])
def test_verify_names_a_bad_setting(tmp_path, capsys, flag, value):
    path = _write(tmp_path, VALID)
    assert main(["verify", str(path), flag, value]) == 2
    err = capsys.readouterr().err
    assert err.startswith("siam: error: verify: ") and f"{flag}: expected a " in err and "number" in err
    assert f"got {float(value)!r}" in err


def test_verify_config_collects_every_problem():
    with pytest.raises(UnknownNameError) as err:
        VerifyConfig(urdf=None, timestep_s=0.0, gravity_s=-1.0, engines=("mujoco", "gazebo"))
    message = str(err.value)
    assert "3 problems" in message and "--timestep-s: expected a number > 0, got 0.0" in message
    assert "--gravity-s: expected a number > 0, got -1.0" in message and "'gazebo'" in message
    with pytest.raises(InvalidInputError, match="--gravity-s: expected at most 1e\\+07 time steps"):
        VerifyConfig(urdf=None, gravity_s=1e6, timestep_s=1e-3)
    with pytest.raises(InvalidInputError, match="--engines: expected distinct names"):
        VerifyConfig(urdf=None, engines=("mujoco", "mujoco"))


_NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10), st.just(0.0))
_FIELDS = ("gravity_s", "sweep_s", "replay_tolerance_mm", "timestep_s", "limit_tolerance", "reach_tolerance",
           "max_speed", "crop_margin_m")


@settings(derandomize=True, max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.fixed_dictionaries({f: _NUMBERS for f in _FIELDS}),
       engines=st.lists(st.sampled_from(["mujoco", "pybullet", "gazebo", ""]), max_size=3))
def test_fuzzed_verify_settings_give_errors_not_tracebacks(tmp_path, values, engines):
    with pytest.raises(SiamError) as err:
        # No URDF: a valid config fails on the file, an invalid one on the field.
        verify(VerifyConfig(urdf=tmp_path / "absent.urdf", engines=tuple(engines), **values))
    message = str(err.value)
    for field, value in values.items():
        bad = not math.isfinite(value) or value < 0 or (value == 0 and field in ("gravity_s", "sweep_s", "timestep_s",
                                                                                  "max_speed"))
        if bad:
            assert f"--{field.replace('_', '-')}:" in message
    if not message.startswith("verify:"):
        assert "absent.urdf" in message


# --- engine isolation -----------------------------------------------------------------------

def test_a_crash_in_the_engine_process_is_a_failed_row_naming_the_check():
    rows = run_isolated("mujoco", segfault_in_sweep)
    assert rows == [LOADED, CheckRow("mujoco", "sweep joint_door", False, None, "",
                                     f"engine process died with signal {int(signal.SIGSEGV)} (SIGSEGV)")]
    (row,) = run_isolated("pybullet", abort_on_load)
    assert row == CheckRow("pybullet", "load", False, None, "",
                           f"engine process died with signal {int(signal.SIGABRT)} (SIGABRT)")


def test_a_hung_engine_process_is_killed_and_fails_the_check_it_was_in():
    start = time.monotonic()
    # The limit counts from the moment the child starts the target, so a busy machine's slow
    # interpreter start-up does not eat into it; the child would sleep 600 s.
    rows = run_isolated("mujoco", hang_in_gravity, timeout_s=3.0)
    assert rows == [LOADED, CheckRow("mujoco", "gravity", False, None, "",
                                     "engine process did not finish within 3 s (killed)")]
    assert time.monotonic() - start < 300
    assert run_isolated("mujoco", finish, [LOADED], timeout_s=60.0) == [LOADED]  # a finished one is untouched


def test_an_engine_process_that_does_not_start_in_time_is_killed(monkeypatch):
    monkeypatch.setattr(sys.modules["siam.export.verify"], "STARTUP_LIMIT_S", 0.05)  # no interpreter starts that fast
    rows = run_isolated("mujoco", finish, [LOADED], timeout_s=0.0)
    assert rows == [CheckRow("mujoco", "load", False, None, "", "engine process did not start within 0.05 s (killed)")]


def test_the_engine_process_returns_rows_and_raises_what_it_raised():
    rows = [LOADED, CheckRow("mujoco", "sweep j", False, 12.5, "% range short", "short")]
    assert run_isolated("mujoco", finish, rows) == rows
    with pytest.raises(ObjectFormatError, match="raised in the child"):
        run_isolated("mujoco", raise_format_error)


def test_pybullet_crashing_on_two_parents_is_contained(tmp_path):
    """Past the validator (read as a valid model, then swapped), PyBullet segfaults on the
    file; the crash is a failed load row and this process lives on."""
    path = _write(tmp_path, VALID)
    model = _read_model(path)
    path.write_text(TWO_PARENTS)
    rows = run_isolated("pybullet", _check_engine, "pybullet", model, None, VerifyConfig(urdf=path))
    assert rows == [CheckRow("pybullet", "load", False, None, "",
                             f"engine process died with signal {int(signal.SIGSEGV)} (SIGSEGV)")]


# --- fuzzing --------------------------------------------------------------------------------

_EDITS = st.lists(st.tuples(st.sampled_from(["flip", "insert", "delete", "truncate"]),
                            st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=6)


def _mutate(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for kind, where, byte in edits:
        i = int(where * max(len(out), 1))
        if kind == "flip" and out:
            out[min(i, len(out) - 1)] ^= 1 << (byte % 8)
        elif kind == "insert":
            out[i:i] = bytes([byte])
        elif kind == "delete" and out:
            del out[min(i, len(out) - 1)]
        elif kind == "truncate":
            del out[i:]
    return bytes(out)


@settings(derandomize=True, max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=_EDITS)
def test_fuzzed_urdf_bytes_give_a_tree_or_a_siam_error(tmp_path, edits):
    path = _write(tmp_path, _mutate(VALID.encode(), edits))
    try:
        tree, _ = load_urdf(path)
    except SiamError:
        return
    assert tree.root in tree.links and all(j.child in tree.links for j in tree.joints)


_HOSTILE = st.one_of(st.sampled_from(["", " ", "nan", "-nan", "inf", "-1e999", "1e999", "0", "-1", "0 0 0", "1 2",
                                      "1e308 1e308 1e308", "base", "lid", "hinge", "floating", "../x.obj", "/etc/passwd",
                                      "package://x/y.obj", "1_0", "0x1p3", "\u00e9", "&amp;"]),
                     st.text(max_size=12).map(lambda s: s.replace("&", "&amp;").replace("<", "&lt;")
                                              .replace('"', "&quot;")))
_ATTRIBUTE = re.compile(r'="[^"]*"')


@settings(derandomize=True, max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=st.lists(st.tuples(st.integers(0, 200), _HOSTILE), min_size=1, max_size=4))
def test_fuzzed_attribute_values_give_a_tree_or_a_siam_error(tmp_path, edits):
    """Well-formed files with hostile values: the checks past the XML parser see them."""
    text = VALID
    for index, value in edits:
        spans = [m.span() for m in _ATTRIBUTE.finditer(text)]
        start, end = spans[index % len(spans)]
        text = text[:start] + f'="{value}"' + text[end:]
    path = _write(tmp_path, text)
    try:
        tree, _ = load_urdf(path)
    except SiamError:
        return
    assert tree.root in tree.links and all(j.child in tree.links for j in tree.joints)


MJCF = ('<mujoco><worldbody><body name="base" pos="0 0 0.2"><geom type="box" size=".2 .2 .2"/>'
        '<body name="door" pos="0.2 0 0"><joint name="hinge" type="hinge" axis="0 0 1" range="0 1.5"/>'
        '<geom type="box" size=".01 .2 .2" mass="0.5"/></body></body></worldbody></mujoco>')


@settings(derandomize=True, max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(edits=_EDITS)
def test_fuzzed_mjcf_bytes_give_a_root_or_a_siam_error(tmp_path, edits):
    path = _write(tmp_path, _mutate(MJCF.encode(), edits), "object.xml")
    try:
        root = validate_mjcf(path)
    except SiamError:
        return
    assert root.tag == "mujoco"


def test_package_paths_resolve_in_the_ros_layout(tmp_path):
    """``package://pkg/meshes/x.obj`` from ``pkg/urdf/model.urdf``: the package is a folder above."""
    from pathlib import Path

    import trimesh

    from siam.urdf_io import resolve_relative

    (tmp_path / "pkg" / "urdf").mkdir(parents=True)
    (tmp_path / "pkg" / "meshes").mkdir()
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(tmp_path / "pkg" / "meshes" / "x.obj")
    root = tmp_path / "pkg" / "urdf"
    found = Path(resolve_relative("package://pkg/meshes/x.obj", root))
    assert found.resolve() == (tmp_path / "pkg" / "meshes" / "x.obj").resolve()
    assert not Path(resolve_relative("package://other/meshes/x.obj", root)).exists()
