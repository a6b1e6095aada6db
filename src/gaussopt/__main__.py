"""``python -m gaussopt`` and the ``gaussopt`` console script: :func:`gaussopt.cli.run`.

The library loads with SIGINT and SIGTERM held back (blocked, so pending rather than lost).
A Ctrl-C or SIGTERM that comes while it loads is acted on once it has loaded, and ends the
command as any interruption does: one line, exit 130. It never lands inside a module's
initialisation, where a compiled extension could turn it into an import error or leave the
interpreter to end by the signal itself."""

import gc
import signal
import sys

_STOP = (signal.SIGINT, signal.SIGTERM)
_HOLD = hasattr(signal, "pthread_sigmask")


def _interrupt(signum, frame):  # noqa: ARG001
    raise KeyboardInterrupt


def _interrupted() -> None:
    """End the process as an interruption: both signals ignored from now on (one still held
    back is discarded), one line, exit 130."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if _HOLD:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP)
    print("gaussopt: interrupted", file=sys.stderr)
    exec("None", {})  # noqa: S102 - clears CPython's note of an interrupt caught (cli.main.forget_caught_interrupt)
    sys.exit(130)


def console() -> None:
    """Load the command modules and the library with the stop signals held back, SIGTERM
    raising KeyboardInterrupt as SIGINT does until the command sets its own handling, then
    run the command line (:func:`gaussopt.cli.run`). The cyclic garbage collector is off
    while they load (its 70 or so collections would find nothing: 10 to 20 ms), and what
    they made is then frozen out of its reach (:func:`gc.freeze`)."""
    if _HOLD:
        signal.pthread_sigmask(signal.SIG_BLOCK, _STOP)
    collecting = gc.isenabled()
    gc.disable()  # the modules' objects live as long as the process: a collection finds nothing
    try:
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _interrupt)
        from gaussopt.cli import run
        from gaussopt.cli.main import preload

        preload()
        gc.freeze()  # ... and stays out of the collector's reach
        if collecting:
            gc.enable()
        if _HOLD and set(_STOP) & signal.sigpending():
            _interrupted()
        if _HOLD:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP)
    except KeyboardInterrupt:
        _interrupted()
    run()


if __name__ == "__main__":
    console()
