"""Hostile problem files: work bounded by the input's size, whatever it holds.

- An alias bomb (a 2 kB file that expands to billions of nodes) is refused by the loader
  before anything is expanded, in one line that names the file.
- Error messages show a bounded prefix of the value they found (``short_repr`` never formats
  a whole huge value; an integer beyond Python's 4,300-digit ``str`` limit is shown by its
  size).
- An integer of any length in a problem file gives one line with the file and its line.
- Deep nesting gives one line.
- The largest problem file the size cap admits validates in about a second.
"""

from __future__ import annotations

import time
from pathlib import Path
import tracemalloc

import pytest

from gaussopt.cli import main
from gaussopt.problem import ProblemError, default_problem_path
from gaussopt.problem.files import parse_yaml
from gaussopt.problem.schema import MAX_FILE_BYTES, MAX_REPR, short_repr


def _one_line(capsys, code: int = 2) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    return lines[0]


def _bomb(levels: int = 9, width: int = 9) -> str:
    """The billion laughs under ``robot``: a list whose last item expands to
    ``width ** levels`` strings (the message about ``robot`` not being a mapping shows it)."""
    items = ["&a0 [" + ", ".join(["lol"] * width) + "]"]
    items += [f"&a{k} [{', '.join([f'*a{k - 1}'] * width)}]" for k in range(1, levels + 1)]
    return "robot: [\n  " + ",\n  ".join(items) + "\n]\n"


