"""``gaussopt animate`` and ``scripts/paper_figures.py``: every shipped problem animates,
the GIF has the frames asked for and a bounded size, bad input gives exit 2 with one line,
and what is drawn follows the README's conventions (wheel 1 on the right, casters ahead,
traction along the heading, lateral force to the left, towards the centre of a left turn)."""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gaussopt.output.scene import (
    FORCE_ARROW_MAX, AnimationError, Geometry, force_scale, frame_schedule, load_run, make_run, platform_parts, to_world,
)
from gaussopt.cli import main
from gaussopt.output.tables import read_csv, write_csv
from gaussopt.problem import load_problem, resolve_problem, shipped_problems

from helpers import stderr_lines, subprocess_env

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "paper_figures.py"
FRAME_PIXELS = (512, 384)
"""A frame: 6.4 x 4.8 in at 80 dpi (gaussopt.output.animation.ANIMATION_FIGSIZE, ANIMATION_DPI)."""
GIF_BYTES_FIRST = 30_000
GIF_BYTES_PER_FRAME = 15_000
"""Size bound of a GIF: about 8 kB per frame are measured for frames that differ a lot
(5 frames over a whole run), 6 kB for 100 consecutive frames of seed_turn (Pillow stores only
the changed rectangle of a frame); the bound is twice that, so that a change of the drawing
that blows up the file (dithering, a larger figure, full-frame changes) fails."""
SEED_GIF_MAX_BYTES = 1_500_000
"""The default seed_turn GIF (100 frames) must fit the README's gallery budget."""
PNG_MAX_BYTES = 150_000
"""Gallery budget of one paper figure."""
SUBPROCESS_TIMEOUT_S = 300
"""Only there so that a hang fails instead of blocking CI (the script takes ~3 s)."""
SHIPPED = [p.stem for p in shipped_problems()]
SIMULABLE = [p.stem for p in shipped_problems() if load_problem(p).voltages is not None]
"""Shipped problems with a voltage schedule (`gaussopt simulate` writes their run folder);
the others have a target, and `gaussopt optimize` writes theirs."""
OPTIMIZE_INTERVALS = "10"
"""A coarse collocation grid, enough for a run folder to animate (about 1 s per problem)."""


def gif_bound(n_frames: int) -> int:
    return GIF_BYTES_FIRST + GIF_BYTES_PER_FRAME * n_frames


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Every shipped problem simulated once (CSV and JSON only) into its own folder."""
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for name in SIMULABLE:
        folder = base / name
        assert main(["simulate", name, "--out", str(folder), "--no-plots", "--quiet"]) == 0
        out[name] = folder
    return out


def copy_run(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("animation.*"))
    return dst


# ---- the command ----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_problem_animates(runs, tmp_path: Path, name: str) -> None:
    """A simulated problem from its `simulate` folder, a target problem from the folder of
    a coarse `optimize` (drawn between the collocation points, with its target path)."""
    if name in runs:
        folder = copy_run(runs[name], tmp_path / name)
    else:
        folder = tmp_path / name
        code = main(["optimize", name, "--out", str(folder), "--intervals", OPTIMIZE_INTERVALS,
                     "--no-plots", "--quiet"])
        if code != 0:
            pytest.skip(f"`gaussopt optimize {name}` failed (exit {code}): tested with the optimiser")
        assert load_run(folder).target
    assert main(["animate", str(folder), "--max-frames", "5", "--quiet"]) == 0
    gif = folder / "animation.gif"
    with Image.open(gif) as im:
        assert im.format == "GIF"
        assert im.n_frames == 5
        assert im.size == FRAME_PIXELS
    assert gif.stat().st_size < gif_bound(5)
    leftovers = [p.name for p in folder.iterdir() if p.name.startswith(".")]
    assert leftovers == [], "the temporary file of the atomic write was left behind"


@pytest.mark.slow
def test_seed_turn_default_gif(runs, tmp_path: Path, capsys) -> None:
    """Defaults: real time at 20 fps, so the 5 s run gives 100 frames of 50 ms, within the
    gallery's budget; the command says what it wrote."""
    folder = copy_run(runs["seed_turn"], tmp_path / "seed_turn")
    assert main(["animate", str(folder)]) == 0
    gif = folder / "animation.gif"
    with Image.open(gif) as im:
        assert im.n_frames == 100
        assert im.info["duration"] == 50
    size = gif.stat().st_size
    assert size < min(SEED_GIF_MAX_BYTES, gif_bound(100))
    out = capsys.readouterr().out
    assert "100 frames" in out and str(gif) in out


