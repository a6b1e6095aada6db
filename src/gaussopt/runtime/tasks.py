"""Work handed out in batches, and run in this process.

A job is a list of items (for an ensemble: (index, seed) of each run). A
:class:`Batcher` hands them out in index order as tasks, each made of consecutive items by
the caller's ``make`` (any picklable object with the tuple of its items as ``items``), and
sized from the run times measured so far. The executors (:func:`run_in_process`,
:class:`gaussopt.runtime.pool.ProcessPool`, :func:`gaussopt.runtime.cluster.run_on_dask`)
take tasks from it and yield the results the tasks give back; the caller's ``lost`` makes
the result of an item whose worker did not return it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

BATCH_SECONDS = 0.25
"""Target wall time of one batch of runs: short enough to stop quickly and to keep the
workers evenly loaded, long enough to make the cost of sending it negligible."""
MAX_BATCH = 64
"""Most items in one batch."""


class SetupError(RuntimeError):
    """Work that cannot be set up: a bad argument, a backend that is missing or cannot be
    reached. ``argument`` names the parameter at fault (None: none in particular) and
    ``value`` the value to quote with it (None: none); ``reason`` is the message without
    them."""

    def __init__(self, reason: str, argument: str | None = None, value: Any = None):
        where = "" if argument is None else f"{argument}{'' if value is None else f' {value}'}: "
        super().__init__(where + reason)
        self.reason, self.argument, self.value = reason, argument, value


class Stopped(Exception):
    """An executor stopped before the end: ``status`` is ``interrupted`` (asked to stop),
    ``no_workers`` (a cluster without workers) or ``workers_failed`` (worker processes that
    keep dying)."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status


def _timed(result: Any) -> float | None:
    """The wall time [s] of a successful run's result, None for any other."""
    return result.wall_time_s if getattr(result, "success", False) else None


class Batcher:
    """Hands out the items in batches, in order. A batch's size is chosen so that it takes
    about :data:`BATCH_SECONDS` at the median run time seen so far (one item at a time until
    one has been timed), at most :data:`MAX_BATCH` items.

    Parameters
    ----------
    items : the items, in order.
    make : the task of a tuple of consecutive items (its ``items``).
    lost : the result of an item that was not run to its end, with a message saying why.
    timed : the wall time [s] of an item from its result, None to leave it out (default: a
        result's ``wall_time_s`` when its ``success`` is true).
    """

    def __init__(self, items: Iterable[Any], make: Callable[[tuple], Any], lost: Callable[[Any, str], Any],
                 timed: Callable[[Any], float | None] = _timed):
        self.todo = deque(items)
        self.make, self.lost_result, self.timed = make, lost, timed
        self.times: list[float] = []
        self.lost: set[Any] = set()

    def __bool__(self) -> bool:
        return bool(self.todo)

    def clear(self) -> None:
        """Hand out nothing more."""
        self.todo.clear()

    def seen(self, results: list[Any]) -> None:
        """Take note of the results of a task."""
        self.times.extend(t for t in map(self.timed, results) if t is not None)

    def next(self) -> Any:
        """The next task (there must be items left)."""
        size = 1
        if self.times:
            size = int(min(max(BATCH_SECONDS / max(float(np.median(self.times[-200:])), 1e-6), 1), MAX_BATCH))
        return self.make(tuple(self.todo.popleft() for _ in range(min(size, len(self.todo)))))

    def retry(self, task: Any, message: str) -> list[Any]:
        """Take back the items of a task whose worker died, to be run again (first); return
        the results of those lost before, which are not run again (``message``: how the
        worker died)."""
        again = [item for item in task.items if item not in self.lost]
        self.lost.update(again)
        self.todo.extendleft(reversed(again))
        return [self.lost_result(item, f"the worker process died twice running it ({message})")
                for item in task.items if item not in again]

    def failed(self, task: Any, message: str) -> list[Any]:
        """The results of every item of a task that failed as a whole."""
        return [self.lost_result(item, message) for item in task.items]


def run_in_process(batcher: Batcher, run_task: Callable[[Any, Callable[[], bool]], Iterator[Any]],
                   should_stop: Callable[[], bool],
                   unfinished: Callable[[Any], bool] = lambda result: False) -> Iterator[Any]:
    """The tasks one after the other in this process. ``run_task(task, should_stop)`` yields
    the results of a task's items one by one (``should_stop`` is also polled inside them).
    A result for which ``unfinished`` is true (a run stopped half way) ends the work without
    being yielded; so does a second signal (KeyboardInterrupt).

    Raises
    ------
    Stopped
        ``interrupted``, when ``should_stop`` says so.
    """
    while batcher:
        if should_stop():
            raise Stopped("interrupted", "interrupted")
        results = []
        try:
            for result in run_task(batcher.next(), should_stop):
                if unfinished(result):
                    raise Stopped("interrupted", "interrupted")
                results.append(result)
                yield result
        except KeyboardInterrupt:  # a second signal: at once
            raise Stopped("interrupted", "interrupted") from None
        batcher.seen(results)
