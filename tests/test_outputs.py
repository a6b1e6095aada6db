"""Fast outputs: the tables written by pyarrow (CSV in the shortest round-trip form, or
Parquet with the same columns), streamed in the background; decimation that never hides a
peak; the readers of either format; the size estimate; the constraint drift.

References: Python's own float parsing and ``repr`` (shortest round-trip digits), the
same run written in the other format, the full table of the same run, the files' real
sizes, and the residual Function mapped over all rows at once.
"""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gaussopt.cli import main
from gaussopt.output import tables
from gaussopt.output.atomic import format_bytes
from gaussopt.output.tables import (
    TABLE_FORMATS, CsvStream, ParquetStream, read_csv, read_parquet, read_table, table_path, write_csv, write_parquet,
)
from gaussopt.problem import parse_problem, resolve_problem
from gaussopt.problem.specs import OUTPUT_FORMATS
from gaussopt.simulation.result import (
    PEAKS, constraint_drift, estimate_output, rows_written, table_columns,
)

from helpers import assert_same_quantity

SEED_TREE = yaml.safe_load(Path(resolve_problem("seed_turn")).read_text(encoding="utf-8"))
EQ18_REL_TOL = 1e-10
"""eq. 18: Gauss's function at the solution against its closed form in the reactions, an
identity between two computations of the same number (as in test_reactions.py)."""


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _problem_file(tmp_path: Path, name: str = "p", **edits) -> Path:
    tree = copy.deepcopy(SEED_TREE)
    tree["name"] = name
    for key, value in edits.items():
        tree[key] = value
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(tree), encoding="utf-8")
    return path


def _significant_digits(cell: str) -> int:
    """Significant digits of a decimal number's text (sign, point and exponent aside)."""
    mantissa = re.split("[eE]", cell.lstrip("+-"))[0].replace(".", "")
    return max(len(mantissa.strip("0")), 1)


# ---- the CSV cells: full precision, shortest form -------------------------------------------


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=40))
def test_csv_cells_are_the_shortest_text_that_round_trips(values):
    """Every float cell reads back as its double bit for bit (Python's float() is the
    reference parser) and has no more significant digits than Python's repr, which is the
    shortest round-trip form."""
    import tempfile

    arr = np.array(values, dtype=np.float64) + 0.0
    with tempfile.TemporaryDirectory() as d:
        path = write_csv(Path(d) / "v.csv", {"v": arr})
        cells = path.read_text(encoding="utf-8").splitlines()[1:]
    assert len(cells) == len(values)
    for cell, value in zip(cells, arr):
        assert _bits(float(cell)) == _bits(value), (cell, value)
        assert _significant_digits(cell) <= _significant_digits(repr(float(value))), (cell, repr(float(value)))


def test_csv_header_flags_and_special_values(tmp_path):
    path = write_csv(tmp_path / "a.csv", {
        "t": np.array([0.1, np.nan, np.inf, -np.inf, -0.0]),
        "stuck1": np.array([True, False, True, False, True]),
        "n": np.array([2**62 + 1, -1, 0, 7, 8], dtype=np.int64),
    })
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "t,stuck1,n"  # no quotes around the names
    assert [row.split(",")[1] for row in lines[1:]] == ["1", "0", "1", "0", "1"]
    assert lines[1] == "0.1,1,4611686018427387905"
    back = read_csv(path, dtypes={"n": np.int64})
    assert np.isnan(back["t"][1]) and back["t"][2] == np.inf and back["t"][3] == -np.inf
    assert np.signbit(back["t"][4])
    assert back["n"][0] == 2**62 + 1


def test_read_csv_reads_the_old_17_digit_files_exactly(tmp_path):
    """Files written before (``%.17g``) read back as the same doubles."""
    values = np.array([0.1, 1 / 3, 1e-7, -2.5e-300, 5e-324, 1.7976931348623157e308])
    path = tmp_path / "old.csv"
    path.write_text("v\n" + "".join(f"{v:.17g}\n" for v in values), encoding="utf-8")
    np.testing.assert_array_equal(_bits(read_csv(path)["v"]), _bits(values))


