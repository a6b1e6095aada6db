"""``python -m gaussopt``: the same as the ``gaussopt`` command (:func:`gaussopt.cli.run`)."""

from gaussopt.cli import run

if __name__ == "__main__":
    run()
