"""Atomic output files: CSV round-trips at full double precision, JSON with NaN as null,
and no reader ever sees a half-written file."""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaussopt.output.atomic import atomic_path, atomic_write
from gaussopt.output.figures.common import save_figure
from gaussopt.output.json_file import write_json
from gaussopt.output.tables import read_csv, write_csv

TRICKY_FLOATS = np.array(
    [0.1 + 0.2, 1e-300, math.pi, -math.e, 5e-324, 1.7976931348623157e308, -0.0, 0.0, 1 / 3, 12.0]
)
"""Values whose decimal form needs all 17 digits, subnormals, extremes, signed zero and a
float that prints like an integer."""


def _bits(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _leftovers(directory: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name not in keep)


# ---- CSV ----------------------------------------------------------------------------


def test_csv_round_trip_is_bit_exact(tmp_path: Path) -> None:
    cols = {"t": TRICKY_FLOATS, "x": TRICKY_FLOATS[::-1].copy()}
    path = write_csv(tmp_path / "trajectory.csv", cols)
    assert path == tmp_path / "trajectory.csv"
    back = read_csv(path)
    assert list(back) == ["t", "x"]
    for name, values in cols.items():
        assert back[name].dtype == np.float64
        np.testing.assert_array_equal(_bits(back[name]), _bits(values))


def test_csv_text_format(tmp_path: Path) -> None:
    path = write_csv(
        tmp_path / "a.csv",
        {"t": np.array([0.1 + 0.2, 12.0]), "stuck1": np.array([True, False]), "k": [3, -4]},
    )
    assert path.read_text(encoding="utf-8") == (
        "t,stuck1,k\n"
        f"{format(0.1 + 0.2, '.17g')},1,3\n"
        "12,0,-4\n"
    )


def test_csv_non_finite_round_trip(tmp_path: Path) -> None:
    values = np.array([np.nan, np.inf, -np.inf, 1.0])
    back = read_csv(write_csv(tmp_path / "a.csv", {"v": values}))["v"]
    assert np.isnan(back[0]) and back[1] == np.inf and back[2] == -np.inf and back[3] == 1.0


def test_csv_bool_and_integer_columns(tmp_path: Path) -> None:
    big = 2**62 + 1  # not representable as a double
    cols = {
        "t": np.linspace(0.0, 1.0, 3),
        "stuck1": np.array([True, False, True]),
        "n": np.array([big, -1, 0], dtype=np.int64),
        "u": np.array([2**64 - 1, 0, 7], dtype=np.uint64),
    }
    path = write_csv(tmp_path / "a.csv", cols)
    assert str(big) in path.read_text()
    as_float = read_csv(path)
    np.testing.assert_array_equal(as_float["stuck1"], [1.0, 0.0, 1.0])
    typed = read_csv(path, dtypes={"stuck1": bool, "n": np.int64, "u": np.uint64})
    assert typed["stuck1"].dtype == np.bool_
    np.testing.assert_array_equal(typed["stuck1"], cols["stuck1"])
    np.testing.assert_array_equal(typed["n"], cols["n"])
    np.testing.assert_array_equal(typed["u"], cols["u"])
    np.testing.assert_array_equal(typed["t"], cols["t"])


def test_csv_keeps_column_order_and_handles_zero_rows(tmp_path: Path) -> None:
    names = ["t", "x", "y", "psi", "V", "Omega", "phi1", "phi2", "i1", "i2", "U1", "U2"]
    back = read_csv(write_csv(tmp_path / "a.csv", {n: np.zeros(0) for n in names}))
    assert list(back) == names
    assert all(v.shape == (0,) for v in back.values())
    one = read_csv(write_csv(tmp_path / "b.csv", {n: np.ones(1) for n in names}))
    assert all(v.shape == (1,) for v in one.values())


@pytest.mark.parametrize(
    "columns, error",
    [
        ({}, ValueError),
        ({"a": np.zeros(3), "b": np.zeros(4)}, ValueError),
        ({"a": np.zeros((3, 2))}, ValueError),
        ({"a,b": np.zeros(3)}, ValueError),
        ({"a\nb": np.zeros(3)}, ValueError),
        ({"": np.zeros(3)}, ValueError),
        ({"a": np.array(["x", "y"])}, TypeError),
        ({"a": np.zeros(2, dtype=complex)}, TypeError),
    ],
)
def test_csv_rejects_bad_columns_and_writes_nothing(
    tmp_path: Path, columns: dict, error: type
) -> None:
    with pytest.raises(error):
        write_csv(tmp_path / "a.csv", columns)
    assert _leftovers(tmp_path, set()) == []


def test_read_csv_rejects_malformed_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError):
        read_csv(empty)
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("a,b\n1,2\n3\n")
    with pytest.raises(ValueError):
        read_csv(ragged)
    dup = tmp_path / "dup.csv"
    dup.write_text("a,a\n1,2\n")
    with pytest.raises(ValueError):
        read_csv(dup)
    good = write_csv(tmp_path / "good.csv", {"a": [1.0]})
    with pytest.raises(KeyError):
        read_csv(good, dtypes={"nope": bool})