# ---- Parquet, streams ------------------------------------------------------------------------


def test_parquet_round_trip_matches_csv(tmp_path):
    rng = np.random.default_rng(3)
    cols = {"t": np.arange(1000) * 1e-3, "x": rng.standard_normal(1000) * 1e-5,
            "stuck1": rng.integers(0, 2, 1000).astype(bool), "k": rng.integers(-5, 5, 1000)}
    a = read_csv(write_csv(tmp_path / "a.csv", cols))
    b = read_parquet(write_parquet(tmp_path / "a.parquet", cols))
    assert list(a) == list(b) == list(cols)
    for name in cols:
        assert a[name].dtype == b[name].dtype == np.float64
        np.testing.assert_array_equal(_bits(a[name]), _bits(b[name]))
    typed = read_parquet(tmp_path / "a.parquet", dtypes={"stuck1": bool, "k": np.int64})
    np.testing.assert_array_equal(typed["stuck1"], cols["stuck1"])
    np.testing.assert_array_equal(typed["k"], cols["k"])


@pytest.mark.parametrize("streamed", [False, True])
def test_parquet_floats_are_written_without_a_dictionary(tmp_path, streamed):
    """Float columns are written plain (no dictionary page), integer and flag columns keep
    their dictionary; the values read back bit for bit either way."""
    import pyarrow.parquet as pq

    rng = np.random.default_rng(11)
    n = 5000
    cols = {"t": np.arange(n) * 1e-3, "x": rng.standard_normal(n), "stuck1": rng.integers(0, 2, n).astype(bool),
            "k": rng.integers(-3, 3, n)}
    path = tmp_path / "d.parquet"
    if streamed:
        stream = tables.ParquetStream(path)
        stream.append({k: v[:1234] for k, v in cols.items()})
        stream.append({k: v[1234:] for k, v in cols.items()})
        stream.close()
    else:
        write_parquet(path, cols)
    meta = pq.ParquetFile(path).metadata
    for g in range(meta.num_row_groups):
        for j, name in enumerate(cols):
            chunk = meta.row_group(g).column(j)
            assert chunk.compression == tables.PARQUET_COMPRESSION.upper()
            assert chunk.has_dictionary_page == (name in ("stuck1", "k")), name
    back = read_parquet(path)
    for name in ("t", "x"):
        np.testing.assert_array_equal(_bits(back[name]), _bits(cols[name]))
    np.testing.assert_array_equal(back["k"], cols["k"])


@pytest.mark.parametrize("fmt", TABLE_FORMATS)
@pytest.mark.parametrize("background", [False, True])
def test_stream_in_blocks_equals_the_whole_table(tmp_path, fmt, background):
    """Blocks of uneven size, written in order by the stream's thread or not, give the table
    the whole-table writer gives (CSV: the same bytes)."""
    rng = np.random.default_rng(7)
    n = 20000
    cols = {"t": np.arange(n) * 1e-3, "a": rng.standard_normal(n), "b": rng.standard_normal(n) * 1e9,
            "flag": (rng.random(n) > 0.5).astype(int)}
    cls = ParquetStream if fmt == "parquet" else CsvStream
    stream = cls(tmp_path / f"s.{fmt}", background=background)
    edges = [0, 1, 2, 5000, 5001, 13000, n]
    for a, b in zip(edges[:-1], edges[1:]):
        stream.append({k: v[a:b] for k, v in cols.items()})
    assert _hidden(tmp_path)  # the temporary file, until it is closed
    assert stream.close() == tmp_path / f"s.{fmt}"
    assert _hidden(tmp_path) == []
    whole = (write_parquet if fmt == "parquet" else write_csv)(tmp_path / f"w.{fmt}", cols)
    if fmt == "csv":
        assert (tmp_path / "s.csv").read_bytes() == whole.read_bytes()
    got, ref = read_table(tmp_path, "s"), tables.read_table_file(whole)
    assert list(got) == list(ref)
    for k in ref:
        np.testing.assert_array_equal(_bits(got[k]), _bits(ref[k]))


