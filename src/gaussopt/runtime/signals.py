"""Signals and the processes a pool leaves behind: SIGINT and SIGTERM turned into a request
to stop (:class:`StopOnSignal`), held back while a worker starts, a worker's own handling of
them, a worker that ends with its parent, and the end of multiprocessing's resource
tracker."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that ask a command to stop."""


_IN_PLACE = threading.Event()
"""Set once a command's complete result is in place (see :func:`mark_result_in_place`)."""


def mark_result_in_place() -> None:
    """Record that this command's complete result is in place: from now on SIGINT and
    SIGTERM are ignored (:class:`StopOnSignal` does not note them, and the command's exit
    code is that of its result), since the result can no longer be made incomplete."""
    _IN_PLACE.set()


def result_in_place() -> bool:
    """Whether :func:`mark_result_in_place` was called since :func:`forget_result`."""
    return _IN_PLACE.is_set()


def forget_result() -> None:
    """Start a new command: no result of it is in place yet."""
    _IN_PLACE.clear()


class StopOnSignal:
    """While active (in the main thread), SIGINT and SIGTERM ask the work to stop instead of
    raising where they land: the instance, called, says whether one came (the form of a
    ``should_stop`` poll), and ``signum`` is the first; a second signal raises
    KeyboardInterrupt at once. The handlers before are restored on exit."""

    def __init__(self):
        self.flag = False
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __call__(self) -> bool:
        return self.flag

    def _handler(self, signum, frame):  # noqa: ARG002
        if result_in_place():  # the complete result is in place: nothing to stop
            return
        if self.flag:  # a second signal: stop at once
            raise KeyboardInterrupt
        self.flag = True
        self.signum = signum

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
        return False


@contextlib.contextmanager
def signals_blocked() -> Iterator[None]:
    """SIGINT and SIGTERM held back (pending, not lost) in this thread while inside."""
    if not hasattr(signal, "pthread_sigmask"):  # not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """The processes started while inside begin with SIGINT ignored, so that a Ctrl-C to
    the process group while a new interpreter starts (its ``site`` import, the unpickling
    of its task) neither kills it with ``Fatal Python error`` nor prints a traceback: the
    parent handles the Ctrl-C and ends its workers. (A spawned child's signal mask is
    cleared by multiprocessing, but an ignored signal stays ignored through ``exec`` and
    an interpreter that starts with SIGINT ignored leaves it so.)

    For this process nothing is lost: SIGINT and SIGTERM are blocked while inside (one that
    comes is delivered when the block ends), and one pending before SIGINT is set to
    ignored is raised again at the end. Outside the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    pending = signal.SIGINT in signal.sigpending()  # ignoring it would discard it
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        if pending:
            signal.raise_signal(signal.SIGINT)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM noted while inside, and delivered to the handlers before when the
    block ends (a few renames that must not be cut halfway). Unlike
    :func:`signals_blocked`, this holds for the whole process: a signal the kernel hands
    to another thread still runs its Python handler in the main thread, which here only
    notes it. Outside the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    old = {sig: signal.signal(sig, lambda signum, frame: came.append(signum)) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if came:
            signal.raise_signal(came[0])


def worker_signals(terminate: bool = True) -> None:
    """A worker's handling of the stop signals: SIGINT is ignored (Ctrl-C reaches the whole
    process group; the parent decides what stops); SIGTERM ends the worker at once
    (``terminate``) or is ignored too (the parent then tells the worker through an event).
    Unblocks both, in case the worker was started with them blocked (it starts with SIGINT
    ignored: :func:`children_ignore_sigint`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL if terminate else signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def die_with_parent(parent: int) -> None:
    """Make this worker end when its parent process does, however the parent ends (on
    Linux: the parent-death signal), so that no worker outlives a killed command."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent ended before the signal was armed
        os._exit(0)


def stop_resource_tracker() -> None:
    """End and reap the process that ``spawn`` starts beside its workers (multiprocessing's
    resource tracker), which would otherwise outlive the command by a moment and be left for
    init to reap; the next spawn starts it again. (Its ``_stop`` is private API: where it is
    missing, the tracker ends by itself when this process does.)"""
    import multiprocessing.resource_tracker as tracker

    stop = getattr(getattr(tracker, "_resource_tracker", None), "_stop", None)
    if stop is not None:
        with contextlib.suppress(Exception):
            stop()