@pytest.mark.slow
def test_out_fps_and_duration(runs, tmp_path: Path) -> None:
    """--out, and --duration with --fps: 2 s of video at 10 fps is 20 frames of 100 ms."""
    target = tmp_path / "elsewhere" / "turn.gif"
    assert main(["animate", str(runs["seed_turn"]), "--fps", "10", "--duration", "2",
                 "--out", str(target), "--quiet"]) == 0
    with Image.open(target) as im:
        assert im.n_frames == 20
        assert im.info["duration"] == 100


@pytest.mark.slow
def test_mp4_without_ffmpeg_is_bad_input(runs, tmp_path: Path, monkeypatch, capsys) -> None:
    from matplotlib.animation import FFMpegWriter

    monkeypatch.setattr(FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # nor the video extra's binary
    folder = copy_run(runs["straight"], tmp_path / "straight")
    assert main(["animate", str(folder), "--format", "mp4", "--max-frames", "3"]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1
    assert "ffmpeg" in lines[0] and "mp4" in lines[0]
    assert not list(folder.glob("*.mp4")) and not list(folder.glob(".*"))
    # the suffix of --out picks the format too
    assert main(["animate", str(folder), "--out", str(folder / "a.mp4")]) == 2
    assert "ffmpeg" in capsys.readouterr().err


@pytest.mark.slow
def test_mp4_with_ffmpeg(runs, tmp_path: Path) -> None:
    """An MP4 through ffmpeg (the system's, or the video extra's, which the test extra
    installs): an ISO media file (an ``ftyp`` box first) whose frames ffmpeg itself counts."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg") if not shutil.which("ffmpeg") else None
    folder = copy_run(runs["straight"], tmp_path / "straight")
    assert main(["animate", str(folder), "--format", "mp4", "--max-frames", "4", "--quiet"]) == 0
    video = folder / "animation.mp4"
    head = video.read_bytes()[:12]
    assert head[4:8] == b"ftyp", head
    if imageio_ffmpeg is not None:
        frames, _ = imageio_ffmpeg.count_frames_and_secs(str(video))
        assert frames == 4


@pytest.mark.slow
def test_missing_folder_or_trajectory_is_bad_input(runs, tmp_path: Path, capsys) -> None:
    assert main(["animate", str(tmp_path / "nowhere")]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "nowhere" in lines[0]

    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["animate", str(empty)]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "trajectory.csv" in lines[0]

    no_summary = copy_run(runs["straight"], tmp_path / "no_summary")
    (no_summary / "summary.json").unlink()
    assert main(["animate", str(no_summary)]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    assert len(lines) == 1 and "summary.json" in lines[0]
    assert list(empty.iterdir()) == []


def exit_code(argv: list[str]) -> int:
    """main's return value, or the code argparse exits with on a usage error."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [["--fps", "0"], ["--max-frames", "0"], ["--duration", "-1"], ["--out", "x.png"],
     ["--format", "gif", "--out", "x.mp4"], ["--format", "avi"], ["--fps", "fast"]],
)
def test_bad_options_are_bad_input(runs, argv, capsys) -> None:
    assert exit_code(["animate", str(runs["straight"]), *argv]) == 2
    lines = stderr_lines(capsys.readouterr().err)
    if argv in (["--format", "avi"], ["--fps", "fast"]):  # argparse: usage, then the error
        assert lines[-1].startswith("gaussopt animate: error:")
    else:
        assert len(lines) == 1 and lines[0].startswith("gaussopt: ")


@pytest.mark.slow
def test_reactions_without_matching_rows_are_left_out(runs, tmp_path: Path, capsys) -> None:
    """A reactions.csv of another length is not drawn, and the command says so."""
    folder = copy_run(runs["straight"], tmp_path / "straight")
    reac = read_csv(folder / "reactions.csv")
    write_csv(folder / "reactions.csv", {k: v[:10] for k, v in reac.items()})
    assert load_run(folder).reactions is None
    assert main(["animate", str(folder), "--max-frames", "2"]) == 0
    assert "forces not drawn" in capsys.readouterr().err


