"""The report of every folder this tool writes, the disturbances in it, and narrow
screens.

The pages are read with the standard library's HTML parser only (no browser): which
figures are embedded, which rows the tables have and what their cells say, checked against
numbers recomputed from the folder's own CSV files and problem files. The reactions on the
collocation grid are checked against eq. 18 and against two other code paths of the model
(the no-skid constraint of the transcription, the lateral momentum balance with the
reduced dynamics). The narrow-screen CSS is checked by its rules, and by the text size of
each figure at the narrowest it may be shown, from the PNG's own size and resolution.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import struct
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import yaml

from gaussopt.cli import main
from gaussopt.optimal import Optimizer
from gaussopt.output.tables import read_csv
from gaussopt.output.report import Heading, Page, Paragraph, Table, folder_kind, write_report
from gaussopt.problem import load_problem, resolve_problem

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
EQ18_REL_TOL = 1e-10
"""|Z - Z_eq18| / Z on the grid: an identity at the QP's minimum, up to rounding (the
simulator's rows agree to about 1e-14; the margin covers ill-scaled rows at rest)."""
LATERAL_REL_TOL = 1e-9
"""F_lat on the grid against the transcription's lateral force and the momentum balance:
the same KKT solve by other Functions, equal up to rounding (seen: 4e-14 of the peak)."""
MIN_TEXT_PX = 9.0
"""The smallest legible text on a phone, in CSS px: what the smallest text of a figure
(matplotlib's ``small``, the legends) must keep at the narrowest the page shows it."""
NARROW_PX = 420
"""A narrow screen [px]: a phone held upright."""


class Page_(HTMLParser):
    """Tags with attributes, tables with their rows (attributes and cell texts), and the
    text of the page."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.tables: dict[str, list[tuple[dict[str, str | None], list[str]]]] = {}
        self.text: list[str] = []
        self.style = ""
        self._table: str | None = None
        self._cell: list[str] | None = None
        self._in_style = False
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "table":
            self._table = a.get("id") or ""
            self.tables[self._table] = []
        elif tag == "tr" and self._table is not None:
            self.tables[self._table].append((a, []))
        elif tag in ("td", "th") and self._table is not None:
            self._cell = []
        elif tag == "style":
            self._in_style = True

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = None
        elif tag in ("td", "th") and self._cell is not None and self._table is not None:
            self.tables[self._table][-1][1].append("".join(self._cell))
            self._cell = None
        elif tag == "style":
            self._in_style = False

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)
        if self._in_style:
            self.style += data

    def rows(self, table: str) -> list[list[str]]:
        """The body rows' cells (the header row left out)."""
        return [cells for _, cells in self.tables[table][1:]]

    def data(self, table: str) -> dict[str, dict[str, str | None]]:
        return {a["data-key"]: a for a, _ in self.tables[table] if a.get("data-key")}

    def images(self) -> list[dict[str, str | None]]:
        return [a for tag, a in self.tags if tag == "img"]


def read_page(folder: Path) -> Page_:
    return Page_((folder / "report.html").read_text(encoding="utf-8"))


def embedded(img: dict[str, str | None]) -> bytes:
    m = re.fullmatch(r"data:image/(png|gif);base64,([A-Za-z0-9+/=]+)", img.get("src") or "")
    assert m, (img.get("src") or "")[:60]
    return base64.b64decode(m.group(2), validate=True)


def alts(page: Page_) -> set[str]:
    return {a.get("alt") or "" for a in page.images()}


def cell_table(page: Page_, table: str, key_col: int = 0) -> dict[str, list[str]]:
    return {cells[key_col]: cells for cells in page.rows(table)}


# ---- folders -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Simulate folders with their reports."""
    base = tmp_path_factory.mktemp("sim")
    out = {}
    for name in ("slip_turn", "rough_road", "load_jump", "seed_turn"):
        out[name] = base / name
        assert main(["simulate", name, "--out", str(out[name]), "--quiet", "--report"]) == 0
    return out


