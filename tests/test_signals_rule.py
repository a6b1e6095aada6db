"""One rule for a signal that lands late in a command: before the result is put in place
(while its files are written) it is an interruption, exit 130, and the result says
``"complete": false``; once the complete result is in place the signal is ignored and the
command ends as its result says (exit 0 here). Real signals, sent by the process to itself
at the moment under test, for ``simulate``, ``simulate --runs``, ``optimize``, ``identify``,
``track`` and ``track --runs``."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
import yaml

from gaussopt.cli import main
from gaussopt.output import transaction


def _short_problem(tmp_path: Path, duration: float = 0.2) -> Path:
    from gaussopt.problem import resolve_problem

    tree = yaml.safe_load(Path(resolve_problem("seed_turn")).read_text())
    tree["simulation"] = {"duration": duration, "dt": 0.001}
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def _signal_at(monkeypatch, moment: str, sig: int) -> list:
    """Send ``sig`` to this process once: ``writing`` just before the result is put in place
    (every file written), ``after`` just after."""
    real = transaction.ResultFolder.settle
    sent = []

    def settle(self, *args, **kwargs):
        if moment == "writing" and not sent and self._open:
            sent.append(sig)
            os.kill(os.getpid(), sig)
        final = real(self, *args, **kwargs)
        if moment == "after" and not sent:
            sent.append(sig)
            os.kill(os.getpid(), sig)
        return final

    monkeypatch.setattr(transaction.ResultFolder, "settle", settle)
    return sent


def _commands(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    short = str(_short_problem(tmp_path))
    return {
        "simulate": (["simulate", short, "--no-plots"], "summary.json"),
        "ensemble": (["simulate", short, "--runs", "2", "--workers", "1", "--no-plots"], "ensemble.json"),
        "optimize": (["optimize", "lane_change", "--no-plots"], "summary.json"),
        "identify": (["identify", "identify_demo", "--no-plots"], "summary.json"),
        "track": (["track", "track_rough", "--controller", "lqr", "--no-plots"], "summary.json"),
        "track_runs": (["track", "track_rough", "--controller", "lqr", "--runs", "2", "--workers", "1",
                        "--no-plots"], "ensemble.json"),
    }


FAST = ["simulate", "ensemble"]
SLOW = ["optimize", "identify", "track", "track_runs"]


def _check(tmp_path, monkeypatch, capsys, command, moment, sig):
    args, doc = _commands(tmp_path)[command]
    out = tmp_path / "out"
    sent = _signal_at(monkeypatch, moment, sig)
    code = main([*args, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert sent and "Traceback" not in err, err
    info = json.loads((out / doc).read_text())
    if moment == "writing":
        assert code == 130, err
        assert info["complete"] is False and info["status"] == "interrupted", info
        assert "interrupted while the outputs were written" in err
    else:
        assert code == 0, err
        assert info["complete"] is True, info
        assert "interrupted" not in err
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]  # nothing left being written


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("moment", ["writing", "after"])
@pytest.mark.parametrize("command", FAST)
def test_a_late_signal_follows_the_rule(tmp_path, monkeypatch, capsys, command, moment, sig):
    _check(tmp_path, monkeypatch, capsys, command, moment, sig)


@pytest.mark.slow
@pytest.mark.parametrize("moment", ["writing", "after"])
@pytest.mark.parametrize("command", SLOW)
def test_a_late_signal_follows_the_rule_in_the_solvers(tmp_path, monkeypatch, capsys, command, moment):
    _check(tmp_path, monkeypatch, capsys, command, moment, signal.SIGINT)


@pytest.mark.slow
def test_spectra_ignores_a_signal_after_its_files(tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    assert main(["simulate", str(_short_problem(tmp_path, duration=2.0)), "--out", str(run), "--no-plots",
                 "--quiet"]) == 0
    from gaussopt.runtime import signals

    original = signals.mark_result_in_place
    sent = []

    def mark():
        original()
        sent.append(signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(signals, "mark_result_in_place", mark)
    code = main(["spectra", str(run), "--quiet"])
    err = capsys.readouterr().err
    assert sent and code == 0 and "Traceback" not in err and "interrupted" not in err, err
    assert (run / "spectra.json").is_file() or any(run.glob("spectra*"))


class _InterruptingFinder:
    """A meta-path finder that raises KeyboardInterrupt for one module: a Ctrl-C that
    lands while the library loads."""

    def __init__(self, name: str):
        self.name = name

    def find_spec(self, fullname, path=None, target=None):  # noqa: ARG002
        if fullname == self.name:
            raise KeyboardInterrupt
        return None


def test_a_signal_while_the_library_loads_is_one_line_and_130(monkeypatch, capsys, tmp_path):
    import sys

    monkeypatch.delitem(sys.modules, "gaussopt.model.qp", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_InterruptingFinder("gaussopt.model.qp"), *sys.meta_path])
    code = main(["simulate", "seed_turn", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 130 and err.strip() == "gaussopt: interrupted", err