@pytest.mark.slow
@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.floats(allow_nan=False, allow_infinity=True, width=64), min_size=0, max_size=30
    )
)
def test_csv_round_trip_any_double(values: list[float]) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        arr = np.array(values, dtype=np.float64)
        back = read_csv(write_csv(Path(d) / "h.csv", {"v": arr, "w": -arr}))
        np.testing.assert_array_equal(_bits(back["v"]), _bits(arr))
        np.testing.assert_array_equal(_bits(back["w"]), _bits(-arr))


# ---- atomicity ----------------------------------------------------------------------


class _Boom(RuntimeError):
    pass


def test_failing_writer_leaves_old_file_and_no_temp_files(tmp_path: Path) -> None:
    target = tmp_path / "trajectory.csv"
    write_csv(target, {"t": np.arange(3.0)})
    old = target.read_bytes()

    def half_then_fail(fh) -> None:
        fh.write("t\n0\n")
        fh.flush()
        # mid-way: the target still holds the old content, only a hidden temp file exists
        assert target.read_bytes() == old
        assert len(_leftovers(tmp_path, {"trajectory.csv"})) == 1
        raise _Boom("disk full")

    with pytest.raises(_Boom):
        atomic_write(target, half_then_fail)
    assert target.read_bytes() == old
    assert _leftovers(tmp_path, {"trajectory.csv"}) == []


def test_failing_writer_creates_no_target(tmp_path: Path) -> None:
    target = tmp_path / "new.json"

    def fail(fh) -> None:
        fh.write("{")
        raise _Boom

    with pytest.raises(_Boom):
        atomic_write(target, fail)
    assert not target.exists()
    assert _leftovers(tmp_path, set()) == []


