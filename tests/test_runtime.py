"""The runtime on its own: batches, retries of lost work, the pool's two ways of stopping,
the errors that name a parameter, the tables of mixed cells and the memory probe."""

from __future__ import annotations

import math
import multiprocessing
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import pytest

from gaussopt.cli.common import flag_message
from gaussopt.output.tables import cell, write_columns, write_rows
from gaussopt.runtime import tasks
from gaussopt.runtime.memory import available_cpus, memory_available
from gaussopt.runtime.pool import ProcessPool, stop_requested
from gaussopt.runtime.tasks import Batcher, SetupError, Stopped, run_in_process


@dataclass(frozen=True)
class Task:
    items: tuple
    folder: str = ""


@dataclass
class Result:
    item: int
    success: bool = True
    wall_time_s: float = 0.01
    status: str = "completed"


def lost(item, message):
    return Result(item, success=False, status="error: " + message)


def square_all(task: Task) -> list[Result]:
    """A worker's task: one result per item."""
    return [Result(k * k) for k in task.items]


def wait_for_stop(task: Task) -> list[Result]:
    """A task that says it has started (a file per item), runs until the pool asks it to
    stop, then reports itself interrupted."""
    for k in task.items:
        (Path(task.folder) / str(k)).touch()
    t0 = time.monotonic()
    while not stop_requested() and time.monotonic() - t0 < 60:
        time.sleep(0.01)
    return [Result(k, status="interrupted") for k in task.items]


def test_batches_grow_to_the_target_time_and_keep_the_order(monkeypatch):
    monkeypatch.setattr(tasks, "MAX_BATCH", 8)
    b = Batcher(range(40), Task, lost)
    first = b.next()
    assert first.items == (0,)  # one at a time until a run is timed
    b.seen([Result(0, wall_time_s=0.1)])  # 0.25 s / 0.1 s: 2 a batch
    assert b.next().items == (1, 2)
    b.seen([Result(0, wall_time_s=1e-6)])  # fast runs: at most MAX_BATCH
    b.seen([Result(0, wall_time_s=1e-6)])
    assert b.next().items == tuple(range(3, 11))
    b.seen([Result(0, success=False, wall_time_s=100.0)])  # failed runs are not timed
    assert len(b.next().items) == 8


def test_a_lost_task_runs_again_once_then_is_recorded():
    b = Batcher(range(3), Task, lost)
    t = b.next()
    assert b.retry(t, "killed by signal 9") == []  # back in front
    again = b.next()
    assert again.items == t.items
    twice = b.retry(again, "killed by signal 9")
    assert [r.item for r in twice] == [0] and "died twice" in twice[0].status and "signal 9" in twice[0].status
    assert [r.item for r in b.failed(Task((1, 2)), "boom")] == [1, 2]


def test_in_process_stops_on_request_and_drops_an_unfinished_run():
    done = []

    def run(task, should_stop):
        for k in task.items:
            yield Result(k, status="interrupted" if k == 2 else "completed")

    with pytest.raises(Stopped) as stopped:
        for r in run_in_process(Batcher(range(5), Task, lost), run, lambda: False,
                                unfinished=lambda r: r.status == "interrupted"):
            done.append(r.item)
    assert stopped.value.status == "interrupted" and done == [0, 1]
    def slow(task, should_stop):
        for k in task.items:
            yield Result(k, wall_time_s=1.0)  # batches of one

    calls = iter([False, False, True])
    got = [r.item for r in _drain(run_in_process(Batcher(range(5), Task, lost), slow, lambda: next(calls)))]
    assert got == [0, 1]


def _drain(stream):
    out = []
    try:
        for r in stream:
            out.append(r)
    except Stopped:
        pass
    return out


def _no_children():
    t0 = time.monotonic()
    while multiprocessing.active_children() and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    return multiprocessing.active_children() == []


def test_a_pool_gives_every_result_once_and_leaves_no_process():
    pool = ProcessPool(2, square_all)
    try:
        got = sorted(r.item for r in pool.run(Batcher(range(20), Task, lost), lambda: False))
    finally:
        pool.close()
    assert got == [k * k for k in range(20)]
    assert _no_children()


