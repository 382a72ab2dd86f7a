"""Independent tasks (one benchmark object, one dataset object) run on dask.distributed, resumably.

Each task's outcome is a *record* written atomically into the run's ``objects/`` folder as soon as
the task ends (``<name>.json``, with its arrays in ``<name>.npz``), by this process, so the workers
need not share its file system. A re-run with the same ``key`` (the settings that decide the
results) skips the tasks recorded as done and recomputes the missing and the failed ones; a killed
run loses only the tasks in flight. A task that raises, or whose worker process dies, is a
recorded failure (error, traceback, the task's own output), never the end of the run.

Where tasks run:

* ``workers >= 1`` (no ``scheduler``): a ``LocalCluster`` on 127.0.0.1 with that many worker
  processes of one thread each; nothing listens on any other address and the dashboard is off.
* ``scheduler``: an existing cluster at that address (its workers must see the run folder's
  inputs, e.g. a shared file system).
* ``workers == 0``: in this process, one after another, without dask (a debugger works there).

Every task runs with one torch thread (and one BLAS thread on the workers, dask's default), in
every mode, so a task's result does not depend on where or beside what it ran.
"""

from __future__ import annotations

import collections
import contextlib
import io
import json
import logging
import os
import socket
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from siam.errors import InvalidInputError
from siam.outputs import add_to_marker, replace_file, save_npz, write_json

RECORD_FORMAT = "siam-task-record"
# One thread per worker process: the math libraries' pools and Mesa's llvmpipe renderer would
# otherwise each start a thread per core in every worker, and the workers would fight over them.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "LP_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1"}
SCHEDULER_TIMEOUT_S = 20  # how long --scheduler ADDRESS may take to answer
LOG_TAIL_CHARS = 20_000  # a task's own output kept in its record (the end, where errors are)


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(*args)`` returns a JSON document whose leaves may be numpy arrays."""

    name: str
    """File stem of its record: letters, digits, ``_ - .`` only."""
    fn: Callable[..., dict]
    """A module-level function (workers import it by name)."""
    args: tuple = ()


@dataclass(frozen=True)
class RunSummary:
    """What a run of tasks did: every task's record by name, and the counts of this run."""

    records: dict[str, dict]
    reused: int
    computed: int
    failed: int
    wall_s: float
    startup_s: float | None = None
    """Seconds from asking for the cluster to its workers being ready (None: no dask)."""
    addresses: list[str] = field(default_factory=list)
    """The scheduler's and workers' addresses."""


def default_workers() -> int:
    """Worker processes by default: the machine's cores, at most 8 (each holds a renderer and torch)."""
    return max(1, min(os.cpu_count() or 1, 8))


# --- records ----------------------------------------------------------------------------------


