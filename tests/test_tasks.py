"""Tasks on dask.distributed (siam.tasks), and the benchmark and dataset runs built on them:
records, failures, resuming, a 2-worker loopback cluster against the sequential path."""

from __future__ import annotations

import json
import os
import sys
import time

import cloudpickle
import dask
import distributed  # noqa: F401  (its configuration defaults, before dask.config.set below)
import numpy as np
import pytest

from siam.errors import InvalidInputError
from siam.tasks import Task, load_record, run_tasks, save_record

# The workers cannot import this test module: its functions travel by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def _square(x: int) -> dict:
    print(f"squaring {x}")
    return {"x": x, "y": np.arange(x) ** 2}


def _fails(x: int) -> dict:
    print("about to fail")
    raise ValueError(f"bad {x}")


def _dies(x: int) -> dict:
    os._exit(3)


def test_a_record_keeps_its_arrays_and_a_torn_one_is_none(tmp_path):
    save_record(tmp_path, "a", {"status": "done", "result": {"m": np.eye(3, dtype=bool), "n": [np.int64(4), "s"]}})
    rec = load_record(tmp_path, "a")
    assert rec["result"]["m"].dtype == bool and np.array_equal(rec["result"]["m"], np.eye(3))
    assert rec["result"]["n"] == [4, "s"]
    (tmp_path / "b.json").write_text('{"format": "siam-task-record", "status": ')
    assert load_record(tmp_path, "b") is None and load_record(tmp_path, "missing") is None
    assert not list(tmp_path.glob(".*partial"))


def test_failures_are_recorded_and_only_they_and_the_missing_are_recomputed(tmp_path):
    lines = []
    tasks = [Task("t1", _square, (3,)), Task("t2", _fails, (2,)), Task("t3", _square, (4,))]
    run = run_tasks(tasks, tmp_path, {"k": 1}, workers=0, log=lines.append)
    assert run.computed == 3 and run.failed == 1 and run.reused == 0
    bad = run.records["t2"]
    assert bad["status"] == "failed" and bad["error"] == "ValueError: bad 2" and "about to fail" in bad["log"]
    assert "Traceback" in bad["traceback"] and run.records["t1"]["log"].strip() == "squaring 3"
    (tmp_path / "t3.json").unlink()  # as if the run had been killed while t3 was in flight
    again = run_tasks(tasks, tmp_path, {"k": 1}, workers=0, log=lines.append)
    assert again.reused == 1 and again.computed == 2
    assert "1 done in an earlier run (kept), 2 to compute" in lines[-2]
    assert np.array_equal(again.records["t3"]["result"]["y"], [0, 1, 4, 9])
    with pytest.raises(InvalidInputError, match=r"other settings: k \(recorded 1, asked 2\)"):
        run_tasks(tasks, tmp_path, {"k": 2}, workers=0, log=lines.append)
    assert run_tasks(tasks, tmp_path, {"k": 2}, workers=0, fresh=True, log=lines.append).computed == 3
    with pytest.raises(InvalidInputError, match="repeated"):
        run_tasks([Task("t", _square, (1,)), Task("t", _square, (2,))], tmp_path, {}, workers=0)


def _slow_square(x: int) -> dict:
    time.sleep(0.3)
    return _square(x)


@pytest.mark.parametrize("retries", [0, 1])
def test_a_loopback_cluster_runs_tasks_and_survives_a_dying_worker(tmp_path, retries):
    """A task that kills its worker fails alone: with no retry allowed, any other task it shared a
    worker with would fail too (the scheduler used to place several tasks on one worker)."""
    tasks = [Task("dies", _dies, (0,))] + [Task(f"s{i}", _slow_square, (i,)) for i in range(4)]
    with dask.config.set({"distributed.scheduler.allowed-failures": retries}):
        run = run_tasks(tasks, tmp_path, {}, workers=2, log=lambda line: None)
    assert all(a.startswith("tcp://127.0.0.1:") for a in run.addresses) and len(run.addresses) >= 3
    assert [run.records[f"s{i}"]["result"]["x"] for i in range(4)] == [0, 1, 2, 3]
    dead = run.records["dies"]
    assert dead["status"] == "failed" and "worker process died" in dead["error"]
    assert run.failed == 1 and json.loads((tmp_path / "dies.json").read_text())["status"] == "failed"


TIMES = ("wall_s", "timing_s", "where", "log", "run", "date")


def _without_times(doc):
    if isinstance(doc, dict):
        return {k: _without_times(v) for k, v in doc.items() if k not in TIMES and not k.startswith("time_")}
    if isinstance(doc, list):
        return [_without_times(v) for v in doc]
    if isinstance(doc, np.ndarray):
        return doc.tolist()
    return doc


