"""The runtime of work made of many runs: the same for ``simulate --runs`` and
``track --runs``, and blind to what a run computes (it takes module-level functions and
picklable tasks).

- :mod:`.tasks`: a job's items handed out in batches (:class:`Batcher`), run in this
  process (:func:`run_in_process`), and the errors of the runtime (:class:`SetupError`,
  :class:`Stopped`);
- :mod:`.pool`: worker processes of this machine fed over pipes (:class:`ProcessPool`);
- :mod:`.cluster`: the tasks on a Dask cluster (:func:`run_on_dask`);
- :mod:`.memory`: the memory a process may still allocate, the CPUs it may use;
- :mod:`.signals`: the stop signals as a request to stop (:class:`StopOnSignal`) and in
  workers, workers that end with their parent, the end of multiprocessing's resource
  tracker;
- :mod:`.progress`: a progress bar of the runs done (:class:`TextProgress`).

This layer imports no computing stage of the package. Its face imports nothing (callers
take what they use from the modules), so that a command that only parses its arguments
does not pay for numpy or multiprocessing.
"""
