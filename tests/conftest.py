"""Test-session setup: headless matplotlib and single-threaded numerics.

Set at import time, before any test module imports matplotlib or numpy, so that every test
(and every subprocess a test starts, which inherits the environment) runs headless and
does not oversubscribe the CPU.
"""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")
