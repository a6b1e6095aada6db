"""The ``gaussopt`` command: :func:`main` parses, loads, calls the library and writes."""

from .common import EXIT_BAD_INPUT, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, LineInPlace
from .main import main, run

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILURE", "EXIT_INTERRUPTED", "EXIT_OK", "LineInPlace", "main", "run"]
