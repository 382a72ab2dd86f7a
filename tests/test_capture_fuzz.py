"""Property-based fuzzing of the capture reader: byte flips, insertions, deletions and
truncations of any capture file give a ``SiamError`` naming the problem (or a valid capture),
never another exception."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from siam.capture import read_capture, write_capture
from siam.errors import SiamError
from siam.outputs import write_atomically
from test_capture import synthetic_capture

FILES = ["capture.json", "ee_trajectory.csv", "pre/depth.png", "post/rgb.png", "views/000_depth.png"]


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("fuzz") / "cap"
    write_atomically(folder, lambda f: write_capture(synthetic_capture(), f), "capture")
    return folder


edits = st.lists(st.tuples(st.sampled_from(["flip", "insert", "delete", "truncate"]),
                           st.floats(0, 1, allow_nan=False), st.integers(0, 255)), min_size=1, max_size=4)


def _mutate(data: bytes, ops) -> bytes:
    for op, where, byte in ops:
        i = int(where * max(0, len(data) - 1))
        if op == "flip" and data:
            data = data[:i] + bytes([data[i] ^ (byte or 1)]) + data[i + 1:]
        elif op == "insert":
            data = data[:i] + bytes([byte]) + data[i:]
        elif op == "delete" and data:
            data = data[:i] + data[i + 1:]
        elif op == "truncate":
            data = data[:i]
    return data


@settings(derandomize=True, max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(FILES), ops=edits)
def test_mutated_capture_reads_or_raises_siam_error(pristine, name, ops):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "cap"
        shutil.copytree(pristine, folder)
        path = folder / name
        path.write_bytes(_mutate(path.read_bytes(), ops))
        try:
            read_capture(folder, with_labels=False)
        except SiamError as exc:
            assert str(exc)


@settings(derandomize=True, max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=st.one_of(st.none(), st.booleans(), st.integers(-2**70, 2**70), st.floats(), st.text(max_size=8),
                       st.lists(st.floats(), max_size=5), st.dictionaries(st.text(max_size=3), st.integers(), max_size=3)),
       field=st.sampled_from(["intrinsics", "depth_scale_m", "frames", "grasp", "robot", "moved", "trajectory",
                              "format_version"]))
def test_any_json_value_in_any_field_reads_or_raises_siam_error(pristine, field, value):
    import json

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "cap"
        shutil.copytree(pristine, folder)
        doc = json.loads((folder / "capture.json").read_text())
        doc[field] = value
        (folder / "capture.json").write_text(json.dumps(doc))
        try:
            read_capture(folder)
        except SiamError as exc:
            assert str(exc)
