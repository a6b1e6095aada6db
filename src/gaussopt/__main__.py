"""``python -m gaussopt`` and the ``gaussopt`` console script: :func:`gaussopt.cli.run`.
A Ctrl-C or SIGTERM while the command modules load ends it as any interruption does: one
line, exit 130, no traceback of the import."""

import sys


def _interrupt(signum, frame):  # noqa: ARG001
    raise KeyboardInterrupt


def console() -> None:
    """Load the command modules, SIGTERM raising KeyboardInterrupt as SIGINT does until the
    command sets its own handling, then run the command line (:func:`gaussopt.cli.run`)."""
    try:
        import signal

        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _interrupt)
        from gaussopt.cli import run
    except KeyboardInterrupt:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print("gaussopt: interrupted", file=sys.stderr)
        sys.exit(130)
    run()


if __name__ == "__main__":
    console()
