"""``gaussopt report`` and ``gaussopt animate``: the commands that take a folder this
tool wrote."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_OK, BadInput


def add_parsers(sub) -> None:
    rep = sub.add_parser("report", help="write report.html and report.md for a run folder")
    rep.add_argument("run", help="a run folder written by `gaussopt simulate --out`")
    rep.add_argument("--quiet", action="store_true", help="print nothing but errors")
    rep.set_defaults(handler=run_report)
    ani = sub.add_parser("animate", help="write an animation of a run folder (animation.gif)")
    ani.add_argument("run", help="a run folder written by `gaussopt simulate --out`")
    ani.add_argument("--fps", type=float, default=20.0, help="frames per second (default: 20)")
    ani.add_argument("--duration", type=float, default=None,
                     help="length of the video [s] (default: real time, sped up to fit --max-frames)")
    ani.add_argument("--max-frames", type=int, default=200, help="most frames (default: 200)")
    ani.add_argument("--format", choices=("gif", "mp4"), default=None,
                     help="gif (Pillow) or mp4 (needs ffmpeg); default: from --out, else gif")
    ani.add_argument("--out", default=None, help="output file (default: RUN/animation.FORMAT)")
    ani.add_argument("--quiet", action="store_true", help="print nothing but errors")
    ani.set_defaults(handler=run_animate)


def write_report_of(run_dir: Path, quiet: bool) -> None:
    """Write a folder's report; print where (unless quiet)."""
    from ..output import report_track  # noqa: F401 - registers a track folder's sections
    from ..output.report import ReportError, write_report

    try:
        rep = write_report(run_dir)
    except ReportError as exc:
        raise BadInput(str(exc)) from None
    if not quiet:
        print(f"report: {rep.html} and {rep.markdown.name} ({rep.wall_time_s:.2f} s)")


def run_report(args) -> int:
    write_report_of(Path(args.run), args.quiet)
    return EXIT_OK



def run_animate(args) -> int:
    from ..output.scene import AnimationError, load_run

    fmt = args.format
    if fmt is None:
        fmt = "mp4" if args.out and Path(args.out).suffix.lower() == ".mp4" else "gif"
    try:
        from ..output.animation import write_animation

        run = load_run(args.run)
        res = write_animation(run, args.out, fps=args.fps, duration=args.duration,
                              max_frames=args.max_frames, fmt=fmt)
    except AnimationError as exc:
        raise BadInput(str(exc)) from None
    if not args.quiet:
        for note in run.notes:
            print(f"animate: note: {note}", file=sys.stderr)
        print(
            f"animation: {res.path} ({res.n_frames} frames at {res.fps:.3g} fps, "
            f"{res.video_duration_s:.3g} s, {res.speedup:.2g}x real time, "
            f"{res.bytes / 1e6:.2f} MB, {res.wall_time_s:.2f} s)"
        )
    return EXIT_OK