@pytest.mark.slow
def test_coarse_run_is_drawn_between_samples(runs, tmp_path: Path) -> None:
    """A run with fewer rows than frames (every 250th row of `straight`: 17 rows over 4 s)
    still gives the frames asked for, drawn between the rows, and keeps real time."""
    folder = copy_run(runs["straight"], tmp_path / "coarse")
    for csv in ("trajectory.csv", "reactions.csv"):
        cols = read_csv(folder / csv)
        write_csv(folder / csv, {k: v[::250] for k, v in cols.items()})
    assert load_run(folder).t.size == 17
    assert main(["animate", str(folder), "--fps", "10", "--quiet"]) == 0
    with Image.open(folder / "animation.gif") as im:
        assert im.n_frames == 40 and im.info["duration"] == 100


# ---- the frame schedule ---------------------------------------------------------------


def test_frame_schedule() -> None:
    t5 = np.linspace(0.0, 5.0, 5001)
    s = frame_schedule(t5)
    assert s.n_frames == 100 and s.fps == 20.0 and s.indices[0] == 0 and s.indices[-1] == 5000
    assert s.speedup(t5) == pytest.approx(1.0, rel=0.02)
    # 60 s at 1 ms: capped at 200 frames, played 6x faster at 20 fps
    t60 = np.linspace(0.0, 60.0, 60001)
    s = frame_schedule(t60)
    assert s.n_frames == 200 and s.fps == 20.0 and s.video_duration == 10.0
    # a set video length that needs more frames than allowed keeps the length, lowers fps
    s = frame_schedule(t60, fps=20, duration=30.0, max_frames=150)
    assert s.n_frames == 150 and s.fps == pytest.approx(5.0) and s.video_duration == pytest.approx(30.0)
    # frames are distinct samples, nearest to evenly spaced times
    assert np.all(np.diff(s.indices) > 0)
    s = frame_schedule(np.array([0.0, 1.0, 2.0]), max_frames=50)
    assert list(s.indices) == [0, 1, 2] and s.times.size == 40 and s.coarse
    assert frame_schedule(np.array([0.0])).n_frames == 1
    for bad in ({"fps": 0.0}, {"max_frames": 0}, {"duration": 0.0}, {"fps": math.inf}):
        with pytest.raises(AnimationError):
            frame_schedule(t5, **bad)


# ---- geometry and directions (README "Conventions") ------------------------------------

GEOM = Geometry(a=0.15, b=0.60, l=0.25, r=0.08)


def test_platform_parts_follow_the_conventions() -> None:
    P = platform_parts(GEOM)
    assert P["wheel1"].mean(axis=0) == pytest.approx([0.0, -GEOM.l])  # wheel 1 at y1 = -l
    assert P["wheel2"].mean(axis=0) == pytest.approx([0.0, GEOM.l])
    for k in (1, 2):
        w = P[f"wheel{k}"]
        assert np.ptp(w[:, 0]) == pytest.approx(2 * GEOM.r)  # length 2r along the heading
    assert P["casters"] == pytest.approx(np.array([[GEOM.b, -GEOM.l], [GEOM.b, GEOM.l]]))
    assert P["C1"] == pytest.approx([GEOM.a, 0.0])
    x0, x1 = P["outline"][:, 0].min(), P["outline"][:, 0].max()
    y0, y1 = P["outline"][:, 1].min(), P["outline"][:, 1].max()
    assert x0 < -GEOM.r and x1 > GEOM.b + GEOM.caster_radius  # behind the axle, beyond the casters
    assert y1 == -y0 and GEOM.l < y1 < 1.5 * GEOM.l  # width ~ 2l + margin, wheels inside
    assert P["label1"][1] < -y1 and P["label2"][1] > y1
    assert P["heading"][1, 0] > P["heading"][0, 0] >= x1


def test_wheel_one_is_on_the_right_facing_forward() -> None:
    """Heading north (psi = pi/2): forward is +y, the right-hand side is +x (east)."""
    P = platform_parts(GEOM)
    x, y, psi = 1.0, 2.0, math.pi / 2
    w1 = to_world(P["wheel1"].mean(axis=0), x, y, psi)
    w2 = to_world(P["wheel2"].mean(axis=0), x, y, psi)
    casters = to_world(P["casters"], x, y, psi)
    assert w1 == pytest.approx([x + GEOM.l, y])
    assert w2 == pytest.approx([x - GEOM.l, y])
    assert np.all(casters[:, 1] == pytest.approx(y + GEOM.b))  # ahead of the axle
    forward = np.array([math.cos(psi), math.sin(psi)])
    right = np.array([math.sin(psi), -math.cos(psi)])
    assert np.dot(w1 - [x, y], right) > 0 > np.dot(w2 - [x, y], right)
    assert np.all((casters - [x, y]) @ forward > 0)


