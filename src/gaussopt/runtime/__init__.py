"""The runtime of work made of many runs: the same for ``simulate --runs`` and
``track --runs``, and blind to what a run computes (it takes module-level functions and
picklable tasks).

- :mod:`.tasks`: a job's items handed out in batches (:class:`Batcher`), run in this
  process (:func:`run_in_process`), and the errors of the runtime (:class:`SetupError`,
  :class:`Stopped`);
- :mod:`.pool`: worker processes of this machine fed over pipes (:class:`ProcessPool`);
- :mod:`.cluster`: the tasks on a Dask cluster (:func:`run_on_dask`);
- :mod:`.memory`: the memory a process may still allocate, the CPUs it may use;
- :mod:`.signals`: the stop signals in workers, workers that end with their parent, the
  end of multiprocessing's resource tracker;
- :mod:`.progress`: a progress bar of the runs done (:class:`TextProgress`).

This layer imports no computing stage of the package.
"""

from .cluster import dask_client, dask_workers, run_on_dask
from .memory import available_cpus, memory_available
from .pool import ProcessPool, stop_requested
from .progress import TextProgress
from .signals import STOP_SIGNALS, signals_blocked, stop_resource_tracker
from .tasks import Batcher, SetupError, Stopped, run_in_process

__all__ = [
    "STOP_SIGNALS",
    "Batcher",
    "ProcessPool",
    "SetupError",
    "Stopped",
    "TextProgress",
    "available_cpus",
    "dask_client",
    "dask_workers",
    "memory_available",
    "run_in_process",
    "run_on_dask",
    "signals_blocked",
    "stop_requested",
    "stop_resource_tracker",
]
