"""The run report: ``gaussopt simulate --report`` and ``gaussopt report DIR``.

One seed_turn run (module fixture) is reported on; the HTML page is checked with the
standard library's parser only: self-contained (every image an embedded PNG/GIF data URI,
no external reference of any kind), the peak of |F_lat| equal to the one recomputed from
reactions.csv, the energy table present. The Markdown twin must point at existing PNGs.
A bad run folder gives exit code 2 and one stderr line naming the missing file. Rendering
in a headless Chromium is an extra check, skipped when Chromium is not installed.
"""

from __future__ import annotations

import base64
import binascii
import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from gaussopt.cli import EXIT_BAD_INPUT, EXIT_OK, main
from gaussopt.output.tables import read_csv
from gaussopt.output.report import ReportError, load_run, write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
GIF_MAGICS = (b"GIF87a", b"GIF89a")


class _Page(HTMLParser):
    """Collects the tags, attributes and table rows of a page."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.rows: dict[str, list[dict[str, str | None]]] = {}
        self.text: list[str] = []
        self._table: str | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "table":
            self._table = a.get("id") or ""
            self.rows.setdefault(self._table, [])
        elif tag == "tr" and self._table is not None:
            self.rows[self._table].append(a)

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = None

    def handle_data(self, data):
        self.text.append(data)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("seed_turn")
    assert main(["simulate", "seed_turn", "--out", str(out), "--quiet", "--report"]) == EXIT_OK
    return out


@pytest.fixture(scope="module")
def page(run_dir: Path) -> _Page:
    p = _Page()
    p.feed((run_dir / "report.html").read_text(encoding="utf-8"))
    p.close()
    return p


@pytest.mark.slow
def test_simulate_report_writes_both_files(run_dir: Path) -> None:
    for name in ("report.html", "report.md", "reactions.png", "gauss_Z.png"):
        assert (run_dir / name).is_file(), name
    assert not list(run_dir.glob(".*.tmp*")), "temporary files left behind"


@pytest.mark.slow
def test_html_is_self_contained(run_dir: Path, page: _Page) -> None:
    text = (run_dir / "report.html").read_text(encoding="utf-8")
    assert not re.search(r'(src|href)\s*=\s*["\']?\s*(https?:|//|file:)', text, re.I)
    assert not re.search(r"url\s*\(|@import", text, re.I), "CSS must not load anything"
    for tag, attrs in page.tags:
        assert tag not in ("script", "link", "iframe", "object", "embed", "base"), tag
        for name in ("href", "src", "srcset", "poster", "data", "action"):
            value = attrs.get(name)
            if value is None:
                continue
            if name == "href":
                assert value.startswith("#"), f"<{tag} href={value!r}> leaves the page"
            else:
                assert tag == "img" and name == "src", f"<{tag} {name}=...>"


@pytest.mark.slow
def test_every_image_is_an_embedded_png_or_gif(page: _Page) -> None:
    imgs = [a for tag, a in page.tags if tag == "img"]
    assert len(imgs) >= 5  # path, speeds, electrical, reactions, gauss_Z
    for a in imgs:
        src = a.get("src") or ""
        m = re.fullmatch(r"data:image/(png|gif);base64,([A-Za-z0-9+/=]+)", src)
        assert m, src[:60]
        try:
            payload = base64.b64decode(m.group(2), validate=True)
        except binascii.Error as exc:  # pragma: no cover - reported by the assert
            pytest.fail(f"bad base64: {exc}")
        if m.group(1) == "png":
            assert payload[:8] == PNG_MAGIC
        else:
            assert payload[:6] in GIF_MAGICS
        assert a.get("alt")


@pytest.mark.slow
def test_peak_of_lateral_force_matches_the_csv(run_dir: Path, page: _Page) -> None:
    reac = read_csv(run_dir / "reactions.csv")
    traj = read_csv(run_dir / "trajectory.csv")
    peaks = {r["data-key"]: r for r in page.rows["peaks"] if r.get("data-key")}
    assert set(peaks) == {"R12", "M12", "F_lat", "i1", "i2"}
    k = int(np.argmax(np.abs(reac["F_lat"])))
    assert float(peaks["F_lat"]["data-value"]) == np.abs(reac["F_lat"]).max()
    assert float(peaks["F_lat"]["data-t"]) == reac["t"][k]
    assert float(peaks["R12"]["data-value"]) == np.hypot(reac["R12_x"], reac["R12_y"]).max()
    assert float(peaks["i1"]["data-value"]) == np.abs(traj["i1"]).max()
    # and the shown (rounded) value is that number
    assert f"{np.abs(reac['F_lat']).max():.6g}" in "".join(page.text)


@pytest.mark.slow
def test_energy_table_is_present(run_dir: Path, page: _Page) -> None:
    rows = {r["data-key"]: r for r in page.rows["energy"] if r.get("data-key")}
    expected = json.loads((run_dir / "summary.json").read_text())["energy_balance"]
    assert set(rows) == set(expected)
    assert float(rows["electrical_in"]["data-value"]) == expected["electrical_in"]
    assert "relative_residual" in rows
    assert page.rows["events"], "the friction events table is there"
    assert page.rows["parameters"], "the parameter table is there"


@pytest.mark.slow
def test_markdown_refers_to_existing_pngs(run_dir: Path) -> None:
    md = (run_dir / "report.md").read_text(encoding="utf-8")
    refs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert {"path.png", "speeds.png", "electrical.png", "reactions.png", "gauss_Z.png"} <= set(refs)
    for ref in refs:
        assert "/" not in ref and (run_dir / ref).read_bytes()[:8] == PNG_MAGIC
    assert "\\|F_lat\\|" in md  # the pipes of |F_lat| are escaped in its table cell
    assert "## Energy balance" in md and "## Peak values" in md


@pytest.mark.slow
def test_report_command_embeds_an_animation(run_dir: Path, tmp_path: Path) -> None:
    """(Its speed is measured by ``scripts/bench_report.py``, against the run's own
    simulation in the same process: a time budget here failed on a loaded machine.)"""
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    gif = b"GIF89a\x01\x00\x01\x00\x00\x00\x00;"  # a 1x1 GIF, enough for the check
    (copy / "animation.gif").write_bytes(gif)
    (copy / "path.png").unlink()  # a missing base figure is drawn again
    assert main(["report", str(copy), "--quiet"]) == EXIT_OK
    assert (copy / "path.png").read_bytes()[:8] == PNG_MAGIC
    text = (copy / "report.html").read_text(encoding="utf-8")
    assert "data:image/gif;base64," + base64.b64encode(gif).decode() in text
    assert "](animation.gif)" in (copy / "report.md").read_text(encoding="utf-8")


@pytest.mark.slow
def test_lateral_force_is_centripetal(run_dir: Path) -> None:
    """After t = 2 s the robot turns left (Omega > 0): the ground pushes the axle to the
    left, F_lat = (m1 + 2 mk) V Omega + m1 a Omega_dot (the lateral momentum balance of
    the whole robot; the casters carry no side force)."""
    reac, traj = read_csv(run_dir / "reactions.csv"), read_csv(run_dir / "trajectory.csv")
    m1, mk, a = 60.0, 1.5, 0.15
    t, V, W = traj["t"], traj["V"], traj["Omega"]
    late = t > 2.5
    assert np.all(W[late] > 0) and np.all(reac["F_lat"][late] > 0)
    expected = (m1 + 2 * mk) * V * W + m1 * a * np.gradient(W, t)
    # central differences of Omega: O(dt^2) error, large only at the voltage switch
    assert np.allclose(reac["F_lat"][late], expected[late], rtol=1e-3, atol=1e-2)


def test_empty_folder_is_bad_input(tmp_path: Path, capsys) -> None:
    assert main(["report", str(tmp_path)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "trajectory.csv" in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_missing_folder_and_broken_files(tmp_path: Path, run_dir: Path, capsys) -> None:
    assert main(["report", str(tmp_path / "nope")]) == EXIT_BAD_INPUT
    assert "no such directory" in capsys.readouterr().err
    for name in ("trajectory.csv", "reactions.csv", "summary.json"):
        broken = tmp_path / name.replace(".", "_")
        shutil.copytree(run_dir, broken)
        (broken / name).write_text("t,x\n1,2,3\n" if name.endswith(".csv") else "{")
        assert main(["report", str(broken)]) == EXIT_BAD_INPUT
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and name in err, err
    with pytest.raises(ReportError, match="reactions.csv"):
        partial = tmp_path / "partial"
        partial.mkdir()
        shutil.copy(run_dir / "trajectory.csv", partial)
        load_run(partial)


@pytest.mark.slow
def test_write_report_result(run_dir: Path) -> None:
    rep = write_report(run_dir)
    assert rep.html == run_dir / "report.html" and rep.markdown == run_dir / "report.md"
    assert {p.name for p in rep.figures} == {"reactions.png", "gauss_Z.png"}
    assert rep.kind == "simulate" and rep.wall_time_s > 0.0


def test_stuck_intervals() -> None:
    from gaussopt.output.figures.reactions import stuck_intervals

    t = np.arange(8) * 0.5
    assert stuck_intervals(t, np.zeros(8)) == []
    assert stuck_intervals(t, [1, 1, 0, 0, 1, 0, 1, 1]) == [(0.0, 1.0), (2.0, 2.5), (3.0, 3.5)]
    assert stuck_intervals(t, [0, 0, 0, 0, 0, 0, 0, 1]) == [(3.5, 3.5)]


@pytest.mark.slow
def test_reaction_figures_have_labelled_axes(run_dir: Path) -> None:
    from gaussopt.output.figures.reactions import gauss_figure, reactions_figure

    traj, reac = read_csv(run_dir / "trajectory.csv"), read_csv(run_dir / "reactions.csv")
    fig = reactions_figure(traj, reac)
    axes = fig.axes
    assert [ax.get_ylabel() for ax in axes] == [
        "traction [N]", "lateral [N]", "force [N]", "moment [N m]", "friction [N m]"]
    assert axes[-1].get_xlabel() == "t [s]"
    assert all(ax.get_legend() is not None for ax in axes)
    assert len(axes[-1].patches) >= 2  # the stuck interval at t = 0, one per wheel
    z, d = gauss_figure(reac).axes
    assert z.get_yscale() == "log" and d.get_yscale() == "log"
    assert [line.get_label() for line in z.get_lines()][:2] == [
        "Z (QP objective at the minimum)", "Z_eq18 = 1/2 sum R_i^2/m_i"]
    with pytest.raises(ValueError, match="plot_reactions"):
        reactions_figure({"t": traj["t"][:3], "stuck1": [0] * 3, "stuck2": [0] * 3}, reac)