def test_stream_rejects_a_block_with_other_columns(tmp_path):
    stream = CsvStream(tmp_path / "s.csv")
    stream.append({"t": [0.0], "x": [1.0]})
    with pytest.raises(ValueError, match="other columns"):
        stream.append({"t": [0.0], "y": [1.0]})
    stream.discard()
    assert list(tmp_path.iterdir()) == []


def test_read_table_finds_either_format_and_the_newer(tmp_path):
    with pytest.raises(FileNotFoundError, match="trajectory.csv"):
        read_table(tmp_path, "trajectory")
    assert table_path(tmp_path, "trajectory") is None
    write_csv(tmp_path / "trajectory.csv", {"t": [0.0, 1.0]})
    assert table_path(tmp_path, "trajectory") == tmp_path / "trajectory.csv"
    import os
    write_parquet(tmp_path / "trajectory.parquet", {"t": [0.0, 1.0, 2.0]})
    os.utime(tmp_path / "trajectory.csv", ns=(1, 1))  # the CSV is the older one
    assert table_path(tmp_path, "trajectory") == tmp_path / "trajectory.parquet"
    assert len(read_table(tmp_path, "trajectory")["t"]) == 3


def test_format_bytes():
    assert [format_bytes(n) for n in (0, 999, 1000, 4_610_000, 98.4e9, 3e15)] == [
        "0 B", "999 B", "1 kB", "4.61 MB", "98.4 GB", "3e+03 TB"]


def test_problem_and_output_formats_agree():
    assert tuple(OUTPUT_FORMATS) == tuple(TABLE_FORMATS)


# ---- runs: the same numbers in either format, decimation --------------------------------------


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """seed_turn, every row, CSV and Parquet."""
    base = tmp_path_factory.mktemp("full")
    for fmt in TABLE_FORMATS:
        assert main(["simulate", "seed_turn", "--out", str(base / fmt), "--no-plots", "--quiet",
                     "--format", fmt]) == 0
    return base


def test_parquet_run_has_the_columns_and_numbers_of_the_csv_run(full_run):
    for name in ("trajectory", "reactions"):
        a = read_csv(full_run / "csv" / f"{name}.csv")
        b = read_parquet(full_run / "parquet" / f"{name}.parquet")
        assert list(a) == list(b)
        for k in a:
            np.testing.assert_array_equal(_bits(a[k]), _bits(b[k]), err_msg=f"{name}.{k}")
    sa = json.loads((full_run / "csv" / "summary.json").read_text())
    sb = json.loads((full_run / "parquet" / "summary.json").read_text())
    assert sa["output"]["format"] == "csv" and sb["output"]["format"] == "parquet"
    assert sa["peaks"] == sb["peaks"] and sa["energy_balance"] == sb["energy_balance"]
    assert not (full_run / "parquet" / "trajectory.csv").exists()


def test_summary_peaks_are_the_tables_peaks(full_run):
    """The peaks summary.json records (kept by the run from every step) agree with the
    maxima of the full tables, to the same-quantity tolerance of two code paths, at the
    same rows."""
    s = json.loads((full_run / "csv" / "summary.json").read_text())
    tr, rc = read_csv(full_run / "csv" / "trajectory.csv"), read_csv(full_run / "csv" / "reactions.csv")
    series = {"R12": np.hypot(rc["R12_x"], rc["R12_y"]), "M12": rc["M12"], "F_lat": rc["F_lat"],
              "i1": tr["i1"], "i2": tr["i2"]}
    assert set(s["peaks"]) == {key for key, _, _ in PEAKS}
    for key, values in series.items():
        k = int(np.argmax(np.abs(values)))
        assert_same_quantity(s["peaks"][key]["value"], abs(values[k]), err_msg=key)
        assert s["peaks"][key]["t"] == tr["t"][k], key


