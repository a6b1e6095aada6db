"""Tasks on a Dask cluster (Dask is an optional extra, imported only here, and only when a
scheduler address is given)."""

from __future__ import annotations

import queue
import time
from collections.abc import Callable, Iterator
from typing import Any

from .tasks import Batcher, SetupError, Stopped

MAX_RESUBMITS = 5
"""Times a task whose result was lost with its worker is submitted again."""


def dask_client(address: str) -> Any:
    """A client of the Dask scheduler at ``address`` (``tcp://host:port``).

    Raises
    ------
    SetupError
        (argument ``scheduler``) When dask.distributed is not installed or the scheduler
        cannot be reached.
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise SetupError("a Dask scheduler needs dask.distributed, which is not installed "
                         "(pip install 'gaussopt[dask]')", "scheduler") from None
    # distributed logs its own tracebacks (a closed comm, a failed reconnect) when the
    # scheduler goes away; the ensemble reports that loss in one line of its own
    import logging

    for name in ["distributed", "tornado", *logging.root.manager.loggerDict]:
        if name.split(".")[0] in ("distributed", "tornado"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
    try:
        return Client(address, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SetupError(f"cannot connect to a Dask scheduler ({exc})", "scheduler", address) from None


def dask_workers(client: Any) -> int:
    """Workers the scheduler knows now (0 if it cannot be asked)."""
    try:
        return len(client.nthreads())
    except (OSError, TimeoutError, RuntimeError):
        return 0


SCHEDULER_GRACE = 5.0
"""Seconds the client may stay cut off from its scheduler (reconnecting) before the
scheduler counts as lost."""


class SchedulerWatch:
    """Whether a client's scheduler is gone: the client closed (it gave up reconnecting),
    or cut off from it for longer than :data:`SCHEDULER_GRACE` seconds."""

    def __init__(self, client: Any, grace: float = SCHEDULER_GRACE):
        self.client, self.grace = client, grace
        self.cut_since: float | None = None

    def lost(self) -> bool:
        """True once the scheduler counts as lost."""
        status = str(getattr(self.client, "status", "running"))
        if status in ("closed", "closing", "failed"):
            return True
        if status == "running":
            self.cut_since = None
            return False
        self.cut_since = self.cut_since if self.cut_since is not None else time.monotonic()
        return time.monotonic() - self.cut_since >= self.grace

    def stopped(self, exc: BaseException | None = None) -> Stopped:
        """The stop of a lost scheduler (``scheduler_lost``), naming ``exc`` if given."""
        why = f" ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})" if exc else ""
        return Stopped("scheduler_lost", f"lost the connection to the Dask scheduler{why}")


def _results(fut: Any) -> list[Any] | None:
    """The results of a finished task, or None when they went with a worker that died
    between the task's end and the fetch (the scheduler then runs the task again)."""
    try:
        return fut.result(timeout=10)
    except Exception:  # noqa: BLE001 - lost data, a closed comm, a timeout: wait for the rerun
        return None


class _InFlight:
    """The tasks submitted and not yet collected, and the futures that have finished (put
    in a queue from the client's thread)."""

    def __init__(self, client: Any, run_task: Callable[[Any], list]):
        self.client, self.run_task = client, run_task
        self.finished: queue.SimpleQueue = queue.SimpleQueue()
        self.tasks: dict[Any, Any] = {}
        self.resubmits: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self.tasks)

    def submit(self, task: Any) -> None:
        fut = self.client.submit(self.run_task, task, pure=False)
        self.tasks[fut] = task
        fut.add_done_callback(self.finished.put)

    def done(self, poll: float) -> list[tuple[Any, Any]]:
        """(future, task) of the futures finished within ``poll`` seconds."""
        futures = []
        try:
            futures.append(self.finished.get(timeout=poll))
            while True:
                futures.append(self.finished.get_nowait())
        except queue.Empty:
            pass
        return [(f, self.tasks.pop(f)) for f in futures if f in self.tasks]

    def resubmit(self, fut: Any, task: Any) -> bool:
        """Submit a task again as a new one (the same numbers), rather than wait on a future
        whose loss the client may not have heard of yet; False after :data:`MAX_RESUBMITS`."""
        times = self.resubmits.get(id(task), 0)
        if times >= MAX_RESUBMITS:
            return False
        self.resubmits[id(task)] = times + 1
        self.client.cancel([fut])
        self.submit(task)
        return True

    def cancel(self) -> None:
        if self.tasks:
            self.client.cancel(list(self.tasks))


def run_on_dask(batcher: Batcher, client: Any, run_task: Callable[[Any], list], should_stop: Callable[[], bool],
                worker_timeout: float, poll: float = 0.25) -> Iterator[Any]:
    """The batcher's tasks as tasks of a Dask cluster (``run_task``: a module-level
    function, a task -> its results), at most two per worker in flight; yield the results
    as they come back. A task whose worker dies is run again elsewhere by the scheduler
    (with the same numbers); one that fails, or kills several workers, gets the batcher's
    lost results.

    Raises
    ------
    Stopped
        ``interrupted`` when ``should_stop`` says so; ``no_workers`` after
        ``worker_timeout`` seconds with no worker in the cluster; ``scheduler_lost`` when
        the scheduler is gone (:class:`SchedulerWatch`): the tasks in flight then count as
        not run, not as failed.
    """
    inflight = _InFlight(client, run_task)
    watch = SchedulerWatch(client)
    alone_since = None
    try:
        while batcher or inflight:
            if should_stop():
                raise Stopped("interrupted", "interrupted")
            if watch.lost():
                raise watch.stopped()
            nworkers = dask_workers(client)
            try:
                while batcher and len(inflight) < 2 * max(nworkers, 1):
                    inflight.submit(batcher.next())
            except (OSError, RuntimeError, TimeoutError) as exc:  # a client cut off from its scheduler
                raise watch.stopped(exc) from None
            for fut, task in inflight.done(poll):
                results = _results(fut) if fut.status == "finished" else None
                if results is not None:
                    batcher.seen(results)
                    yield from results
                elif watch.lost():
                    raise watch.stopped()
                elif fut.status in ("error", "cancelled"):
                    exc = fut.exception() if fut.status == "error" else None
                    yield from batcher.failed(task, f"{type(exc).__name__}: {exc}".splitlines()[0] if exc
                                              else "the task was cancelled")
                elif not inflight.resubmit(fut, task):
                    yield from batcher.failed(task, f"its result was lost with its worker {MAX_RESUBMITS + 1} times")
            if nworkers == 0 and inflight:
                alone_since = alone_since if alone_since is not None else time.monotonic()
                if time.monotonic() - alone_since >= worker_timeout:
                    raise Stopped("no_workers", f"the Dask cluster has had no worker for {worker_timeout:g} s")
            else:
                alone_since = None
    finally:
        try:
            inflight.cancel()
        except (OSError, RuntimeError, TimeoutError):  # no scheduler to tell
            pass