def quivers(fig):
    from matplotlib.quiver import Quiver

    ax = fig.axes[0]
    return [c for c in ax.collections if isinstance(c, Quiver)]


def test_force_arrows_point_as_the_signs_say() -> None:
    """Synthetic run heading north: F_trac > 0 is drawn forward (+y), F_lat > 0 to the
    left (-x), each scaled so that its largest value is FORCE_ARROW_MAX long."""
    n = 3
    traj = {"t": np.arange(n, dtype=float), "x": np.zeros(n), "y": np.zeros(n),
            "psi": np.full(n, math.pi / 2)}
    reac = {"F_trac1": np.array([0.0, 40.0, 20.0]), "F_trac2": np.array([0.0, -10.0, 20.0]),
            "F_lat1": np.array([0.0, 5.0, 2.0]), "F_lat2": np.array([0.0, 5.0, 2.0])}
    problem = {"robot": {"platform": {"com_offset": GEOM.a, "wheelbase": GEOM.b},
                         "wheels": {"half_track": GEOM.l, "radius": GEOM.r}}}
    run = make_run("synthetic", traj, problem, reac)
    assert force_scale(run.reactions, "traction") == pytest.approx(FORCE_ARROW_MAX / 40.0)
    assert force_scale(run.reactions, "lateral") == pytest.approx(FORCE_ARROW_MAX / 5.0)

    from gaussopt.output.animation import frame_figure

    fig = frame_figure(run, 1)
    traction, lateral = quivers(fig)
    # offsets: the wheel centres, wheel 1 on the right (+x when heading north)
    assert traction.get_offsets() == pytest.approx(np.array([[GEOM.l, 0.0], [-GEOM.l, 0.0]]))
    assert traction.U == pytest.approx([0.0, 0.0], abs=1e-12)
    assert traction.V == pytest.approx([40.0, -10.0])  # forward is +y
    assert lateral.U == pytest.approx([-5.0, -5.0])  # left of north is -x
    assert lateral.V == pytest.approx([0.0, 0.0], abs=1e-12)
    # drawn length: F * scale in data units
    assert 1.0 / traction.scale * 40.0 == pytest.approx(FORCE_ARROW_MAX)


@pytest.mark.slow
def test_seed_turn_lateral_force_points_to_the_centre_of_the_turn(runs) -> None:
    """In seed_turn after t = 2 s the robot turns left (Omega > 0); the drawn lateral
    arrows point from the axle towards the centre of curvature A + (V/Omega) y1_hat."""
    from gaussopt.output.animation import frame_figure

    run = load_run(runs["seed_turn"])
    tr = run.traj
    for t_probe in (2.5, 4.0):
        i = int(np.searchsorted(tr["t"], t_probe))
        assert tr["Omega"][i] > 0.1 and tr["V"][i] > 0.1
        psi = tr["psi"][i]
        left = np.array([-math.sin(psi), math.cos(psi)])
        A = np.array([tr["x"][i], tr["y"][i]])
        centre = A + tr["V"][i] / tr["Omega"][i] * left
        _, lateral = quivers(frame_figure(run, i))
        for k in range(2):
            arrow = np.array([lateral.U[k], lateral.V[k]])
            towards_centre = (centre - lateral.get_offsets()[k]) / np.linalg.norm(centre - A)
            assert np.dot(arrow, towards_centre) > 0.99 * np.linalg.norm(arrow) * np.linalg.norm(towards_centre)


# ---- road and payload -------------------------------------------------------------------


