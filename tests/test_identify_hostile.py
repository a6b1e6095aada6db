"""``identify`` on hostile logs: times in another unit, a huge gap, cells of 1e308 and
1e150, and a log too long for the memory, each refused with one line and exit code 2
before any array is sized by them (and fast: :data:`REFUSE_S`)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from gaussopt.cli import main
from gaussopt.estimation import IdentifyError, Identifier, LogError, MeasuredLog
from gaussopt.problem import load_problem, resolve_problem

REFUSE_S = 20.0
"""A refusal takes the time to read the log and load the problem (well under a second
alone; the shared machine is slow)."""
DEMO = resolve_problem("identify_demo")


def _demo_rows():
    lines = (DEMO.parent / "identify_demo.csv").read_text(encoding="utf-8").splitlines()
    return lines[0], [ln.split(",") for ln in lines[1:]]


def _write(tmp_path, header, rows):
    path = tmp_path / "hostile.csv"
    path.write_text("\n".join([header] + [",".join(r) for r in rows]) + "\n", encoding="utf-8")
    return path


def _scaled_times(rows):
    return [[repr(float(r[0]) * 1e6), *r[1:]] for r in rows]


def _gap(rows):
    return [[repr(float(r[0]) + (1e9 if k >= 100 else 0.0)), *r[1:]] for k, r in enumerate(rows)]


def _cell(value):
    def edit(rows):
        rows = [list(r) for r in rows]
        rows[50][5] = value  # psi
        return rows
    return edit


@pytest.mark.parametrize("edit,words", [
    (_scaled_times, ("column 't'", "steps of at most")),
    (_gap, ("row 101", "column 't'")),
    (_cell("1e308"), ("row 51", "column 'psi'", "magnitude")),
    (_cell("1e150"), ("row 51", "column 'psi'", "magnitude")),
    (_cell("-3e7"), ("row 51", "column 'psi'", "magnitude")),
], ids=["times_1e6", "gap_1e9", "cell_1e308", "cell_1e150", "cell_3e7"])
def test_a_hostile_log_is_one_line_and_exit_2(tmp_path, capsys, edit, words):
    header, rows = _demo_rows()
    path = _write(tmp_path, header, edit(rows))
    t0 = time.perf_counter()
    assert main(["identify", "identify_demo", "--log", str(path), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    assert time.perf_counter() - t0 < REFUSE_S
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1, err
    for w in words:
        assert w in err[0], (w, err[0])


def test_a_log_made_in_memory_is_checked_too():
    problem = load_problem(DEMO)
    t = np.arange(5) * 1e4
    cols = {c: np.zeros(5) for c in problem.identify.measured}
    with pytest.raises(LogError, match="steps of at most"):
        Identifier(problem, MeasuredLog("made.csv", t, np.zeros((5, 2)), cols))


def test_a_fit_too_large_for_the_memory_is_refused_before_it_is_built():
    problem = load_problem(DEMO)
    n = 360_001  # ten hours at 10 Hz: 2.5 million collocation intervals of 3 L/R
    t = np.arange(n) * 0.1
    cols = {c: np.zeros(n) for c in problem.identify.measured}
    t0 = time.perf_counter()
    with pytest.raises(IdentifyError, match="GB") as err:
        Identifier(problem, MeasuredLog("long.csv", t, np.full((n, 2), 5.0), cols))
    assert time.perf_counter() - t0 < REFUSE_S
    assert "min of solving" in str(err.value) and "\n" not in str(err.value)


# ---- the solve in a child process: stopped within a second, its memory bounded ---------------


def test_a_solve_in_a_child_is_stopped_within_a_second_even_when_it_does_not_iterate():
    from gaussopt.estimation.isolate import GRACE_S, SharedIterate, solve_in_child

    shared = SharedIterate(3)
    t_ask = time.monotonic() + 0.3

    def stuck():  # a factorisation that never returns to IPOPT's callback
        shared.put(np.array([1.0, 2.0, 3.0]))
        time.sleep(60)
        return {}

    out = solve_in_child(stuck, shared, lambda: time.monotonic() >= t_ask)
    took = time.monotonic() - t_ask
    assert out["killed"] is True and took < 1.0 and took >= GRACE_S
    assert out["x"].tolist() == [1.0, 2.0, 3.0] and shared.count == 1


def test_a_solve_in_a_child_answers_and_is_bounded_in_memory():
    from gaussopt.estimation.isolate import SharedIterate, solve_in_child

    shared = SharedIterate(1)
    assert solve_in_child(lambda: {"x": 2.0}, shared, None) == {"x": 2.0}

    def grow():
        return {"n": len(bytearray(8 * 10**9))}  # 8 GB

    out = solve_in_child(grow, shared, None, memory_limit=1e9)
    assert "MemoryError" in out["error"]


@pytest.mark.slow
def test_a_fit_in_a_child_is_the_fit_in_process(tmp_path):
    """The same computation in another process: the same numbers, bit for bit."""
    problem = load_problem(DEMO)
    header, rows = _demo_rows()
    path = _write(tmp_path, header, rows[:151])
    a = Identifier(problem, path, overrides={"starts": 1}).solve(replay=False)
    b = Identifier(problem, path, overrides={"starts": 1}, isolate=True).solve(replay=False)
    assert a.status == b.status and a.iterations == b.iterations
    for key in a.parameters:
        assert a.parameters[key]["value"] == b.parameters[key]["value"]
        assert a.parameters[key]["std"] == b.parameters[key]["std"]