def test_interrupt_mid_write_is_also_cleaned_up(tmp_path: Path) -> None:
    target = tmp_path / "a.txt"
    target.write_text("old")

    def interrupted(fh) -> None:
        fh.write("new, but only half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, interrupted)
    assert target.read_text() == "old"
    assert _leftovers(tmp_path, {"a.txt"}) == []


def test_temp_file_is_in_target_dir_with_target_extension(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "path.png"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent  # same directory: os.replace is atomic
        assert tmp.name.startswith(".") and tmp.suffix == ".png"
        tmp.write_bytes(b"data")
        assert not target.exists()
    assert target.read_bytes() == b"data"
    assert not tmp.exists()


def test_replace_overwrites_and_uses_normal_permissions(tmp_path: Path) -> None:
    target = tmp_path / "a.bin"
    atomic_write(target, lambda fh: fh.write(b"one"), binary=True)
    atomic_write(target, lambda fh: fh.write(b"two"), binary=True)
    assert target.read_bytes() == b"two"
    if os.name == "posix":
        mask = os.umask(0)
        os.umask(mask)
        assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask


def test_save_figure_is_atomic_on_failure(tmp_path: Path) -> None:
    class BrokenFigure:
        def savefig(self, fname, format=None, **kwargs):  # noqa: A002 - matplotlib's name
            Path(fname).write_bytes(b"\x89PNG half")
            raise _Boom

    target = tmp_path / "path.png"
    target.write_bytes(b"old png")
    with pytest.raises(_Boom):
        save_figure(BrokenFigure(), target)
    assert target.read_bytes() == b"old png"
    assert _leftovers(tmp_path, {"path.png"}) == []


def test_save_figure_passes_format_from_extension(tmp_path: Path) -> None:
    seen: dict = {}

    class RecordingFigure:
        def savefig(self, fname, format=None, **kwargs):  # noqa: A002
            seen.update(fname=Path(fname), format=format, **kwargs)
            Path(fname).write_bytes(b"ok")

    save_figure(RecordingFigure(), tmp_path / "f.SVG", dpi=50)
    assert seen["format"] == "svg" and seen["dpi"] == 50
    assert seen["fname"].suffix == ".SVG" and seen["fname"].parent == tmp_path
    with pytest.raises(ValueError):
        save_figure(RecordingFigure(), tmp_path / "noext")


# ---- JSON ---------------------------------------------------------------------------


def test_json_nan_and_inf_become_null(tmp_path: Path) -> None:
    obj = {
        "nan": float("nan"),
        "inf": np.float64(np.inf),
        "arr": np.array([1.0, np.nan, -np.inf]),
        "nested": [{"x": np.float32(np.nan)}],
    }
    path = write_json(tmp_path / "summary.json", obj)
    text = path.read_text(encoding="utf-8")
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {
        "nan": None, "inf": None, "arr": [1.0, None, None], "nested": [{"x": None}]
    }


def test_json_numpy_types_order_and_format(tmp_path: Path) -> None:
    obj = {
        "z": np.int64(3),
        "a": np.bool_(True),
        "m": np.float64(0.1 + 0.2),
        "grid": np.arange(4).reshape(2, 2),
        "tuple": (1, "two", None),
        "path": tmp_path / "x",
    }
    path = write_json(tmp_path / "s.json", obj)
    text = path.read_text(encoding="utf-8")
    assert text.startswith('{\n  "z": 3,\n  "a": true,')  # indent 2, insertion order kept
    assert text.endswith("}\n")
    back = json.loads(text)
    assert list(back) == ["z", "a", "m", "grid", "tuple", "path"]
    assert back["m"] == 0.1 + 0.2  # full precision
    assert back["grid"] == [[0, 1], [2, 3]]
    assert back["tuple"] == [1, "two", None]
    assert back["path"] == str(tmp_path / "x")
    assert type(back["a"]) is bool and type(back["z"]) is int


def test_json_rejects_unserialisable_and_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "s.json"
    write_json(target, {"ok": 1})
    old = target.read_bytes()
    for bad in ({"c": 1 + 2j}, {"o": object()}, {"a": np.array([1j])}):
        with pytest.raises(TypeError):
            write_json(target, bad)
    assert target.read_bytes() == old
    assert _leftovers(tmp_path, {"s.json"}) == []


# ---- output folders, checked before the work -----------------------------------------------


def test_prepare_output_dir_creates_and_refuses(tmp_path):
    from gaussopt.output.atomic import OutputError, prepare_output_dir

    made = prepare_output_dir(tmp_path / "a" / "b")
    assert made.is_dir() and list(made.iterdir()) == []  # the probe file is gone
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    cases = {
        afile: "existing file",
        afile / "sub": "existing file",
        Path("/proc/gaussopt-cannot-be-here"): "cannot write",
    }
    for path, fragment in cases.items():
        with pytest.raises(OutputError) as info:
            prepare_output_dir(path)
        msg = str(info.value)
        assert len(msg.splitlines()) == 1 and str(path) in msg and fragment in msg, msg
