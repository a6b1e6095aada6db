"""Figures: valid PNGs of the right size from a synthetic circular run, headless, and
matplotlib confined to gaussopt.output.figures and the animation (never pyplot)."""

from __future__ import annotations

import ast
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import gaussopt
from gaussopt.output.figures.common import DPI, FIGSIZE, heading_mark_indices
from gaussopt.output.figures.run import (
    electrical_figure, path_figure, plot_electrical, plot_path, plot_run, plot_speeds, speeds_figure,
)

from helpers import subprocess_env

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SRC_DIR = Path(gaussopt.__file__).resolve().parents[1]
"""The directory holding the gaussopt package (src/, or site-packages when installed)."""


def circle_run(n: int = 2001, V: float = 0.5, Omega: float = 0.25) -> dict[str, np.ndarray]:
    """A steady left turn: A moves on a circle of radius V/Omega = 2 m about (0, 2 m).

    Default robot geometry: l = 0.25 m, r = 0.08 m. Wheel 1 (right, y1 = -l) spins at
    (V + l Omega)/r, wheel 2 at (V - l Omega)/r. Currents and voltages are made up but
    plausible, with a voltage step at t = 2 s.
    """
    l, r = 0.25, 0.08
    t = np.linspace(0.0, 2 * np.pi / Omega, n)  # one full turn
    radius = V / Omega
    psi = Omega * t
    return {
        "t": t,
        "x": radius * np.sin(psi),
        "y": radius * (1.0 - np.cos(psi)),
        "psi": psi,
        "V": np.full(n, V),
        "Omega": np.full(n, Omega),
        "phi1": (V + l * Omega) / r * t,
        "phi2": (V - l * Omega) / r * t,
        "i1": 2.0 + 0.1 * np.sin(t),
        "i2": 1.5 + 0.1 * np.cos(t),
        "U1": np.where(t < 2.0, 12.0, 12.0),
        "U2": np.where(t < 2.0, 12.0, 6.0),
    }


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels from the PNG's IHDR chunk, after checking the magic."""
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


EXPECTED_PIXELS = (round(FIGSIZE[0] * DPI), round(FIGSIZE[1] * DPI))


@pytest.mark.slow
def test_plot_run_writes_three_valid_pngs(tmp_path: Path) -> None:
    out = tmp_path / "runs" / "circle"
    paths = plot_run(circle_run(), out)
    assert paths == [out / "path.png", out / "speeds.png", out / "electrical.png"]
    for p in paths:
        assert png_size(p) == EXPECTED_PIXELS
        assert p.stat().st_size > 5_000  # something was drawn
    assert sorted(q.name for q in out.iterdir()) == ["electrical.png", "path.png", "speeds.png"]


@pytest.mark.parametrize("plot", [plot_path, plot_speeds, plot_electrical])
def test_each_plot_writes_a_png(tmp_path: Path, plot) -> None:
    p = plot(circle_run(), tmp_path / "f.png")
    assert p == tmp_path / "f.png"
    assert png_size(p) == EXPECTED_PIXELS


@pytest.mark.slow
def test_other_formats_by_extension(tmp_path: Path) -> None:
    svg = plot_speeds(circle_run(201), tmp_path / "speeds.svg")
    assert b"<svg" in svg.read_bytes()[:1000]
    pdf = plot_path(circle_run(201), tmp_path / "path.pdf")
    assert pdf.read_bytes()[:5] == b"%PDF-"


def test_path_figure_content() -> None:
    cols = circle_run()
    fig = path_figure(cols)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"
    assert ax.get_aspect() == 1.0
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "path of A" and "heading" in labels
    assert [s.split(" ")[0] for s in labels[2:]] == ["start", "end"]
    assert any(s.startswith("start") for s in labels) and any(s.startswith("end") for s in labels)
    (marks,) = ax.collections
    assert 15 <= len(marks.get_paths()) <= 25
    # the whole circle (diameter 4 m about (0, 2)) is in view
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 <= -2.0 and x1 >= 2.0 and y0 <= 0.0 and y1 >= 4.0


def test_heading_marks_point_along_psi() -> None:
    cols = circle_run(n=401)
    (marks,) = path_figure(cols).axes[0].collections
    idx = heading_mark_indices(401)
    for k, poly in zip(idx, marks.get_paths()):
        apex, b1, b2 = poly.vertices[:3]
        direction = apex - 0.5 * (b1 + b2)
        heading = np.array([np.cos(cols["psi"][k]), np.sin(cols["psi"][k])])
        assert direction @ heading / np.linalg.norm(direction) == pytest.approx(1.0, abs=1e-9)


