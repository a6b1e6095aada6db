"""``python -m gaussopt``: the same as the ``gaussopt`` command (:func:`gaussopt.cli.run`).
A Ctrl-C while the command modules load ends it as any interruption does: one line, exit
130, no traceback of the import."""

import signal
import sys

if __name__ == "__main__":
    try:
        from gaussopt.cli import run
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("gaussopt: interrupted", file=sys.stderr)
        sys.exit(130)
    run()