@pytest.mark.slow
@pytest.mark.parametrize("fmt", TABLE_FORMATS)
def test_every_k_keeps_those_rows_and_the_peaks_of_every_step(full_run, tmp_path, fmt):
    """--every 7: rows 0, 7, 14, ... and the last: the states bit for bit those of the full
    run (the same loop), the reactions to the same-quantity tolerance; the peaks, the drift
    and the energy balance still from every step. The R12 peak is at row 19, which the
    table does not keep: decimation would hide it, the summary does not."""
    K = 7
    out = tmp_path / "dec"
    assert main(["simulate", "seed_turn", "--out", str(out), "--no-plots", "--quiet",
                 "--format", fmt, "--every", str(K)]) == 0
    full = {n: read_csv(full_run / "csv" / f"{n}.csv") for n in ("trajectory", "reactions")}
    dec = {n: read_table(out, n) for n in ("trajectory", "reactions")}
    n = len(full["trajectory"]["t"])
    keep = np.union1d(np.arange(0, n, K), [n - 1])
    assert len(keep) == rows_written(n - 1, K)
    for name in dec:
        assert list(dec[name]) == list(full[name])
        for k, v in dec[name].items():
            if name == "trajectory":
                np.testing.assert_array_equal(_bits(v), _bits(full[name][k][keep]), err_msg=f"{name}.{k}")
            else:
                assert_same_quantity(v, full[name][k][keep], err_msg=f"{name}.{k}")
    rc = dec["reactions"]  # and against an independent reference: eq. 18 at every kept row
    assert np.all(np.abs(rc["Z"] - rc["Z_eq18"]) <= EQ18_REL_TOL * np.abs(rc["Z"]) + 1e-300)
    s_full = json.loads((full_run / "csv" / "summary.json").read_text())
    s_dec = json.loads((out / "summary.json").read_text())
    assert set(s_dec["peaks"]) == set(s_full["peaks"])
    for key, peak in s_full["peaks"].items():
        assert s_dec["peaks"][key]["t"] == peak["t"], key
        assert_same_quantity(s_dec["peaks"][key]["value"], peak["value"], err_msg=key)
    assert s_dec["energy_balance"] == s_full["energy_balance"]
    assert s_dec["max_constraint_residual"] == s_full["max_constraint_residual"]
    assert s_dec["rows"] == len(keep) and s_dec["steps"] == n - 1 and s_dec["output"]["every"] == K
    R12 = np.hypot(dec["reactions"]["R12_x"], dec["reactions"]["R12_y"])
    assert R12.max() < s_dec["peaks"]["R12"]["value"]  # the table alone would hide the peak
    # the report takes the peaks from the summary
    assert main(["report", str(out), "--quiet"]) == 0
    page = (out / "report.html").read_text(encoding="utf-8")
    assert f'data-key="R12" data-value="{s_dec["peaks"]["R12"]["value"]!r}"' in page


def test_output_section_of_the_problem_and_the_flags(tmp_path):
    p = _problem_file(tmp_path, output={"format": "parquet", "every": 100})
    out = tmp_path / "a"
    assert main(["simulate", str(p), "--out", str(out), "--no-plots", "--quiet"]) == 0
    assert sorted(x.name for x in out.iterdir()) == ["reactions.parquet", "summary.json", "trajectory.parquet"]
    assert len(read_table(out, "trajectory")["t"]) == 51
    # the command line wins over the file, and a new run leaves no table of the other format
    assert main(["simulate", str(p), "--out", str(out), "--no-plots", "--quiet", "--format", "csv",
                 "--every", "1000"]) == 0
    assert sorted(x.name for x in out.iterdir()) == ["reactions.csv", "summary.json", "trajectory.csv"]
    assert len(read_csv(out / "trajectory.csv")["t"]) == 6


