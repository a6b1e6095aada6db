"""The documentation's promises that a test can hold without building it (CI builds it
with ``sphinx -W``): the README's size, commands and links; the gallery's examples and
what they cover; one version everywhere; the top-level names."""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

import gaussopt

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
EXAMPLES = sorted((DOCS / "examples").glob("plot_*.py"))
STAGES = ("problem", "model", "simulation", "optimal", "control", "estimation", "output")
QUICK_START = (
    "pip install . && gaussopt simulate --out runs/seed_turn",
    'pip install ".[test]" && python -m pytest -q',
)


def _gallery_text() -> str:
    return "\n".join(p.read_text(encoding="utf-8") for p in EXAMPLES)


def _project_field(field: str) -> str:
    """A field of pyproject.toml's [project] table (tomllib is Python 3.11+)."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    match = re.search(rf'^{field} = "([^"]*)"', text, flags=re.M)
    assert match, field
    return match.group(1)


def test_readme_is_short_with_the_two_quick_start_commands():
    text = README.read_text(encoding="utf-8")
    assert len(text.encode("utf-8")) <= 15 * 1024
    block = re.search(r"^## Quick start\n.*?^```\n(.*?)^```", text, flags=re.S | re.M)
    assert block, "the README has no Quick start command block"
    assert tuple(block.group(1).strip().splitlines()) == QUICK_START


def test_readme_links_resolve():
    text = README.read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text)
    assert links
    for link in links:
        if "://" not in link:
            assert (ROOT / link).exists(), link


@pytest.mark.parametrize("title", [
    "The seed scenario and its reactions",
    "A rough-road ensemble and its bands",
    "A stick-slip breakaway",
    "Voltages for a figure eight",
    "MPC against LQR under a payload drop",
    "Identifying a robot from a log",
    "The Python API end to end",
])
def test_the_gallery_has_the_example(title):
    titles = [p.read_text(encoding="utf-8").split('"""')[1].strip().splitlines()[0] for p in EXAMPLES]
    assert title in titles


def test_every_command_appears_in_the_gallery():
    import argparse

    from gaussopt.cli.main import parser

    subs = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    text = _gallery_text()
    missing = [name for name in subs.choices if f'"{name}"' not in text]
    assert not missing, f"commands in no gallery example: {missing}"
    assert '"--version"' in text


def _public_functions():
    yield from ((f"gaussopt.{n}", n) for n in gaussopt.__all__
                if inspect.isfunction(getattr(gaussopt, n)))
    for stage in STAGES:
        module = importlib.import_module(f"gaussopt.{stage}")
        for name in getattr(module, "__all__", []):
            if inspect.isfunction(getattr(module, name)):
                yield f"gaussopt.{stage}.{name}", name


def test_every_public_function_appears_in_the_gallery():
    text = _gallery_text()
    missing = sorted({full for full, name in _public_functions()
                      if not re.search(rf"\b{re.escape(name)}\b", text)})
    assert not missing, f"public functions in no gallery example: {missing}"


def test_the_api_reference_documents_every_stage():
    page = (DOCS / "reference" / "api.md").read_text(encoding="utf-8")
    for package in ("gaussopt",) + tuple(f"gaussopt.{s}" for s in STAGES):
        assert f".. gaussopt-api:: {package}\n" in page, package


def test_the_top_level_names():
    for name in ("simulate", "optimize", "track", "identify"):
        assert name in gaussopt.__all__
        assert callable(getattr(gaussopt, name))
    for name in gaussopt.__all__:
        assert getattr(gaussopt, name) is not None
    with pytest.raises(AttributeError):
        gaussopt.not_a_name  # noqa: B018


def test_one_version_everywhere(capsys):
    from gaussopt.cli import main

    assert _project_field("version") == gaussopt.__version__
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    first = re.search(r"^## (?!Unreleased)(\S+)", changelog, flags=re.M)
    assert first and first.group(1) == gaussopt.__version__
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"gaussopt {gaussopt.__version__}"


def test_the_docs_extra_and_the_build_command():
    docs = re.search(r"^docs = \[(.*)\]", (ROOT / "pyproject.toml").read_text(encoding="utf-8"),
                     flags=re.M).group(1)
    for package in ("sphinx", "myst-parser", "numpydoc", "sphinx-gallery", "pydata-sphinx-theme"):
        assert package in docs
    command = "python -m sphinx -W -b html docs docs/_build/html"
    assert command in README.read_text(encoding="utf-8")
    assert command in (ROOT / ".ci" / "run").read_text(encoding="utf-8").replace("-W --keep-going", "-W")
