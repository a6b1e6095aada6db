"""One IPOPT solve of a fit in a forked child process, so that the parent can stop it within
a second, even inside a long factorisation, and bound its memory.

The child ignores SIGINT and SIGTERM; the parent polls its ``should_stop`` every
:data:`POLL_S`. When it says stop, the parent raises a flag that the child's iteration
callback reads (IPOPT then ends at its next iteration, with User_Requested_Stop); if the
child has not answered :data:`GRACE_S` later (it is inside a factorisation), the parent
kills it and keeps the last iterate that the callback wrote into memory shared with the
parent. The child's address space is limited (``RLIMIT_AS``) to what it holds when it
starts plus ``memory_limit``: a factorisation that would grow beyond ends the solve with an
error instead of taking the machine's memory.
"""

from __future__ import annotations

import mmap
import os
import pickle
import select
import signal
import time
from typing import Any, Callable

import numpy as np

POLL_S = 0.05
"""[s] between two looks of the parent at ``should_stop`` and at the child's answer."""
GRACE_S = 0.5
"""[s] the parent waits for the child to stop at its next iteration before it kills it."""


class SharedIterate:
    """The last iterate of a solve, in memory shared by the parent and a forked child, and
    the parent's stop flag."""

    def __init__(self, nx: int):
        self.nx = int(nx)
        self._buf = mmap.mmap(-1, 8 * (self.nx + 2))
        self.array = np.frombuffer(self._buf, dtype=float)
        self.array[:] = 0.0

    @property
    def stop_requested(self) -> bool:
        return self.array[self.nx] == 1.0

    def request_stop(self) -> None:
        self.array[self.nx] = 1.0

    def put(self, x: np.ndarray) -> None:
        """Store the iterate ``x`` (nx,) and count it."""
        self.array[: self.nx] = x
        self.array[self.nx + 1] += 1.0

    @property
    def count(self) -> int:
        """Iterates stored so far."""
        return int(self.array[self.nx + 1])

    def last(self) -> np.ndarray | None:
        """The last iterate stored, or None."""
        return self.array[: self.nx].copy() if self.count else None


def _read_all(fd: int) -> bytes:
    chunks = []
    while True:
        data = os.read(fd, 1 << 20)
        if not data:
            return b"".join(chunks)
        chunks.append(data)


def _address_space() -> float:
    """Bytes of address space this process holds now (0 if unknown)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return float(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return 0.0


def solve_in_child(solve: Callable[[], dict[str, Any]], shared: SharedIterate,
                   should_stop: Callable[[], bool] | None, memory_limit: float | None = None) -> dict[str, Any]:
    """Run ``solve()`` (which returns a picklable dict) in a forked child and return its
    dict; ``{"killed": True, "x": last iterate or None}`` when the child was killed after a
    stop request, ``{"error": text}`` when it failed (an exception, or out of memory)."""
    rfd, wfd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        code = 0
        try:
            os.close(rfd)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            if memory_limit is not None:
                import resource

                limit = int(_address_space() + memory_limit)
                soft, hard = resource.getrlimit(resource.RLIMIT_AS)
                if hard == resource.RLIM_INFINITY or limit < hard:
                    if soft == resource.RLIM_INFINITY or limit < soft:
                        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
            try:
                payload = pickle.dumps(solve())
            except BaseException as exc:  # noqa: BLE001 - reported to the parent, one line
                payload = pickle.dumps({"error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"})
            with os.fdopen(wfd, "wb") as fh:
                fh.write(payload)
        except BaseException:  # noqa: BLE001 - the child must end here, whatever happens
            code = 1
        finally:
            os._exit(code)
    os.close(wfd)
    asked = None
    try:
        while True:
            ready, _, _ = select.select([rfd], [], [], POLL_S)
            if ready:
                data = _read_all(rfd)
                os.waitpid(pid, 0)
                return pickle.loads(data) if data else {"error": "the solve's process ended without an answer"}
            if asked is None and should_stop is not None and should_stop():
                shared.request_stop()
                asked = time.monotonic()
            if asked is not None and time.monotonic() - asked > GRACE_S:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return {"killed": True, "x": shared.last()}
    except BaseException:
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except OSError:
            pass
        raise
    finally:
        os.close(rfd)