@pytest.mark.parametrize("drain", [False, True])
def test_a_pool_stops_at_once_or_drains(drain, tmp_path):
    """A stop once both workers run a task: without draining, the work ends at once (the
    busy workers are terminated on close); draining, the workers are told through the
    event and what they were running comes back (as interrupted), the rest is not started."""
    pool = ProcessPool(2, wait_for_stop, drain=drain, prefetch=1)
    t0 = time.monotonic()

    def both_started() -> bool:
        return len(list(tmp_path.iterdir())) >= 2 or time.monotonic() - t0 > 120

    try:
        stream = pool.run(Batcher(range(6), partial(Task, folder=str(tmp_path)), lost), both_started)
        got = _drain(stream)
    finally:
        pool.close()
    if drain:
        assert sorted(r.item for r in got) == [0, 1] and all(r.status == "interrupted" for r in got)
    else:
        assert got == []
    assert _no_children()


def test_errors_name_the_parameter_and_the_command_line_the_flag():
    exc = SetupError("expected a positive number of seconds, got 0", "worker_timeout")
    assert str(exc) == "worker_timeout: expected a positive number of seconds, got 0"
    assert flag_message(exc) == "--worker-timeout: expected a positive number of seconds, got 0"
    exc = SetupError("at most 3 runs fit here", "runs", 10)
    assert str(exc) == "runs 10: at most 3 runs fit here" and flag_message(exc) == "--runs 10: at most 3 runs fit here"
    assert flag_message(SetupError("no argument")) == "no argument"
    assert flag_message(ValueError("plain")) == "plain"


def test_tables_of_mixed_cells(tmp_path):
    assert [cell(v) for v in (True, 3, "ok", 0.1, math.nan, 1e300)] == ["1", "3", "ok", "0.10000000000000001",
                                                                        "nan", "1.0000000000000001e+300"]
    p = write_rows(tmp_path / "a.csv", ["run", "status", "x"], [[0, "completed", 0.5], [1, "a,b", -0.0]])
    assert p.read_text() == 'run,status,x\n0,completed,0.5\n1,"a,b",-0\n'
    q = write_columns(tmp_path / "b.csv", {"run": [0, 1], "status": ["completed", "a,b"], "x": [0.5, -0.0]})
    assert q.read_bytes() == p.read_bytes()
    assert not [f for f in tmp_path.iterdir() if f.name.startswith(".")]


def test_memory_and_cpus():
    have = memory_available()
    assert have > 0 and (math.isinf(have) or have < 2**60)
    assert available_cpus() >= 1


def ignore_the_stop(task: Task) -> list[Result]:
    """A task that says it has started and then runs for a minute without polling the stop
    (as a C compiler or a long factorisation would)."""
    for k in task.items:
        (Path(task.folder) / str(k)).touch()
    time.sleep(60)
    return [Result(k) for k in task.items]


def test_a_draining_pool_stops_within_its_deadline_when_the_work_does_not_poll(tmp_path, monkeypatch):
    from gaussopt.runtime import pool as pool_mod

    monkeypatch.setattr(pool_mod, "DRAIN_SECONDS", 1.0)
    pool = ProcessPool(2, ignore_the_stop, drain=True, prefetch=1)
    t0 = time.monotonic()
    asked = []

    def both_started() -> bool:
        if len(list(tmp_path.iterdir())) >= 2 or time.monotonic() - t0 > 120:
            asked.append(time.monotonic())
            return True
        return False

    try:
        stream = pool.run(Batcher(range(6), partial(Task, folder=str(tmp_path)), lost), both_started)
        with pytest.raises(Stopped) as stop:
            list(stream)
        t_stop = time.monotonic()
    finally:
        pool.close()
    assert stop.value.status == "interrupted"
    assert asked and 1.0 <= t_stop - asked[0] < 5.0  # the deadline, not the task's minute
    assert _no_children()
