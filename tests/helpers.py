"""Helpers shared by the test modules: child-process environments, a command run in a child
that reports what it imported, stderr lines, the installed console script, scans of /proc for the processes a command leaves behind, and the
comparison of one quantity computed by two code paths.

Import them as ``from helpers import subprocess_env`` (pytest puts this folder on
``sys.path``, as it does for every test module of a folder without ``__init__.py``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
"""The checkout: the folder that holds ``src/``, ``tests/`` and ``scripts/``."""
SRC = ROOT / "src"
"""The checkout's source folder, put first on a child's ``PYTHONPATH``."""
SAME_QUANTITY_REL = 1e-12
"""Two code paths that compute the same quantity agree to this, relative to the quantity's
scale (its largest magnitude over the compared values, column by column)."""
SAME_QUANTITY_ABS = 1e-12
"""... or to this [SI units of the quantity], for a quantity that is zero up to rounding (its
scale is itself rounding, e.g. a reaction of about 1e-14 N on a symmetric run)."""


def subprocess_env(**extra: str) -> dict[str, str]:
    """The environment of a child interpreter started by a test.

    A copy of this process's environment with the checkout's ``src`` first on
    ``PYTHONPATH`` (absolute, so that a child with another working directory, or a
    machine where gaussopt is also pip-installed, runs the code under test), a headless
    matplotlib backend and single-threaded numerics unless already set.

    Parameters
    ----------
    **extra
        Variables set last, over all of the above (``MPLBACKEND="Agg"`` forces the
        backend even where the caller's environment names another).

    Returns
    -------
    dict of str to str
        The environment, for ``subprocess.run(..., env=...)``.
    """
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("OMP_NUM_THREADS", "1")
    env.update(extra)
    return env


CLI_TIMEOUT_S = 300
"""How long :func:`run_cli` waits for its child [s]."""

_CLI_RUNNER = """
import json, runpy, sys
watched, then = json.loads(sys.argv[1]), sys.argv[2]
sys.argv = ["gaussopt"] + sys.argv[3:]
code = 0
try:
    runpy.run_module("gaussopt", run_name="__main__")
except SystemExit as exc:
    code = exc.code
exec(then)
print(json.dumps({"code": code, "imported": [m for m in watched if m in sys.modules]}))
"""


def run_cli(watched, *args: str, then: str = "") -> dict:
    """Run ``gaussopt ARGS`` in a child interpreter (a fresh ``sys.modules``) through the
    package's ``__main__`` and report what it imported.

    Parameters
    ----------
    watched : sequence of str
        The module names to look for in the child's ``sys.modules``.
    *args : str
        The command line after ``gaussopt``.
    then : str, optional
        Python code the child runs after the command and before it reports (``sys.argv``
        is then the command's, ``gaussopt`` first).

    Returns
    -------
    dict
        ``code``: the command's exit code; ``imported``: the watched modules in the
        child's ``sys.modules``, in the order of ``watched``.
    """
    proc = subprocess.run([sys.executable, "-c", _CLI_RUNNER, json.dumps(list(watched)), then, *args],
                          capture_output=True, text=True, env=subprocess_env(), timeout=CLI_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def stderr_lines(text: str) -> list[str]:
    """The lines of ``text`` that are not blank."""
    return [line for line in text.splitlines() if line.strip()]


def console_script() -> str:
    """The installed ``gaussopt`` script, for a test of the installed command.

    Looked for beside this interpreter first (a venv's ``bin/``, which CI does not put on
    ``PATH``), then on ``PATH``. The calling test is skipped where gaussopt is not
    installed (it runs from the source tree), and fails where it is installed without its
    script.
    """
    beside = Path(sys.executable).parent / "gaussopt"
    exe = str(beside) if beside.exists() else shutil.which("gaussopt")
    if exe is None:
        try:
            metadata.distribution("gaussopt")
        except metadata.PackageNotFoundError:
            pytest.skip("gaussopt runs from the source tree (not installed): no console script")
        pytest.fail("gaussopt is installed but its console script is missing")
    return exe


def _stat_fields(pid_dir: Path) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (state first), or None
    where the process has gone."""
    try:
        return (pid_dir / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _processes() -> dict[int, list[str]]:
    """Every process in /proc with its stat fields (see ``_stat_fields``)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat_fields(entry)
            if fields is not None:
                out[int(entry.name)] = fields
    return out


def process_group(pgid: int) -> list[int]:
    """The processes of process group ``pgid`` (zombies too), from /proc."""
    return [pid for pid, fields in _processes().items() if int(fields[2]) == pgid]


def descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (children, their children, ...), from /proc."""
    parents = {p: int(fields[1]) for p, fields in _processes().items()}
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        out.update(kids)
        todo.extend(kids)
    return out


def alive(pid: int) -> bool:
    """True if ``pid`` runs (a zombie has ended: it waits only to be reaped)."""
    fields = _stat_fields(Path(f"/proc/{pid}"))
    return fields is not None and fields[0] != "Z"


def assert_same_quantity(got, want, err_msg: str = "") -> None:
    """Assert that two code paths gave the same quantity: to :data:`SAME_QUANTITY_REL` of
    its scale, or to :data:`SAME_QUANTITY_ABS` where it is zero up to rounding.

    Parameters
    ----------
    got, want : float or array_like
        The two results, of one shape; a 2-D array is compared column by column (each
        column its own quantity, with its own scale). NaN matches NaN.
    err_msg : str, optional
        Named in the failure message.
    """
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape, (err_msg, got.shape, want.shape)
    finite = np.isfinite(want)
    assert np.array_equal(got[~finite], want[~finite], equal_nan=True), (err_msg, "not finite where the other is")
    mag = np.where(finite, np.abs(want), 0.0)
    scale = mag.max(axis=0, initial=0.0) if mag.ndim else mag
    bound = np.maximum(SAME_QUANTITY_REL * scale, SAME_QUANTITY_ABS)
    with np.errstate(invalid="ignore"):  # inf - inf where both are infinite
        err = np.where(finite, np.abs(got - want), 0.0)
    worst = err.max(axis=0, initial=0.0) if err.ndim else err
    assert np.all(worst <= bound), f"{err_msg}: off by {worst} (bound {bound})"
