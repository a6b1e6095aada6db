"""``gaussopt report`` and ``gaussopt animate``: the commands that take a folder this
tool wrote."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import EXIT_OK, BadInput, Progress


def add_parsers(sub) -> None:
    """Add the ``report`` and ``animate`` subcommands to ``sub`` (the top-level parser's
    subparsers)."""
    rep = sub.add_parser(
        "report", help="write report.html and report.md for a folder gaussopt wrote",
        description="Write report.html (one self-contained page: figures embedded, no links out) "
                    "and report.md into a folder written by `gaussopt simulate`, `optimize`, "
                    "`track`, `identify`, `simulate --runs N` or `track --runs N`.")
    rep.add_argument("run", metavar="FOLDER",
                     help="the folder (a run, an optimisation, a tracked run, an identification, "
                          "an ensemble or a track ensemble)")
    rep.add_argument("--quiet", action="store_true", help="print nothing but errors")
    rep.set_defaults(handler=run_report)
    ani = sub.add_parser("animate", help="write an animation of a run folder (animation.gif)",
                         description="Animate a folder written by `gaussopt simulate`, `optimize`, "
                                     "`track` or `identify` (any folder with a trajectory): the robot "
                                     "in the plane, its wheel forces, the road, the payload and the "
                                     "target path when there are. Ensemble folders (`--runs N`) hold "
                                     "no single trajectory and are refused.")
    ani.add_argument("run", metavar="FOLDER",
                     help="a folder written by `gaussopt simulate`, `optimize`, `track` or `identify`")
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
    """Write a folder's ``report.html`` and ``report.md``; print where (unless ``quiet``).

    Raises
    ------
    BadInput
        If ``run_dir`` is not a folder gaussopt wrote.
    gaussopt.output.atomic.OutputError
        If the folder cannot be written.
    """
    from ..output.atomic import prepare_output_dir
    from ..output.report import ReportError, folder_kind, write_report

    try:
        folder_kind(run_dir)  # a folder this tool wrote, before checking that it can be written
        prepare_output_dir(run_dir)  # the report goes into it (OutputError: exit 2)
        rep = write_report(run_dir)
    except ReportError as exc:
        raise BadInput(str(exc)) from None
    if not quiet:
        print(f"report ({rep.kind}): {rep.html} and {rep.markdown.name} ({rep.wall_time_s:.2f} s)")


def run_report(args) -> int:
    """``gaussopt report FOLDER``: :func:`write_report_of`. Returns the exit code 0 (bad
    input raises)."""
    write_report_of(Path(args.run), args.quiet)
    return EXIT_OK


def run_animate(args) -> int:
    """``gaussopt animate``: the animation of a run folder, written to ``--out`` or into the folder.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        The exit code: 0 ok (bad input raises).
    """
    from ..output.atomic import prepare_output_dir
    from ..output.scene import AnimationError, load_run

    fmt = args.format
    if fmt is None:
        fmt = "mp4" if args.out and Path(args.out).suffix.lower() == ".mp4" else "gif"
    try:
        from ..output.animation import write_animation

        run = load_run(args.run)
        if args.out is not None:  # a bad --out is found before the frames are drawn
            out = Path(args.out)
            if out.is_dir():
                raise BadInput(f"--out {out}: expected a file name (animation.{fmt}), got a folder")
            prepare_output_dir(out.parent)
        else:
            prepare_output_dir(run.folder)
        bar = None if args.quiet else Progress("animating")
        res = write_animation(run, args.out, fps=args.fps, duration=args.duration,
                              max_frames=args.max_frames, fmt=fmt,
                              progress=None if bar is None else lambda done, total: bar.count(done, total, "frames"))
        if bar is not None:
            bar.close()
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
