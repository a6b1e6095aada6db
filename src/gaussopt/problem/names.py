"""A problem's name as a folder name: the default output folder of a command is
``runs/<folder_name(problem.name)>``.

The name is data (it is shown in messages and stored in ``summary.json`` as it is); the
folder name made from it is one safe path component: letters, digits and ``- _ . +`` only
(every other run of characters, path separators, ``..``, spaces and control characters
included, becomes one ``_``), no leading dot, not empty, not a name Windows reserves (``CON``, ``nul.txt``: these get a leading ``_``), and
at most :data:`MAX_FOLDER_BYTES` bytes of UTF-8 (a longer name is cut and ends in a short
hash of the whole name, so two long names that share a prefix get two folders).
"""

from __future__ import annotations

import hashlib
import re

MAX_FOLDER_BYTES = 96
"""The longest folder name made from a problem's name [bytes of UTF-8]."""

FALLBACK = "problem"
"""The folder name of a name with nothing usable in it."""

_UNSAFE = re.compile(r"[^\w.+-]+|_+")
_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{k}" for k in range(1, 10)), *(f"LPT{k}" for k in range(1, 10))}


def _safe_chars(name: str) -> str:
    """``name`` with every run of characters other than letters, digits and ``- _ . +``
    replaced by one ``_`` (letters and digits of any script are kept)."""
    out = []
    for ch in name:
        out.append(ch if (ch.isalnum() and ch.isprintable()) or ch in "-_.+" else "/")
    return _UNSAFE.sub("_", "".join(out))


def folder_name(name: str) -> str:
    """The safe folder name of a problem's name (see the module's docstring).

    Parameters
    ----------
    name : str
        The problem's name, any text.

    Returns
    -------
    str
        One path component: no separator, no ``..``, no control character, no leading dot,
        not empty, at most :data:`MAX_FOLDER_BYTES` bytes.
    """
    text = str(name)
    folder = _safe_chars(text).strip("._") or FALLBACK
    if folder.split(".")[0].upper() in _RESERVED:
        folder = f"_{folder}"
    if len(folder.encode("utf-8")) > MAX_FOLDER_BYTES:
        digest = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:10]
        head = folder.encode("utf-8")[: MAX_FOLDER_BYTES - len(digest) - 1].decode("utf-8", "ignore")
        folder = f"{head.rstrip('._')}-{digest}"
    return folder