def _split_arrays(doc, arrays: dict[str, np.ndarray], path: str = "a"):
    """``doc`` with every numpy array replaced by ``{"__array__": key}``, the arrays put in ``arrays``."""
    if isinstance(doc, np.ndarray):
        arrays[path] = doc
        return {"__array__": path}
    if isinstance(doc, dict):
        return {k: _split_arrays(v, arrays, f"{path}.{k}") for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return [_split_arrays(v, arrays, f"{path}.{i}") for i, v in enumerate(doc)]
    if isinstance(doc, np.generic):
        return doc.item()
    return doc


def _join_arrays(doc, arrays):
    if isinstance(doc, dict):
        if set(doc) == {"__array__"}:
            return arrays[doc["__array__"]]
        return {k: _join_arrays(v, arrays) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_join_arrays(v, arrays) for v in doc]
    return doc


def save_record(folder: Path, name: str, record: dict) -> None:
    """Write one task's record: its arrays first (``name.npz``), then ``name.json``, which marks it written."""
    arrays: dict[str, np.ndarray] = {}
    doc = _split_arrays(record, arrays)
    if arrays:
        save_npz(folder / f"{name}.npz", arrays)
    else:
        (folder / f"{name}.npz").unlink(missing_ok=True)
    replace_file(folder / f"{name}.json", lambda p: write_json(p, {"format": RECORD_FORMAT, **doc}))
    add_to_marker(folder, "task-records", [f"{name}.json"] + ([f"{name}.npz"] if arrays else []))


def load_record(folder: Path, name: str) -> dict | None:
    """The record of task ``name``, or None when it has none that can be read whole."""
    path = folder / f"{name}.json"
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != RECORD_FORMAT:
            return None
        arrays = {}
        if (folder / f"{name}.npz").is_file():
            with np.load(folder / f"{name}.npz", allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        return _join_arrays(doc, arrays)
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None


# --- running one task ---------------------------------------------------------------------------


def run_task(fn: Callable[..., dict], args: tuple) -> dict:
    """Run ``fn(*args)`` with one torch thread, its output captured: the record body (status ``done``
    with the result, or ``failed`` with the error and its traceback). The same function runs a task
    in this process and on a dask worker."""
    import torch  # imported here: this module stays light for the client

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    log = io.StringIO()
    t0 = time.perf_counter()
    where = f"{socket.gethostname()} pid {os.getpid()}"
    try:
        with contextlib.redirect_stdout(log), contextlib.redirect_stderr(log):
            result = fn(*args)
        return {"status": "done", "result": result, "wall_s": time.perf_counter() - t0, "where": where,
                "log": log.getvalue()[-LOG_TAIL_CHARS:]}
    except Exception as exc:  # a failing task is a recorded failure, never the end of the run
        return {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - t0, "where": where, "log": log.getvalue()[-LOG_TAIL_CHARS:]}
    finally:
        torch.set_num_threads(threads)


def _lost(exc: BaseException) -> dict:
    """The record body of a task that dask could not finish (its worker died, or it was cancelled)."""
    return {"status": "failed", "error": f"{type(exc).__name__}: {exc} (the task's worker process died or was lost)",
            "traceback": "".join(traceback.format_exception(exc)), "wall_s": None, "where": None, "log": ""}


# --- running many -------------------------------------------------------------------------------


def check_names(tasks: list[Task]) -> None:
    """Task names are distinct file stems."""
    names = [t.name for t in tasks]
    bad = [n for n in names if not n or not all(c.isalnum() or c in "_-." for c in n) or n.startswith(".")]
    dup = sorted({n for n in names if names.count(n) > 1})
    if bad or dup:
        raise InvalidInputError(f"tasks: expected distinct names of letters, digits, '_', '-', '.'; "
                                f"got {'bad ' + repr(bad[:5]) if bad else ''}{' repeated ' + repr(dup[:5]) if dup else ''}")


def _finished(folder: Path, tasks: list[Task], key: dict, fresh: bool) -> dict[str, dict]:
    """The records of the tasks already done with these settings; other settings are refused."""
    done, other = {}, []
    for t in tasks:
        rec = None if fresh else load_record(folder, t.name)
        if rec is None:
            continue
        if rec.get("key") != key:
            other.append((t.name, rec.get("key") or {}))
        elif rec.get("status") == "done":
            done[t.name] = rec
    if other:
        name, theirs = other[0]
        differ = sorted(k for k in set(theirs) | set(key) if theirs.get(k) != key.get(k))
        detail = "; ".join(f"{k} (recorded {theirs.get(k)!r}, asked {key.get(k)!r})" for k in differ[:6])
        raise InvalidInputError(f"{folder}: {len(other)} results (e.g. {name}) were made with other settings: {detail}; "
                                "resume with the same settings, use another --out, or --fresh to recompute them all")
    return done


def run_tasks(tasks: list[Task], folder: Path, key: dict, *, workers: int, scheduler: str | None = None,
              desc: str = "tasks", fresh: bool = False, log: Callable[[str], None] = print) -> RunSummary:
    """Run every task not yet done, writing each record into ``folder`` as it ends.

    Args:
        tasks: the whole run's tasks, in the order their records are returned.
        folder: where the records are (created if missing).
        key: JSON settings that decide the results; a record made under another key is refused.
        workers: local worker processes (0: in this process, without dask).
        scheduler: address of an existing dask scheduler (then ``workers`` is not used).
        desc: the progress bar's label.
        fresh: recompute every task, replacing the records there.
        log: where the one-line account of the run goes.

    Returns:
        Every task's record, and what this run did.
    """
    check_names(tasks)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    done = _finished(folder, tasks, key, fresh)
    todo = [t for t in tasks if t.name not in done]
    log(f"{desc}: {len(tasks)} tasks, {len(done)} done in an earlier run (kept), {len(todo)} to compute"
        + (f" on {scheduler}" if scheduler else f" on {workers} local worker processes" if workers else " in this process"))
    t0 = time.perf_counter()
    records, failed = dict(done), 0
    startup, addresses = None, []
    with tqdm(total=len(tasks), initial=len(done), desc=desc, unit="task") as bar:
        bar.set_postfix(failed=0)
        runs = _in_process(todo) if not todo or (workers == 0 and scheduler is None) else None
        with contextlib.ExitStack() as stack:
            if runs is None:
                client, startup, addresses = stack.enter_context(_client(workers, scheduler))
                runs = _on_dask(client, todo)
            for task, body in runs:
                record = {"name": task.name, "key": key, **body}
                save_record(folder, task.name, record)
                records[task.name] = record
                failed += body["status"] != "done"
                bar.set_postfix(failed=failed)
                bar.update(1)
    log(f"{desc}: computed {len(todo)} ({failed} failed), kept {len(done)}, in {time.perf_counter() - t0:.1f} s")
    return RunSummary({t.name: records[t.name] for t in tasks}, len(done), len(todo), failed,
                      time.perf_counter() - t0, startup, addresses)


def _in_process(tasks: list[Task]) -> Iterator[tuple[Task, dict]]:
    for t in tasks:
        yield t, run_task(t.fn, t.args)


RESUBMITS = 2  # a task lost with another task's worker (not its own fault) is sent again this often


def _on_dask(client, tasks: list[Task]) -> Iterator[tuple[Task, dict]]:
    """Run the tasks on the cluster, one per worker thread at a time, and yield each as it ends.

    The tasks are fed from here rather than all submitted at once: the scheduler would otherwise
    place several on one worker (its queuing holds back only large groups of like tasks), and a
    task that kills its worker would take the others down with it. A task whose workers kept dying
    while it ran (``KilledWorker``, after the scheduler's own retries) is a failure; one whose
    finished result was lost with a dying worker, or that was cancelled with it, is submitted again
    (``RESUBMITS`` times) before it counts as failed."""
    from distributed import KilledWorker, as_completed

    waiting = collections.deque((t, 0) for t in tasks)
    futures: dict = {}
    pending = as_completed()

    def feed() -> None:
        slots = max(1, sum(client.nthreads().values()))
        while waiting and len(futures) < slots:
            task, tries = waiting.popleft()
            future = client.submit(run_task, task.fn, task.args, key=f"siam-{task.name}-{os.urandom(4).hex()}",
                                   pure=False)
            futures[future] = (task, tries)
            pending.add(future)

    feed()
    for future in pending:
        task, tries = futures.pop(future)
        try:
            body = future.result()
        except KilledWorker as exc:
            body = _lost(exc)
        except Exception as exc:  # lost or cancelled with a dying worker
            body = None if tries < RESUBMITS else _lost(exc)
            if body is None:
                waiting.appendleft((task, tries + 1))
        future.release()
        feed()
        if body is not None:
            yield task, body


@contextlib.contextmanager
def _client(workers: int, scheduler: str | None):
    """A dask client on a new loopback ``LocalCluster`` (or on ``scheduler``), its start-up time and addresses."""
    import dask
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
        except (OSError, TimeoutError) as exc:
            raise InvalidInputError(f"--scheduler: no dask scheduler answered at {scheduler!r}: {exc}") from exc
        with client:
            yield client, time.perf_counter() - t0, _addresses(client)
        return
    if workers < 1:
        raise InvalidInputError(f"workers: expected >= 1 for a local cluster, got {workers}")
    # Without dask's default MALLOC_TRIM_THRESHOLD_ of 64 KiB: returning memory to the system that
    # eagerly cost a task's image and mesh arrays about 15% more time in page faults.
    spawn_env = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
                 if k != "MALLOC_TRIM_THRESHOLD_"}
    settings = {"distributed.nanny.pre-spawn-environ": spawn_env}
    with dask.config.set(settings), LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=logging.ERROR, env=WORKER_ENV) as cluster, \
            Client(cluster) as client:
        client.wait_for_workers(workers)
        yield client, time.perf_counter() - t0, _addresses(client)


def _addresses(client) -> list[str]:
    info = client.scheduler_info()
    return [info["address"], *sorted(info["workers"])]