@pytest.mark.parametrize("node, where", [
    ({"format": "xlsx"}, "output.format: expected one of: csv, parquet, got 'xlsx'"),
    ({"every": 0}, "output.every: expected an integer K in [1, 1e+08]"),
    ({"every": 2.5}, "output.every: expected an integer K"),
    ({"rows": 3}, "output.rows: unknown key (expected one of: every, format)"),
    ([1], "output: expected a mapping"),
])
def test_bad_output_section_is_one_line(tmp_path, capsys, node, where):
    p = _problem_file(tmp_path, output=node)
    assert main(["simulate", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"p.yaml: {where}" in err[0], err


def test_bad_flags(tmp_path, capsys):
    assert main(["simulate", "seed_turn", "--every", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--every: expected a positive integer" in capsys.readouterr().err
    assert main(["simulate", "rough_road", "--runs", "2", "--format", "parquet", "--out", str(tmp_path / "o")]) == 2
    assert "--format and --every are for one run" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["simulate", "seed_turn", "--format", "xlsx"])
    assert info.value.code == 2


@pytest.mark.slow
def test_report_animate_and_warm_start_read_parquet(full_run, tmp_path):
    """Each reader gets from a Parquet folder what it gets from the CSV folder."""
    from gaussopt.output.folders import read_warm_start
    from gaussopt.output.report import load_run, peak_values
    from gaussopt.output.scene import load_run as load_scene

    a, b = load_run(full_run / "csv"), load_run(full_run / "parquet")
    assert peak_values(a) == peak_values(b)
    for k in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[k], b.trajectory[k])
    sa, sb = load_scene(full_run / "csv"), load_scene(full_run / "parquet")
    assert sb.reactions is not None and not sb.notes
    np.testing.assert_array_equal(sa.traj["x"], sb.traj["x"])
    assert main(["report", str(full_run / "parquet"), "--quiet"]) == 0
    assert main(["animate", str(full_run / "parquet"), "--quiet", "--max-frames", "5",
                 "--out", str(tmp_path / "a.gif")]) == 0
    # a warm start: knots in voltages.csv, the trajectory as Parquet
    warm = tmp_path / "warm"
    warm.mkdir()
    write_csv(warm / "voltages.csv", {"t": [0.0, 1.0], "U1": [1.0, 2.0], "U2": [3.0, 4.0]})
    traj = read_csv(full_run / "csv" / "trajectory.csv")
    write_parquet(warm / "trajectory.parquet", traj)
    got = read_warm_start(warm)
    np.testing.assert_array_equal(got["trajectory"]["V"], traj["V"])


# ---- the size estimate -----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", ["seed_turn", "rough_road", "slip_turn", "moving_payload"])
def test_table_columns_and_size_estimate_match_the_files(tmp_path, name):
    """table_columns names the columns a run writes, and the estimate errs on the large
    side by less than 2x (CSV) against the real files."""
    from gaussopt.problem import load_problem

    problem = load_problem(resolve_problem(name))
    traj_cols, reac_cols = table_columns(problem)
    for fmt, low in (("csv", 0.6), ("parquet", 0.2)):
        out = tmp_path / fmt
        assert main(["simulate", name, "--out", str(out), "--no-plots", "--quiet", "--format", fmt]) == 0
        assert tuple(read_table(out, "trajectory")) == traj_cols
        assert tuple(read_table(out, "reactions")) == reac_cols
        est = estimate_output(problem, fmt)
        real = sum((out / f).stat().st_size for f in est.files)
        assert low * est.bytes <= real <= est.bytes, (fmt, real, est.bytes)


def test_validate_and_simulate_say_how_big(tmp_path, capsys):
    p = _problem_file(tmp_path, simulation={"duration": 1e5, "dt": 0.001})
    assert main(["validate", str(p)]) == 0
    out = capsys.readouterr().out
    assert "100,000,001 rows of trajectory.csv and reactions.csv, about 117 GB" in out
    assert main(["simulate", "seed_turn", "--out", str(tmp_path / "s"), "--no-plots"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("seed_turn: 5,001 rows of trajectory.csv and reactions.csv, about ")


def test_a_run_larger_than_the_free_space_is_refused_before_the_work(tmp_path, capsys, monkeypatch):
    """duration 1e5 s at 1 ms: about 117 GB of CSV. With 1 GB free it is refused, with the
    ways out; nothing is computed (the simulator is never built)."""
    import shutil

    from gaussopt.cli import simulate as cli_simulate
    from gaussopt.simulation import run as run_mod

    p = _problem_file(tmp_path, simulation={"duration": 1e5, "dt": 0.001})
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(cli_simulate.shutil, "disk_usage",
                        lambda path: type(usage)(usage.total, usage.total - 10**9, 10**9))

    def never(*a, **k):
        raise AssertionError("the run was started")

    monkeypatch.setattr(run_mod, "make_simulator", never)
    out = tmp_path / "big"
    assert main(["simulate", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "about 117 GB, but only 1 GB are free there" in err[0]
    assert "--every 1000 keeps 100,001 rows, about 117 MB" in err[0] and "--format parquet" in err[0]
    assert not out.exists()  # refused: no empty output folder is left


# ---- the constraint drift ---------------------------------------------------------------------


def test_constraint_drift_matches_the_residual_over_all_rows():
    """The cached block map gives the maximum of |A(q) qdot| that one map over all the rows,
    with each row's parameters, gives (a run with a payload landing: the parameters change);
    blocks of any length (padding) and an empty block."""
    from gaussopt.simulation.simulator import make_simulator, simulate

    res = simulate("load_jump")
    n = len(res.t)
    assert len({tuple(p) for p in res.params}) == 2  # the payload lands mid-run
    sim = make_simulator(res.problem)[0]
    A = np.array(sim.model.constraint_residual.map(n)(res.x.T, res.params.T))
    ref = float(np.abs(A).max())
    assert constraint_drift(sim, res) == ref
    import dataclasses

    for m in (1, 1023, 1024, 1025, 3000):
        part = dataclasses.replace(res, t=res.t[:m], x=res.x[:m], params=res.params[:m])
        sub = np.array(sim.model.constraint_residual.map(m)(part.x.T, part.params.T))
        assert constraint_drift(sim, part) == float(np.abs(sub).max())
    empty = dataclasses.replace(res, t=res.t[:0], x=res.x[:0], params=res.params[:0])
    assert constraint_drift(sim, empty) == 0.0
    bad = dataclasses.replace(res, x=np.where(np.arange(n)[:, None] == 5, np.nan, res.x))
    assert math.isnan(constraint_drift(sim, bad))


def test_row_keeper_given_the_needed_rows_keeps_what_it_keeps_of_all_rows():
    """A RowKeeper fed, block by block, only the rows at given positions (those it keeps
    among them, and each block's last) keeps the same rows, first and last as one fed every
    row."""
    from gaussopt.simulation.result import RowKeeper

    rng = np.random.default_rng(5)
    t = np.arange(1000) * 1e-3
    v = rng.standard_normal(1000)
    whole, some = RowKeeper(7), RowKeeper(7)
    for a, b in ((0, 300), (300, 301), (301, 1000)):
        whole.add({"t": t[a:b], "v": v[a:b]})
        at = np.arange(a, b)
        rows = np.flatnonzero((at % 7 == 0) | (at % 3 == 0) | (at == b - 1))
        some.add({"t": t[a:b][rows], "v": v[a:b][rows]}, rows, b - a)
    for k in ("t", "v"):
        np.testing.assert_array_equal(some.columns()[k], whole.columns()[k])
    assert some.first == whole.first and some.last == whole.last
    keep = np.union1d(np.arange(0, 1000, 7), [999])
    np.testing.assert_array_equal(whole.columns()["t"], t[keep])  # the independent reference
