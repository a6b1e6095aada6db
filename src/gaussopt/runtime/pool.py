"""Worker processes of this machine, fed tasks over pipes.

Each worker is a fresh interpreter (``spawn``: CasADi objects and threads do not survive a
fork) that calls the pool's ``run_task`` on each task it receives and sends back the list of
results. A worker ends with its parent however the parent ends, and :meth:`ProcessPool.close`
ends and reaps every worker and multiprocessing's resource tracker, so that nothing of a
pool outlives the command.
"""

from __future__ import annotations

import gc
import multiprocessing
import multiprocessing.connection
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from .signals import children_ignore_sigint, die_with_parent, stop_resource_tracker, worker_signals
from .tasks import Batcher, Stopped

DRAIN_SECONDS = 5.0
"""A pool that drains waits this long [s] after a stop for its busy workers to send back
what they were running; then it stops without them (they are terminated on close): work
that does not poll the stop (a C compiler, a long factorisation) cannot hold the stop."""

_STOP: list = []
"""In a worker of a pool that drains: the pool's stop event."""


def stop_requested() -> bool:
    """In a worker of a pool that drains (``ProcessPool(drain=True)``): whether the parent
    has asked the work to stop (a run polls this and ends as interrupted). False elsewhere."""
    return bool(_STOP) and _STOP[0].is_set()


def _worker_main(conn, parent: int, run_task: Callable[[Any], list], stop_event) -> None:
    """A worker process: receives ``(setup, setup_args)`` first and calls
    ``setup(*setup_args)`` (unless None), then runs the tasks it receives and sends back
    their results, until it receives None or its pipe closes. A task received once the
    pool's stop event is set is not run (its results are an empty list)."""
    worker_signals(terminate=stop_event is None)
    die_with_parent(parent)
    if stop_event is not None:
        _STOP[:] = [stop_event]
    try:
        setup, setup_args = conn.recv()
    except (EOFError, OSError):
        return
    if setup is not None:
        setup(*setup_args)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            conn.send([] if stop_requested() else run_task(task))
        except (BrokenPipeError, OSError):
            return


@dataclass
class _Worker:
    proc: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    tasks: deque = field(default_factory=deque)