@pytest.fixture(scope="module")
def optimized(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("opt") / "lane_change"
    assert main(["optimize", "lane_change", "--out", str(out), "--quiet", "--report"]) == 0
    return out


@pytest.fixture(scope="module")
def ensemble(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ens") / "rough"
    assert main(["simulate", "rough_road", "--runs", "4", "--seed", "3", "--workers", "1", "--out",
                 str(out), "--quiet", "--no-plots"]) == 0
    assert main(["report", str(out), "--quiet"]) == 0
    return out


# ---- item 5: every folder this tool writes is reportable -------------------------------------


@pytest.mark.slow
def test_folder_kinds(runs, optimized, ensemble, tmp_path):
    assert folder_kind(runs["seed_turn"]) == "simulate"
    assert folder_kind(optimized) == "optimize"
    assert folder_kind(ensemble) == "ensemble"
    copy = tmp_path / "copy"
    shutil.copytree(optimized, copy)  # an optimize folder without its kind is known by its files
    info = json.loads((copy / "summary.json").read_text())
    del info["kind"]
    (copy / "summary.json").write_text(json.dumps(info))
    assert folder_kind(copy) == "optimize"


@pytest.mark.slow
def test_report_of_an_optimize_folder(optimized):
    page = read_page(optimized)
    info = json.loads((optimized / "summary.json").read_text())
    for name in ("Path against the target", "Voltages", "Currents", "Lateral force and the no-skid limit",
                 "Reactions on the collocation grid", "Gauss's Z and eq. 18 on the grid"):
        assert name in alts(page), name
    for img in page.images():
        assert embedded(img)[:8] == PNG_MAGIC
    stages = page.rows("stages")
    assert [row[3] for row in stages] == [s["status"] for s in info["stages"]]
    assert [int(row[4]) for row in stages] == [s["iterations"] for s in info["stages"]]
    reac, traj = read_csv(optimized / "reactions.csv"), read_csv(optimized / "trajectory.csv")
    peaks = page.data("peaks")
    assert float(peaks["F_lat"]["data-value"]) == np.abs(reac["F_lat"]).max()
    assert float(peaks["i1"]["data-value"]) == np.abs(traj["i1"]).max()
    result = cell_table(page, "result")
    assert result["replay: largest deviation of the path"][1] == f"{1e3 * info['replay_max_deviation_m']:.6g}"
    knots = read_csv(optimized / "voltages.csv")
    assert len(page.rows("knots")) == min(knots["t"].size, 200)
    params = cell_table(page, "parameters")
    assert params["m1"][3] == "60"  # the robot comes from the problem the folder solved
    md = (optimized / "report.md").read_text()
    assert "](reactions.png)" in md and "## IPOPT stages" in md


@pytest.mark.slow
def test_the_grid_reactions_are_the_model_s():
    """reactions.csv of an optimisation: eq. 18 holds at every row, F_lat at the collocated
    points is the no-skid constraint's own value, and it is the lateral momentum balance
    F_lat = (m1 + 2 mk) V Omega + m1 a Omega' with Omega' from the reduced dynamics."""
    opt = Optimizer(load_problem("lane_change"))
    res = opt.solve(replay=False)
    assert res.success
    rc, g = res.reactions, res.grid
    assert len(rc["t"]) == len(g["t"]) and np.array_equal(rc["t"], g["t"])
    assert np.all(np.abs(rc["Z"] - rc["Z_eq18"]) <= EQ18_REL_TOL * np.maximum(np.abs(rc["Z"]), 1e-300))
    rows = np.searchsorted(g["t"], res.lateral_t)
    assert np.array_equal(g["t"][rows], res.lateral_t)
    scale = np.abs(res.lateral).max()
    assert np.max(np.abs(rc["F_lat"][rows] - res.lateral)) <= LATERAL_REL_TOL * scale
    rb = opt.robot
    z = np.vstack([g[k] for k in ("x", "y", "psi", "V", "Omega", "i1", "i2")])
    U = np.vstack([g["U1"], g["U2"]])
    zdot = np.array(opt.dyn.f.map(z.shape[1])(z, U, opt.settings.friction_smoothing))
    m1, mk, a = rb.platform.mass, rb.wheels.mass, rb.platform.com_offset
    balance = (m1 + 2 * mk) * g["V"] * g["Omega"] + m1 * a * zdot[4]
    assert np.max(np.abs(rc["F_lat"] - balance)) <= LATERAL_REL_TOL * scale
    assert "stuck1" not in rc and "E_el" not in rc and "E_kin" in rc


@pytest.mark.slow
def test_report_of_an_interrupted_optimization(tmp_path):
    calls = {"n": 0}

    def stop_after_three_iterations() -> bool:
        calls["n"] += 1
        return calls["n"] > 3

    opt = Optimizer(load_problem("lane_change"), should_stop=stop_after_three_iterations)
    res = opt.solve()
    assert res.interrupted and res.status == "interrupted" and res.replay is None
    out = tmp_path / "stopped"
    res.save(out, plots=False)
    assert main(["report", str(out), "--quiet"]) == 0
    page = read_page(out)
    assert "This optimisation did not finish (interrupted)" in "".join(page.text)
    result = cell_table(page, "result")
    assert result["status"][1] == "interrupted" and result["complete"][1] == "no"
    assert result["IPOPT status"][1] == "User_Requested_Stop"
    assert "Path against the target" in alts(page)  # the missing figures were drawn


@pytest.mark.slow
def test_report_of_an_ensemble_folder(ensemble):
    page = read_page(ensemble)
    info = json.loads((ensemble / "ensemble.json").read_text())
    assert {"Bands", "Peak distributions"} <= alts(page)  # --no-plots: drawn by the report
    for img in page.images():
        assert embedded(img)[:8] == PNG_MAGIC
    header = (ensemble / "runs.csv").read_text().splitlines()[0].split(",")
    assert [c for c in page.tables["runs"][0][1]] == header
    runs_csv = [line.split(",") for line in (ensemble / "runs.csv").read_text().splitlines()[1:]]
    assert [row[header.index("seed")] for row in page.rows("runs")] == [r[header.index("seed")] for r in runs_csv]
    peaks = page.data("peaks")
    assert set(peaks) == set(info["peaks"])
    for q, dist in info["peaks"].items():
        assert float(peaks[q]["data-mean"]) == dist["mean"] and int(float(peaks[q]["data-n"])) == 4
    overview = cell_table(page, "ensemble")
    assert overview["runs"][1] == "4" and overview["seed"][1] == "3"
    bands = read_csv(ensemble / "ensemble.csv")
    spread = page.data("bands")
    assert float(spread["V"]["data-value"]) == np.max(bands["V_p95"] - bands["V_p5"])


def test_a_new_kind_of_folder_needs_its_builder(tmp_path, capsys):
    folder = tmp_path / "future"
    folder.mkdir()
    (folder / "summary.json").write_text(json.dumps({"kind": "future", "name": "t"}))
    assert main(["report", str(folder)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "summary.json" in err[0] and "'future'" in err[0]

    def future_page(path: Path) -> Page:
        return Page((Heading("tracking", level=1), Paragraph("closed loop"),
                     Table("tracking", ("item", "value"), (("rms error", "1.5"),))))

    rep = write_report(folder, kinds={"future": future_page})
    assert rep.kind == "future"
    page = read_page(folder)
    assert page.rows("tracking") == [["rms error", "1.5"]]


@pytest.mark.slow
def test_hints_lead_somewhere(optimized, runs, tmp_path, capsys):
    broken = tmp_path / "opt"
    shutil.copytree(optimized, broken)
    (broken / "voltages.csv").unlink()
    assert main(["report", str(broken)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "optimize folder" in err[0] and "voltages.csv" in err[0]
    assert "gaussopt simulate" not in err[0]  # not the hint that led into a wrong folder
    cut = tmp_path / "sim"
    shutil.copytree(runs["seed_turn"], cut)
    (cut / "summary.json").unlink()
    assert main(["report", str(cut)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "summary.json" in err[0] and "new folder" in err[0]
    assert main(["report", str(tmp_path / "nothing")]) == 2
    capsys.readouterr()
    (tmp_path / "plain").mkdir()
    assert main(["report", str(tmp_path / "plain")]) == 2
    err = capsys.readouterr().err
    assert "gaussopt simulate" in err and "`optimize`" in err and "`track`" in err and "--runs" in err


# ---- item 7: the disturbances are in the report -----------------------------------------------


@pytest.mark.slow
def test_road_and_slip_figures_are_embedded(runs):
    assert "Road and body heave" in alts(read_page(runs["rough_road"]))
    assert "Wheel slip" in alts(read_page(runs["slip_turn"]))
    assert not {"Road and body heave", "Wheel slip"} & alts(read_page(runs["seed_turn"]))
    for name in ("rough_road", "slip_turn"):
        for img in read_page(runs[name]).images():
            assert embedded(img)[:8] == PNG_MAGIC


@pytest.mark.slow
def test_slip_friction_road_suspension_seed_and_payload_rows(runs):
    tree = yaml.safe_load(resolve_problem("rough_road").read_text())
    rows = cell_table(read_page(runs["rough_road"]), "disturbances")
    susp = tree["disturbances"]["road"]["suspension"]
    assert float(rows["disturbances.road.suspension.stiffness"][2]) == float(susp["stiffness"])
    assert float(rows["disturbances.road.suspension.damping"][2]) == float(susp["damping"])
    assert float(rows["disturbances.road.amplitude.mean"][2]) == tree["disturbances"]["road"]["amplitude"]["mean"]
    assert int(rows["seed"][2]) == tree["seed"]
    payload = yaml.safe_load(resolve_problem("load_jump").read_text())["disturbances"]["payload"]
    rows = cell_table(read_page(runs["load_jump"]), "disturbances")
    assert float(rows["disturbances.payload.mass"][2]) == payload["mass"]
    assert float(rows["disturbances.payload.time"][2]) == payload["time"]
    mu = yaml.safe_load(resolve_problem("slip_turn").read_text())["robot"]["slip_friction"]
    page = read_page(runs["slip_turn"])
    assert float(cell_table(page, "parameters")["mu"][3]) == mu
    assert float(cell_table(page, "disturbances")["robot.slip_friction"][2]) == mu
    assert "None: a flat road" in "".join(read_page(runs["seed_turn"]).text)


@pytest.mark.slow
def test_with_slip_the_constraint_residual_is_labelled_as_the_slip_speed(runs):
    traj = read_csv(runs["slip_turn"] / "trajectory.csv")
    fastest = max(np.abs(traj[k]).max() for k in ("v_slip1", "v_slip2", "v_slip_lat"))
    page = read_page(runs["slip_turn"])
    row = next(cells for a, cells in page.tables["run"] if a.get("data-key") == "max_constraint_residual")
    assert "slip" in row[0] and "not an error" in row[0]
    assert row[1] == f"{fastest:.6g}"
    slip = page.data("slip")
    assert {k: float(v["data-value"]) for k, v in slip.items()} == {
        "long1": np.abs(traj["v_slip1"]).max(), "long2": np.abs(traj["v_slip2"]).max(),
        "lateral": np.abs(traj["v_slip_lat"]).max()}
    plain = read_page(runs["seed_turn"])
    row = next(cells for a, cells in plain.tables["run"] if a.get("data-key") == "max_constraint_residual")
    assert row[0] == "max constraint residual |A(q) qdot| (eq. 2)" and "slip" not in plain.tables


@pytest.mark.slow
def test_friction_events_name_their_contact_and_kind(runs):
    """Every slide or grip of slip_turn's events table is a change of that contact's
    ``sliding`` column in trajectory.csv (slide: 0 -> 1, grip: 1 -> 0)."""
    page = read_page(runs["slip_turn"])
    events = page.rows("events")
    assert events and not any("wheel 0" in c for row in events for c in row)
    traj = read_csv(runs["slip_turn"] / "trajectory.csv")
    column = {"long1": "sliding1", "long2": "sliding2", "lateral": "sliding_lat"}
    checked = 0
    for k, (t_text, contact, kind) in enumerate(events):
        name = contact.split(":")[0]
        if name not in column:
            assert contact.startswith(("wheel 1 (right), rolling friction", "wheel 2 (left), rolling friction"))
            assert kind in ("stick", "breakaway", "reverse", "roll on")
            continue
        assert kind in ("slide", "grip", "slide reverses", "slide on"), kind
        t = float(t_text)
        later = [float(r[0]) for r in events[k + 1:] if r[1].split(":")[0] == name]
        after = int(np.searchsorted(traj["t"], t, side="right"))
        if kind in ("slide", "grip") and (not later or later[0] > traj["t"][after]):
            before = traj[column[name]][after - 1]
            assert (before, traj[column[name]][after]) == ((0, 1) if kind == "slide" else (1, 0)), (t, name, kind)
            checked += 1
    assert checked >= 6
    note = next(t for t in page.text if "grip:" in t)
    assert "slide: a gripping contact starts to slide" in note


# ---- item 11: narrow screens ---------------------------------------------------------------------


def _css_rules(css: str) -> dict[str, str]:
    return {sel.strip(): body for sel, body in re.findall(r"([^{}]+)\{([^{}]*)\}", css)}


def _png_dpi(data: bytes) -> float:
    """The resolution of a PNG from its pHYs chunk [dots per inch]."""
    pos = 8
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        if kind == b"pHYs":
            ppx, _, unit = struct.unpack(">IIB", data[pos + 8:pos + 17])
            assert unit == 1  # per metre
            return ppx * 0.0254
        pos += 12 + length
    raise AssertionError("no pHYs chunk")


@pytest.mark.slow
def test_the_page_reads_on_a_narrow_screen(runs):
    from matplotlib import font_manager, rcParams

    text = (runs["slip_turn"] / "report.html").read_text(encoding="utf-8")
    page = read_page(runs["slip_turn"])
    assert any(tag == "meta" and a.get("name") == "viewport" and "width=device-width" in (a.get("content") or "")
               for tag, a in page.tags)
    widths = [int(w) for w in re.findall(r"@media \(max-width: (\d+)px\)", page.style)]
    assert widths and max(widths) >= NARROW_PX
    rules = _css_rules(re.sub(r"@media[^{]*\{", "", page.style))
    assert "overflow-x: auto" in rules["div.scroll"] and "overflow-x: auto" in rules["figure"]
    assert "overflow-wrap: anywhere" in rules["td"]  # robot.platform.yaw_inertia breaks at 420 px
    # every table sits in a frame that scrolls sideways, so none runs off the page
    tags = [(t, a) for t, a in page.tags if t in ("div", "table")]
    for k, (tag, _) in enumerate(tags):
        if tag == "table":
            assert tags[k - 1] == ("div", {"class": "scroll"})
    assert text.count("<table") == text.count('<div class="scroll"><table')
    small_pt = font_manager.font_scalings["small"] * rcParams["font.size"]
    for img in page.images():
        data = embedded(img)
        if data[:8] != PNG_MAGIC:
            continue
        width = struct.unpack(">I", data[16:20])[0]
        shown = int(re.fullmatch(r"min-width: (\d+)px", img.get("style") or "").group(1))
        smallest = small_pt / 72.0 * _png_dpi(data) * shown / width
        assert smallest >= MIN_TEXT_PX, (img.get("alt"), smallest)
        assert int(img["width"]) == width  # the page reserves the figure's place


# ---- scale: a long run is read in blocks ---------------------------------------------------------


@pytest.mark.slow
def test_a_table_read_in_blocks_is_the_table(runs, monkeypatch):
    """scan_table in blocks of 4 kB (about 40 rows of reactions.csv) against read_csv of
    the whole file: the kept rows are every 7th and the last, and the peaks, their times
    and the nonzero counts are those of every row."""
    import gaussopt.output.report.folder as report

    monkeypatch.setattr(report, "SCAN_BYTES", 4096)
    path = runs["slip_turn"] / "reactions.csv"
    full = read_csv(path)
    scan = report.scan_table(path, ("F_lat",), every=7, derived={"R12": lambda c: np.hypot(c["R12_x"], c["R12_y"])})
    n = len(full["t"])
    assert scan.rows == n
    keep = np.append(np.arange(0, n, 7), n - 1) if (n - 1) % 7 else np.arange(0, n, 7)
    for name, col in full.items():
        assert np.array_equal(scan.columns[name], col[keep], equal_nan=True), name
        mag = np.abs(col)
        k = int(np.argmax(np.where(np.isfinite(mag), mag, -np.inf)))
        assert (scan.stats[name].peak, scan.stats[name].t) == (mag[k], full["t"][k]), name
        assert scan.stats[name].nonzero == np.count_nonzero(np.isfinite(col) & (col != 0)), name
    r12 = np.hypot(full["R12_x"], full["R12_y"])
    assert scan.stats["R12"].peak == r12.max()


@pytest.mark.slow
def test_a_long_run_keeps_exact_peaks_with_fewer_rows(runs, monkeypatch, tmp_path):
    import gaussopt.output.report as report
    import gaussopt.output.report.folder as folder

    monkeypatch.setattr(folder, "REPORT_ROWS", 500)  # slip_turn's 3501 rows: every 8th is kept
    folder = tmp_path / "slip"
    shutil.copytree(runs["slip_turn"], folder)
    run = report.load_run(folder)
    traj, reac = read_csv(folder / "trajectory.csv"), read_csv(folder / "reactions.csv")
    assert run.rows == len(traj["t"]) and len(run.trajectory["t"]) <= 501
    assert run.trajectory["t"][-1] == traj["t"][-1]
    peaks = {p.key: p for p in report.peak_values(run)}
    k = int(np.argmax(np.abs(reac["F_lat"])))
    assert (peaks["F_lat"].value, peaks["F_lat"].t) == (np.abs(reac["F_lat"]).max(), reac["t"][k])
    assert peaks["R12"].value == np.hypot(reac["R12_x"], reac["R12_y"]).max()
    assert peaks["i2"].value == np.abs(traj["i2"]).max()
    assert main(["report", str(folder), "--quiet"]) == 0
    slip = read_page(folder).data("slip")
    assert float(slip["long2"]["data-value"]) == np.abs(traj["v_slip2"]).max()
    sliding = cell_table(read_page(folder), "slip")["long1"][4]
    assert float(sliding) == pytest.approx(np.count_nonzero(traj["sliding1"]) * 1e-3, rel=1e-12)


@pytest.mark.slow
def test_a_malformed_row_is_named(runs, tmp_path, capsys):
    folder = tmp_path / "bad"
    shutil.copytree(runs["seed_turn"], folder)
    lines = (folder / "reactions.csv").read_text().splitlines(keepends=True)
    lines[100] = lines[100].replace(",", ",x", 1)
    (folder / "reactions.csv").write_text("".join(lines))
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "reactions.csv" in err[0] and "row" in err[0]