def _table_without_times(text: str) -> list[str]:
    """The table's lines without its timing section and columns."""
    lines, skip = [], False
    for line in text.splitlines():
        if line.startswith("| **"):
            skip = line.startswith("| **Time")
        if skip:
            continue
        cells = line.split(" | ")
        lines.append(" | ".join(cells[:7] + cells[9:]) if line.startswith("| ") and len(cells) == 10 else line)
    return lines


def test_a_two_worker_bench_equals_the_sequential_one_and_a_resumed_run_an_uninterrupted_one(tmp_path, monkeypatch):
    from dataclasses import replace

    from siam import bench
    from siam.bench import BenchConfig, run_bench

    cfg = BenchConfig(out=tmp_path / "dask", split="box,laptop", per_category=1, grasp="oracle", size="tabletop",
                      robot="fixed", isolation=False, trajectoryless=False, verify=False, workers=2)
    whole = run_bench(cfg)
    assert whole["run"]["computed"] == 2 and whole["run"]["dask_startup_s"] is not None
    assert all(a.startswith("tcp://127.0.0.1:") for a in whole["run"]["addresses"])
    assert {p.name for p in (tmp_path / "dask" / "plots").iterdir()} == \
        {"axis_errors.png", "ap50_per_category.png", "stage_times.png", "attempts.png"}

    # The sequential path, interrupted (as by Ctrl-C) once its first object is done, then resumed.
    real, started = bench._simulation_row, []

    def interrupted(*args):
        if started:
            raise KeyboardInterrupt
        started.append(1)
        return real(*args)

    seq = replace(cfg, out=tmp_path / "seq", workers=0)
    monkeypatch.setattr(bench, "_simulation_row", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_bench(seq)
    monkeypatch.undo()
    kept = sorted(p.name for p in (tmp_path / "seq" / "objects").glob("[!.]*.json"))
    assert len(kept) == 1 and not (tmp_path / "seq" / "summary.json").exists()
    resumed = run_bench(seq)
    assert resumed["run"]["kept_from_earlier_runs"] == 1 and resumed["run"]["computed"] == 1
    assert "1 done in an earlier run (kept), 1 to compute" in (tmp_path / "seq" / "run.log").read_text()

    for name in ("box_1000000", "laptop_1000000"):
        a, b = (load_record(tmp_path / run / "objects", name) for run in ("dask", "seq"))
        assert a["status"] == b["status"] == "done"
        assert _without_times(a["result"]) == _without_times(b["result"])
    assert _without_times(whole) == _without_times(resumed)
    assert _table_without_times((tmp_path / "dask" / "table.md").read_text()) == \
        _table_without_times((tmp_path / "seq" / "table.md").read_text())
    # Other settings in the same folder are refused, naming them; nothing there changes.
    with pytest.raises(InvalidInputError, match="grasp"):
        run_bench(replace(seq, grasp="heuristic"))


def test_tasks_run_on_an_existing_scheduler_given_by_address(tmp_path, monkeypatch):
    from distributed import LocalCluster

    from siam import tasks

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        run = run_tasks([Task("a", _square, (2,)), Task("b", _fails, (1,))], tmp_path, {}, workers=0,
                        scheduler=cluster.scheduler_address, log=lambda line: None)
        assert run.addresses[0] == cluster.scheduler_address
    assert run.records["a"]["result"]["x"] == 2 and run.records["b"]["error"] == "ValueError: bad 1"
    monkeypatch.setattr(tasks, "SCHEDULER_TIMEOUT_S", 1)
    with pytest.raises(InvalidInputError, match="no dask scheduler answered"):
        run_tasks([Task("c", _square, (1,))], tmp_path / "c", {}, workers=0, scheduler="tcp://127.0.0.1:9",
                  log=lambda line: None)


def test_a_model_without_a_movable_joint_is_not_counted_as_produced():
    """A capture in which nothing moved models to a static object: `siam model` succeeds, but it
    is no model of the articulated object, so the benchmark's "model produced" leaves it out."""
    from siam.bench import _simulation_stats

    def row(model):
        return {"success": False, "attempts": 1, "error": None, "wall_s": 1.0, "fraction": None, "model": model}
    rows = [row({"siam": {"movable_joints": 1}}), row({"siam": {"movable_joints": 0}}),
            row({"siam": {"error": "NoMotionError: nothing moved"}}), row({"siam": {}})]
    assert _simulation_stats(rows)["model_rate"] == 0.5