class ProcessPool:
    """Worker processes of this machine, each fed tasks over its own pipe, ``prefetch`` at a
    time so that it never waits for the next one.

    A worker that dies (a crash, the kernel's out-of-memory killer) loses its tasks: a new
    worker takes its place and their items are run again (an item lost twice gets the
    batcher's lost result); workers that keep dying stop the work (``workers_failed``).

    Parameters
    ----------
    workers : the number of processes.
    run_task : a module-level function (it is pickled by name): a task -> the list of its
        results.
    setup : a module-level function called once in each worker with ``setup_args`` (sent
        to each worker over its pipe once it runs), before its first task.
    drain : how a stop is obeyed. False: the workers still busy are terminated and their
        tasks' results are not waited for; SIGTERM ends a worker at once. True: the workers
        are told through an event (:func:`stop_requested`), which their runs poll, and
        what they send back is still collected; they ignore SIGTERM.
    prefetch : tasks in flight per worker.
    name : the workers' process name.
    """

    def __init__(self, workers: int, run_task: Callable[[Any], list], setup: Callable[..., None] | None = None,
                 setup_args: tuple = (), drain: bool = False, prefetch: int = 2, name: str = "gaussopt-worker"):
        self.ctx = multiprocessing.get_context("spawn")
        self.run_task, self.setup, self.setup_args = run_task, setup, setup_args
        self.prefetch, self.name = prefetch, name
        with children_ignore_sigint():  # an Event starts multiprocessing's resource tracker
            self.stop_event = self.ctx.Event() if drain else None
        self.stop_at: float | None = None
        self.batcher: Batcher | None = None
        self.workers: list[_Worker] = []
        try:
            for _ in range(workers):
                self.workers.append(self._start())
            for w in self.workers:  # all started first: they import at the same time
                self._set_up(w)
        except BaseException:  # a second signal while starting: none is left behind
            self.close()
            raise

    def _start(self) -> _Worker:
        """A new worker, started with SIGINT ignored (a short write: the set-up goes over the
        pipe after, see :meth:`_set_up`), so that a Ctrl-C before it has set its own
        handling prints nothing in it; this process still gets it
        (:func:`~gaussopt.runtime.signals.children_ignore_sigint`)."""
        parent, child = self.ctx.Pipe(duplex=True)
        args = (child, os.getpid(), self.run_task, self.stop_event)
        proc = self.ctx.Process(target=_worker_main, args=args, daemon=True, name=self.name)
        with children_ignore_sigint():
            proc.start()
        child.close()
        return _Worker(proc, parent)

    def _set_up(self, w: _Worker) -> None:
        """Send a started worker its set-up (it waits until the worker reads it)."""
        try:
            w.conn.send((self.setup, self.setup_args))
        except (OSError, ValueError):  # it died: seen as such by run
            pass

    def _feed(self, w: _Worker, batcher: Batcher) -> None:
        while batcher and len(w.tasks) < self.prefetch and w.proc.is_alive():
            task = batcher.next()
            w.tasks.append(task)  # (a worker that has just died gets it back: _replace)
            try:
                w.conn.send(task)
            except (OSError, ValueError):
                return

    def _asked_to_stop(self, batcher: Batcher) -> None:
        """A stop: raise at once, or (draining) tell the workers and hand out nothing more."""
        if self.stop_event is None:
            raise Stopped("interrupted", "interrupted")
        self.stop_event.set()
        self.stop_at = time.monotonic()
        batcher.clear()

    def run(self, batcher: Batcher, should_stop: Callable[[], bool]) -> Iterator[Any]:
        """Run the batcher's tasks; yield the results as they come back.

        Raises
        ------
        Stopped
            ``interrupted`` when ``should_stop`` says so (draining: once the workers have
            sent back what they were running, or after :data:`DRAIN_SECONDS`, or when a
            worker dies meanwhile), ``workers_failed`` when they keep dying.
        """
        self.batcher = batcher
        deaths = 0  # since the last task came back
        while batcher or any(w.tasks for w in self.workers):
            for w in self.workers:
                self._feed(w, batcher)
            watch = [w.conn for w in self.workers if w.tasks] + [w.proc.sentinel for w in self.workers]
            ready = multiprocessing.connection.wait(watch, 0.1)
            if should_stop() and not (self.stop_event is not None and self.stop_event.is_set()):
                self._asked_to_stop(batcher)
            if self.stop_at is not None and time.monotonic() - self.stop_at > DRAIN_SECONDS:
                raise Stopped("interrupted", "interrupted")
            for k, w in enumerate(list(self.workers)):
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                results = None
                if w.tasks:
                    try:
                        results = w.conn.recv() if w.conn.poll() else None
                    except (EOFError, OSError):
                        results = None
                if results is not None:
                    deaths = 0
                    w.tasks.popleft()
                    batcher.seen(results)
                    yield from results
                elif w.proc.sentinel in ready or not w.proc.is_alive():
                    deaths += 1
                    how = yield from self._replace(k, w, should_stop)
                    if deaths > 2 * len(self.workers):
                        raise Stopped("workers_failed", f"the worker processes keep dying ({how})")
        if self.stop_event is not None and self.stop_event.is_set():
            raise Stopped("interrupted", "interrupted")

    def _replace(self, k: int, w: _Worker, should_stop: Callable[[], bool]) -> Iterator[Any]:
        """A worker died: its tasks' items are run again (or, lost twice, get their lost
        results), and a new worker takes its place. Returns how it died."""
        w.proc.join(1.0)
        if self.stop_at is not None:  # stopping: nothing is run again, no worker started
            raise Stopped("interrupted", "interrupted")
        code = w.proc.exitcode
        if code is not None and code < 0 and -code in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            time.sleep(0.2)  # a signal to the whole group reaches the parent too
            if should_stop():
                raise Stopped("interrupted", "interrupted")
        how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
        for task in w.tasks:
            yield from self.batcher.retry(task, how)
        w.tasks.clear()
        w.conn.close()
        self.workers[k] = self._start()
        self._set_up(self.workers[k])
        return how

    def close(self) -> None:
        """End and reap every worker (idle ones are told to stop, busy ones terminated),
        then multiprocessing's resource tracker."""
        for w in self.workers:
            if w.tasks:
                w.proc.terminate()
            else:
                try:
                    w.conn.send(None)
                except (OSError, ValueError):
                    w.proc.terminate()
        for w in self.workers:
            w.proc.join(2.0)
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join()
            w.conn.close()
        self.workers = []
        if self.stop_event is not None:  # its semaphore is the tracker's until freed
            self.stop_event = None
            gc.collect()
        stop_resource_tracker()