@pytest.mark.slow
def test_road_and_payload_are_drawn_when_present(runs, tmp_path: Path) -> None:
    """A run folder with the road columns s, h, z and a payload in the problem: the frame
    gets the road strip, and the payload appears from its time on."""
    folder = copy_run(runs["seed_turn"], tmp_path / "road")
    tr = read_csv(folder / "trajectory.csv")
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(tr["x"]), np.diff(tr["y"])))])
    tr.update(s=s, h=0.01 * np.sin(s / 0.1), z=0.005 * np.sin(s / 0.1), zdot=np.zeros_like(s))
    write_csv(folder / "trajectory.csv", tr)
    summary = json.loads((folder / "summary.json").read_text())
    summary["problem"]["disturbances"] = {
        "payload": {"mass": 30.0, "time": 2.0, "position": [0.15, 0.0], "mode": "continuous"}
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    run = load_run(folder)
    assert run.road and len(run.payloads) == 1 and run.payloads[0].time == 2.0

    from matplotlib.patches import Polygon

    from gaussopt.output.animation import frame_figure

    orange = (1.0, 127 / 255, 14 / 255)
    for t_probe, visible in ((1.0, False), (3.0, True)):
        fig = frame_figure(run, int(np.searchsorted(tr["t"], t_probe)))
        assert len(fig.axes) == 2  # plan view and road strip
        payload = [p for p in fig.axes[0].patches if isinstance(p, Polygon)
                   and p.get_facecolor()[:3] == pytest.approx(orange, abs=1e-3)]
        assert len(payload) == 1 and payload[0].get_visible() is visible
    assert main(["animate", str(folder), "--max-frames", "4", "--quiet"]) == 0
    with Image.open(folder / "animation.gif") as im:
        assert im.n_frames == 4


@pytest.mark.slow
def test_animation_never_imports_pyplot(runs, tmp_path: Path) -> None:
    """In a fresh interpreter without a display: animating loads matplotlib, not pyplot."""
    code = (
        "import sys\n"
        "from gaussopt.output.scene import load_run\n"
        "from gaussopt.output.animation import write_animation\n"
        f"write_animation(load_run({str(runs['straight'])!r}), {str(tmp_path / 'a.gif')!r}, max_frames=2)\n"
        "print('PYPLOT' if 'matplotlib.pyplot' in sys.modules else 'CLEAN')\n"
    )
    env = subprocess_env()
    env.pop("MPLBACKEND", None)
    env["DISPLAY"] = ""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=SUBPROCESS_TIMEOUT_S)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "CLEAN"


# ---- scripts/paper_figures.py --------------------------------------------------------------


@pytest.mark.slow
def test_paper_figures_script(tmp_path: Path) -> None:
    out = tmp_path / "figs"
    env = subprocess_env()
    res = subprocess.run([sys.executable, str(SCRIPT), "--out", str(out)], capture_output=True,
                         text=True, env=env, timeout=SUBPROCESS_TIMEOUT_S, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    pngs = ["fig2a_path.png", "fig2b_snapshots.png", "fig3_speed.png"]
    have_fig4 = _shipped_exists("load_jump") and any(_has_road(p) for p in shipped_problems())
    if have_fig4:
        pngs += ["fig4a_road.png", "fig4b_load_jump.png"]
    else:
        assert "Fig. 4 needs" in res.stdout
    for name in pngs:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) < PNG_MAX_BYTES, f"{name} is {len(data)} bytes"
    captions = (out / "captions.md").read_text(encoding="utf-8")
    for name in pngs:
        assert name in captions
    assert "eq. 2" in captions and "eq. 4" in captions and "eq. 14" in captions
    if have_fig4:
        assert "eq. 17" in captions


def _shipped_exists(name: str) -> bool:
    try:
        resolve_problem(name)
    except ValueError:
        return False
    return True


def _has_road(path: Path) -> bool:
    raw = load_problem(path).raw
    dist = raw.get("disturbances") if isinstance(raw, dict) else None
    return isinstance(dist, dict) and dist.get("road") is not None


@pytest.mark.slow
def test_paper_figure_4_panels_draw(tmp_path: Path) -> None:
    """Fig. 4 waits for the rough road and load jump; its two panels already draw from
    columns of the announced form (s, h, z; V, Omega), so they are ready when the runs are."""
    spec = importlib.util.spec_from_file_location("paper_figures", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    problem = load_problem(resolve_problem("straight"))
    t = np.linspace(0.0, 5.0, 501)
    s = 0.8 * t
    cols = {"t": t, "s": s, "h": 0.01 * np.sin(3 * s), "z": 0.004 * np.sin(3 * s - 0.3),
            "V": 0.8 * (1 - np.exp(-t)), "Omega": np.zeros_like(t)}
    from gaussopt.output.figures.common import save_figure

    for fig, name in ((mod.fig4a(problem, cols), "a.png"), (mod.fig4b(problem, cols, 2.0), "b.png")):
        save_figure(fig, tmp_path / name, dpi=80)
        assert (tmp_path / name).stat().st_size > 1000
