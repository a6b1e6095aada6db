"""What this machine gives a process: the memory it may still allocate and the CPUs it
may run on."""

from __future__ import annotations

import math
import os


def memory_available() -> float:
    """Bytes [B] this process may still allocate: the least of the memory the system has
    free (``MemAvailable``) and what its address-space limit (``ulimit -v``) leaves (at
    least 0); ``math.inf`` if neither is known."""
    limits = [math.inf]
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    limits.append(float(line.split()[1]) * 1024.0)
                    break
    except OSError:
        pass
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft not in (resource.RLIM_INFINITY, -1):
            with open("/proc/self/statm", encoding="ascii") as fh:
                used = float(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            limits.append(max(float(soft) - used, 0.0))
    except (ImportError, OSError, ValueError):
        pass
    return min(limits)


def available_cpus() -> int:
    """CPUs this process may run on (its affinity where the OS tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