def test_an_alias_bomb_is_refused_before_it_is_expanded(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(_bomb(), encoding="utf-8")
    assert path.stat().st_size < 2500
    main(["validate", str(default_problem_path())])  # the imports, once
    capsys.readouterr()
    tracemalloc.start()
    t0 = time.perf_counter()
    assert main(["validate", str(path)]) == 2
    elapsed = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    line = _one_line(capsys)
    assert str(path) in line and "alias" in line, line
    assert elapsed < 0.5 and peak < 20e6, (elapsed, peak)


def test_the_bombs_expansion_is_refused_at_the_limit_not_below():
    from gaussopt.problem.limits import MAX_EXPANDED_NODES

    # 3 levels of 9: 1 + 9 + 81 + 729 nodes (and the strings): far below the limit
    small = parse_yaml(_bomb(levels=3))
    assert len(small["robot"][3]) == 9 and small["robot"][3][0] is small["robot"][2]
    with pytest.raises(ProblemError, match="alias"):
        parse_yaml(_bomb(levels=8))  # 9**9 > MAX_EXPANDED_NODES
    assert 9 ** 9 > MAX_EXPANDED_NODES


def test_a_recursive_alias_is_one_line():
    with pytest.raises(ProblemError, match="line 1"):
        parse_yaml("a: &x [1, *x]\n")


def _deep(levels: int) -> list:
    x: list = [1]
    for _ in range(levels):
        x = [x]
    return x


@pytest.mark.parametrize("value", [
    list(range(10**6)),
    {str(k): k for k in range(10**5)},
    "x" * 10**7,
    10 ** 5000,
    -(10 ** 5000),
    _deep(5000),
    b"\x00" * 10**6,
], ids=lambda v: type(v).__name__)
def test_short_repr_is_bounded_and_fast(value):
    t0 = time.perf_counter()
    text = short_repr(value)
    assert time.perf_counter() - t0 < 0.05
    assert len(text) <= MAX_REPR and "\n" not in text, text


def test_short_repr_of_a_nested_bomb_is_bounded():
    data = parse_yaml(_bomb(levels=5))
    text = short_repr(data)
    assert len(text) <= MAX_REPR


def test_short_repr_shows_numbers_plainly():
    import numpy as np

    assert short_repr(np.float64(2.99)) == "2.99"
    assert short_repr(np.int64(7)) == "7"
    assert short_repr([np.float64(1.5), 2]) == "[1.5, 2]"
    assert short_repr("abc") == "'abc'"
    assert short_repr({"a": 1}) == "{'a': 1}"
    assert short_repr(10 ** 5000).startswith("an integer of 5001 digits")
    assert short_repr(np.arange(10**7, dtype=float)).startswith("[0.0, 1.0, 2.0")


@pytest.mark.parametrize("digits", [4301, 10_000, 100_000])
def test_an_integer_of_any_length_is_one_line(tmp_path, capsys, digits):
    text = default_problem_path().read_text(encoding="utf-8")
    path = tmp_path / "big_int.yaml"
    path.write_text(text + f"seed: {'7' * digits}\n", encoding="utf-8")
    line_no = text.count("\n") + 1
    assert main(["validate", str(path)]) == 2
    line = _one_line(capsys)
    assert str(path) in line and f"line {line_no}" in line and "digits" in line, line
    assert len(line) < 400


def test_a_hex_integer_of_any_length_is_one_line(tmp_path, capsys):
    path = tmp_path / "hex.yaml"
    path.write_text(default_problem_path().read_text(encoding="utf-8") + f"seed: 0x{'f' * 20000}\n",
                    encoding="utf-8")
    assert main(["validate", str(path)]) == 2
    assert str(path) in _one_line(capsys)


@pytest.mark.parametrize("levels", [100, 5000, 100_000])
def test_deep_nesting_is_one_line(tmp_path, capsys, levels):
    path = tmp_path / "deep.yaml"
    path.write_text("robot: " + "[" * levels + "]" * levels + "\n", encoding="utf-8")
    assert main(["validate", str(path)]) == 2
    line = _one_line(capsys)
    assert str(path) in line and "nest" in line and "line 1" in line, line


def _large_legal_file(tmp_path, target_bytes: int):
    """A valid problem file of about ``target_bytes``: the shipped seed problem with a
    long voltage schedule (knots every 1 ms)."""
    import yaml

    data = parse_yaml(default_problem_path().read_text(encoding="utf-8"))
    n = max(2, target_bytes // 31)  # a knot takes about 31 bytes
    times = [round(k * 1e-3, 3) for k in range(n)]
    data["voltages"] = [{"t": t, "U1": round(3.0 + (k % 7) * 0.1, 1), "U2": round(3.0 - (k % 5) * 0.1, 1)}
                        for k, t in enumerate(times)]
    data["simulation"]["duration"] = times[-1]
    text = yaml.safe_dump(data, default_flow_style=None, width=10**9)
    path = tmp_path / "large.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.slow
def test_the_largest_legal_file_validates_in_about_a_second(tmp_path, capsys):
    path = _large_legal_file(tmp_path, int(MAX_FILE_BYTES * 0.97))
    assert 0.9 * MAX_FILE_BYTES < path.stat().st_size <= MAX_FILE_BYTES
    main(["validate", str(default_problem_path())])  # the imports, once
    t0 = time.process_time()  # CPU time: the machine may be shared
    assert main(["validate", str(path)]) == 0, capsys.readouterr().err
    assert time.process_time() - t0 < 2.0


def test_a_file_over_the_cap_is_refused_at_once(tmp_path, capsys):
    path = tmp_path / "huge.yaml"
    path.write_bytes(b"#" * (MAX_FILE_BYTES + 1))
    t0 = time.perf_counter()
    assert main(["validate", str(path)]) == 2
    assert time.perf_counter() - t0 < 0.5
    assert f"at most {MAX_FILE_BYTES}" in _one_line(capsys)


# ---- user CSV files: a byte-order mark, numbers in messages ---------------------------


def _log(tmp_path, text: str, bom: bool = False):
    path = tmp_path / "log.csv"
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8"))
    return path


def test_a_log_with_a_byte_order_mark_reads_as_without(tmp_path):
    from gaussopt.estimation.log import read_log

    text = "t,U1,U2,V\n0.0,1.0,1.0,0.0\n0.5,2.0,1.5,0.25\n1.0,3.0,2.0,0.5\n"
    plain = read_log(_log(tmp_path, text), ("V",))
    marked = read_log(_log(tmp_path, text, bom=True), ("V",))
    assert [float(x) for x in marked.t] == [0.0, 0.5, 1.0]
    assert [float(x) for x in marked.t] == [float(x) for x in plain.t]


def test_a_table_with_a_byte_order_mark_reads_as_without(tmp_path):
    from gaussopt.output.tables import read_csv

    path = _log(tmp_path, "t,U1,U2\n0,12,12\n2,12,6\n", bom=True)
    cols = read_csv(path)
    assert list(cols) == ["t", "U1", "U2"] and list(cols["U2"]) == [12.0, 6.0]


def test_a_log_message_shows_numbers_plainly(tmp_path):
    from gaussopt.estimation.log import LogError, read_log

    path = _log(tmp_path, "t,U1,U2,V\n0.0,1,1,0\n2.99,1,1,0\n1.5,1,1,0\n")
    with pytest.raises(LogError) as info:
        read_log(path, ("V",))
    msg = str(info.value)
    assert "t = 2.99, got 1.5" in msg and "np." not in msg, msg


def test_schema_out_to_an_unwritable_place_says_why(tmp_path, capsys):
    (tmp_path / "a_file").write_text("x")
    cases = [(tmp_path / "a_file" / "schema.json", "Not a directory"),
             (Path("/proc/schema.json"), "No such file or directory")]
    for out, reason in cases:
        assert main(["schema", "--out", str(out)]) == 2
        line = _one_line(capsys)
        assert "(OutputError)" not in line and str(out) in line and reason in line, line


def test_the_bounds_hold_over_pyyamls_own_parser_too():
    """Where PyYAML is built without libyaml the composer's counting is the same."""
    import yaml

    from gaussopt.problem.limits import BoundedComposer, InputTooLarge

    class PurePython(BoundedComposer, yaml.SafeLoader):
        pass

    assert yaml.load("a: &x [1, 2]\nb: [*x, *x]\n", Loader=PurePython) == {"a": [1, 2], "b": [[1, 2], [1, 2]]}
    for text, what in ((_bomb(levels=8), "aliases"), ("a: &x [1, *x]\n", "recursive"),
                       ("a: " + "[" * 100 + "]" * 100 + "\n", "nesting")):
        with pytest.raises(InputTooLarge, match=what):
            yaml.load(text, Loader=PurePython)
