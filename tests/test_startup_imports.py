"""What ``gaussopt simulate`` loads, and the Parquet writer's settings.

A command imports only what it uses: ``simulate --no-plots`` imports no matplotlib; a run
that writes CSV tables imports no ``pyarrow.parquet``; a run whose compiled model is in the
cache needs no ``subprocess``; the shipped problems are found without
``importlib.resources``. Each command runs in a child interpreter (a fresh ``sys.modules``)
through the package's ``__main__`` and reports which of the watched modules it imported.
The reference that the check can fail: a run that writes Parquet tables imports
``pyarrow.parquet``.

The writer's reference: ``pyarrow.parquet``'s writer with the settings the tables are
documented to use (the compression, dictionaries for the integer and flag columns only)
writes the same bytes.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers import run_cli, subprocess_env

from gaussopt.output.tables import PARQUET_COMPRESSION, ParquetStream, arrow_table, write_parquet
from gaussopt.problem import resolve_problem

WATCHED = ("matplotlib", "pyarrow.parquet", "pyarrow.fs", "ssl", "subprocess", "importlib.resources")
TIMEOUT_S = 300

READ_BACK = """
from gaussopt.output.tables import read_table
read_table(sys.argv[sys.argv.index("--out") + 1], "trajectory")
"""


def short_problem(tmp_path: Path) -> Path:
    data = yaml.safe_load(resolve_problem("seed_turn").read_text(encoding="utf-8"))
    data["simulation"]["duration"] = 0.05
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_simulate_no_plots_imports_only_what_it_uses(tmp_path, fmt):
    problem = short_problem(tmp_path)
    args = ["simulate", str(problem), "--no-plots", "--quiet", "--format", fmt]
    run_cli(WATCHED, *args, "--out", str(tmp_path / "warm"))  # the compiled model in the cache
    got = run_cli(WATCHED, *args, "--out", str(tmp_path / "out"))
    assert got["code"] == 0
    parquet = {"pyarrow.parquet", "pyarrow.fs", "ssl"} if fmt == "parquet" else set()  # its writer, and what it imports
    assert set(got["imported"]) <= parquet, got["imported"]
    assert (tmp_path / "out" / f"trajectory.{fmt}").is_file()


def test_the_watch_sees_pyarrow_parquet_when_parquet_is_written(tmp_path):
    problem = short_problem(tmp_path)
    got = run_cli(WATCHED, "simulate", str(problem), "--no-plots", "--quiet", "--format", "parquet",
                  "--out", str(tmp_path / "out"), then=READ_BACK)
    assert got["code"] == 0
    assert "pyarrow.parquet" in got["imported"]


def _columns(rows: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"t": np.arange(rows) * 1e-3, "x": rng.normal(size=rows), "zero": np.zeros(rows),
            "stuck": rng.random(rows) < 0.5, "count": np.arange(rows, dtype=np.int64) % 7}


def _digest(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_write_parquet_writes_the_bytes_of_pyarrow_parquet(tmp_path):
    import pyarrow.parquet as pq

    cols = _columns(20_000, 1)
    write_parquet(tmp_path / "ours.parquet", cols)
    table = arrow_table(cols)
    pq.write_table(table, tmp_path / "ref.parquet", compression=PARQUET_COMPRESSION,
                   use_dictionary=["stuck", "count"])
    assert _digest(tmp_path / "ours.parquet") == _digest(tmp_path / "ref.parquet")  # (a digest: no diff of MBs)


@pytest.mark.parametrize("background", [False, True])
def test_a_parquet_stream_writes_the_bytes_of_pyarrow_parquet(tmp_path, background):
    import pyarrow.parquet as pq

    blocks = [_columns(n, k) for k, n in enumerate((8192, 8192, 1234))]
    stream = ParquetStream(tmp_path / "ours.parquet", background=background)
    for block in blocks:
        stream.append(block)
    stream.close()
    schema = arrow_table(blocks[0]).schema
    with pq.ParquetWriter(tmp_path / "ref.parquet", schema, compression=PARQUET_COMPRESSION,
                          use_dictionary=["stuck", "count"]) as writer:
        for block in blocks:
            writer.write_table(arrow_table(block))
    assert _digest(tmp_path / "ours.parquet") == _digest(tmp_path / "ref.parquet")  # (a digest: no diff of MBs)


def test_a_parquet_stream_refuses_a_block_of_other_types(tmp_path):
    stream = ParquetStream(tmp_path / "t.parquet")
    stream.append({"a": np.zeros(3)})
    with pytest.raises(ValueError, match="schema"):
        stream.append({"a": np.zeros(3, dtype=np.int64)})
    stream.discard()
    assert not (tmp_path / "t.parquet").exists()


GC_RUNNER = """
import gc, json, sys
before = gc.get_stats()[0]["collections"]
if sys.argv[1] == "console":
    sys.argv = ["gaussopt", "--version"]
    from gaussopt.__main__ import console
    try:
        console()
    except SystemExit:
        pass
else:  # the reference: the same modules loaded with the collector on
    import gaussopt.cli
    from gaussopt.cli.main import preload
    preload()
print(json.dumps({"collections": gc.get_stats()[0]["collections"] - before, "enabled": gc.isenabled(),
                  "frozen": gc.get_freeze_count()}))
"""


def _gc_child(mode: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", GC_RUNNER, mode], capture_output=True, text=True,
                          env=subprocess_env(), timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_console_loads_the_library_without_collections_and_then_collects_again():
    got, reference = _gc_child("console"), _gc_child("reference")
    assert reference["collections"] >= 20  # the loading makes enough objects to trigger them
    assert got["collections"] <= 5  # (a few by the parsing after the loading)
    assert got["enabled"] and got["frozen"] > 10_000
    assert reference["frozen"] == 0
