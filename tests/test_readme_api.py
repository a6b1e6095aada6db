"""The Python examples of the README and of the docs' Python API guide run as written
(their ``>>>`` examples are doctests), in a fresh folder, and what they save is what the
command writes."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
API_GUIDE = ROOT / "docs" / "guide" / "python_api.md"


def _api_section() -> str:
    text = README.read_text(encoding="utf-8")
    match = re.search(r"^## Python API\n(.*?)^## ", text, flags=re.S | re.M)
    assert match, "the README has no 'Python API' section"
    return match.group(1)


def _run_doctests(text: str, name: str, path: Path) -> None:
    test = doctest.DocTestParser().get_doctest(text, {}, name, str(path), 0)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0 and result.attempted == len(test.examples)


def test_the_readme_api_section_is_short_and_runs_the_jobs():
    section = _api_section()
    examples = doctest.DocTestParser().get_examples(section)
    assert 4 <= len(examples) <= 10  # the README's example stays a 10-line read
    assert any("gaussopt.simulate(" in e.source for e in examples)
    assert any("gaussopt.optimize(" in e.source for e in examples)


@pytest.mark.slow
def test_the_readme_api_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _run_doctests(_api_section(), "README: Python API", README)


def test_the_api_guide_has_examples():
    examples = doctest.DocTestParser().get_examples(API_GUIDE.read_text(encoding="utf-8"))
    assert len(examples) >= 10
    assert any("gaussopt.simulate(" in e.source for e in examples)
    assert any("gaussopt.optimize(" in e.source for e in examples)
    assert any(".save(" in e.source for e in examples)


@pytest.mark.slow
def test_the_api_guide_examples_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # "runs/..." lands here; load_problem("seed_turn") from anywhere
    _run_doctests(API_GUIDE.read_text(encoding="utf-8"), "docs: the Python API", API_GUIDE)


@pytest.mark.slow
def test_save_writes_what_the_command_writes(tmp_path):
    from gaussopt import simulate
    from gaussopt.cli import main

    simulate("seed_turn").save(tmp_path / "api", plots=False)
    assert main(["simulate", "seed_turn", "--out", str(tmp_path / "cli"), "--no-plots", "--quiet"]) == 0
    for name in ("trajectory.csv", "reactions.csv"):
        assert (tmp_path / "api" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name


@pytest.mark.parametrize("where", ["subdir", "elsewhere"])
def test_load_problem_by_name_from_any_folder(tmp_path, monkeypatch, where):
    from gaussopt import load_problem

    folder = tmp_path / where
    (folder / "seed_turn").mkdir(parents=True)  # a run folder of the same name is no problem file
    monkeypatch.chdir(folder)
    assert load_problem("seed_turn").name == "seed_turn"
