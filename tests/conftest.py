"""Test-session setup: headless matplotlib and single-threaded numerics.

Set at import time, before any test module imports matplotlib or numpy, so that every test
(and every subprocess a test starts, which inherits the environment) runs headless and
does not oversubscribe the CPU.

The helpers the test modules share (the environment of a child interpreter, the scans of
/proc, the comparison of one quantity from two code paths) are in ``helpers.py``; the
tests marked ``slow`` (see pyproject.toml) are left out by ``pytest -m "not slow"``.
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")
