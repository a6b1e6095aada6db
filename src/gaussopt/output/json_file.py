"""JSON documents, written atomically (:func:`write_json`): numpy values as JSON numbers
and lists, NaN and infinities as ``null``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write

__all__ = ["write_json"]


def _jsonable(obj: Any, where: str) -> Any:
    """A copy of ``obj`` made of JSON types: numpy scalars and arrays become Python
    numbers and lists, tuples become lists, paths strings, and NaN/inf become None."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.generic):
        if obj.dtype.kind == "c":
            raise TypeError(f"write_json: {where}: complex numbers have no JSON form")
        return _jsonable(obj.item(), where)
    if isinstance(obj, np.ndarray):
        kind = obj.dtype.kind
        if kind == "c":
            raise TypeError(f"write_json: {where}: complex arrays have no JSON form")
        if kind == "f" and not np.all(np.isfinite(obj)):
            boxed = obj.astype(object)
            boxed[~np.isfinite(obj)] = None
            return boxed.tolist()
        if kind in "biuf":
            return obj.tolist()
        return _jsonable(obj.tolist(), where)
    if isinstance(obj, Mapping):
        out: dict[Any, Any] = {}
        for key, value in obj.items():
            if isinstance(key, np.generic):
                key = key.item()
            if not isinstance(key, (str, int, float, bool)) and key is not None:
                raise TypeError(f"write_json: {where}: key {key!r} is not a str or number")
            out[key] = _jsonable(value, f"{where}[{key!r}]")
        return out
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v, f"{where}[{k}]") for k, v in enumerate(obj)]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"write_json: {where}: {type(obj).__name__} is not JSON serialisable")


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Write ``obj`` as a JSON document (indent 2, keys in insertion order), atomically.

    Numpy scalars and arrays are converted to Python numbers and (nested) lists, tuples to
    lists and paths to strings. Non-finite floats (NaN, inf, -inf), which JSON cannot
    represent, are written as ``null``. The file ends with a newline.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; its directory is created if missing.
    obj : Any
        A tree of dicts, lists, tuples, str, bool, None, numbers, numpy scalars/arrays.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TypeError
        On a value with no JSON form (complex numbers, arbitrary objects), naming where in
        ``obj`` it is. Nothing is written then.
    """
    text = json.dumps(
        _jsonable(obj, "obj"), indent=2, sort_keys=False, allow_nan=False, ensure_ascii=False
    )
    return atomic_write(path, lambda fh: fh.write(text + "\n"))