def test_speeds_and_electrical_labels(tmp_path: Path) -> None:
    fig_s = speeds_figure(circle_run())
    assert [ax.get_ylabel() for ax in fig_s.axes] == ["V [m/s]", "Omega [rad/s]"]
    assert fig_s.axes[1].get_xlabel() == "t [s]"
    fig_e = electrical_figure(circle_run())
    ax_i, ax_u = fig_e.axes
    assert ax_i.get_ylabel() == "current [A]" and ax_u.get_ylabel() == "voltage [V]"
    assert [t.get_text() for t in ax_i.get_legend().get_texts()] == [
        "i1 (wheel 1, right)", "i2 (wheel 2, left)",
    ]
    assert [t.get_text() for t in ax_u.get_legend().get_texts()] == [
        "U1 (wheel 1, right)", "U2 (wheel 2, left)",
    ]
    assert all(line.get_drawstyle() == "steps-post" for line in ax_u.get_lines())


@pytest.mark.parametrize("n", [0, 1, 2, 7, 20, 21, 100, 5001, 100_000])
def test_heading_mark_indices(n: int) -> None:
    idx = heading_mark_indices(n)
    assert len(idx) == min(n, 20)
    if n:
        assert idx[0] == 0 and idx[-1] == n - 1
        assert np.all(np.diff(idx) > 0)


@pytest.mark.slow
def test_degenerate_runs_still_plot(tmp_path: Path) -> None:
    """A robot that never moves (stuck wheels) and a single-sample run."""
    still = {k: np.zeros(50) for k in circle_run(50)}
    still["t"] = np.linspace(0.0, 1.0, 50)
    for p in plot_run(still, tmp_path / "still"):
        assert png_size(p) == EXPECTED_PIXELS
    one = {k: v[:1] for k, v in circle_run(10).items()}
    for p in plot_run(one, tmp_path / "one"):
        assert png_size(p) == EXPECTED_PIXELS


def test_missing_or_ragged_columns_are_reported(tmp_path: Path) -> None:
    cols = circle_run(10)
    del cols["Omega"]
    with pytest.raises(ValueError, match="Omega"):
        plot_speeds(cols, tmp_path / "s.png")
    cols = circle_run(10)
    cols["y"] = cols["y"][:5]
    with pytest.raises(ValueError, match="'y'"):
        plot_path(cols, tmp_path / "p.png")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_plotting_never_imports_pyplot(tmp_path: Path) -> None:
    """In a fresh interpreter: importing the run's figures and writing them all loads
    matplotlib but not matplotlib.pyplot (so no GUI backend can be selected)."""
    code = textwrap.dedent(
        f"""
        import sys
        import numpy as np
        import gaussopt.output.figures.run as plotting
        assert "matplotlib" in sys.modules
        t = np.linspace(0.0, 1.0, 11)
        cols = {{k: t.copy() for k in
                 "t x y psi V Omega phi1 phi2 i1 i2 U1 U2".split()}}
        paths = plotting.plot_run(cols, {str(tmp_path)!r})
        assert len(paths) == 3
        bad = sorted(m for m in sys.modules if m == "matplotlib.pyplot" or m.startswith("matplotlib.pyplot."))
        print("PYPLOT" if bad else "CLEAN")
        """
    )
    env = subprocess_env()
    env.pop("MPLBACKEND", None)  # must not rely on the test session's backend
    env["DISPLAY"] = ""
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "CLEAN"
    assert all(png_size(tmp_path / n) == EXPECTED_PIXELS for n in ("path.png", "speeds.png", "electrical.png"))


def _imports_matplotlib(source: str) -> bool:
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            if any(a.name.split(".")[0] == "matplotlib" for a in node.names):
                return True
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and (node.module or "").split(".")[0] == "matplotlib":
                return True
    return False


@pytest.mark.slow
def test_matplotlib_lives_in_the_figures_only() -> None:
    package = SRC_DIR / "gaussopt"
    figures = package / "output" / "figures"
    offenders = [
        p.name
        for p in sorted(package.rglob("*.py"))
        if p.parent != figures and p != package / "output" / "animation.py"
        and _imports_matplotlib(p.read_text(encoding="utf-8"))
    ]
    assert offenders == []
    assert _imports_matplotlib((figures / "common.py").read_text(encoding="utf-8"))


def test_a_yaw_rate_at_rounding_level_is_said_to_be_zero():
    """A straight run's yaw rate of 1e-19 rad/s is rounding: the speeds figure says so on
    its axis instead of drawing the noise as a curve; a real turn is drawn."""
    from gaussopt.output.figures.run import speeds_figure

    t = np.linspace(0.0, 4.0, 401)
    straight = {"t": t, "V": 0.5 * t, "Omega": 1e-19 * np.sin(7 * t)}
    ax_w = speeds_figure(straight).axes[1]
    assert not [ln for ln in ax_w.get_lines() if ln.get_label().startswith("Omega")]
    assert any("zero to rounding" in txt.get_text() for txt in ax_w.texts)
    turning = {"t": t, "V": 0.5 * t, "Omega": 0.3 * np.sin(t)}
    ax_w = speeds_figure(turning).axes[1]
    assert [ln for ln in ax_w.get_lines() if ln.get_label().startswith("Omega")]
    assert not ax_w.texts
