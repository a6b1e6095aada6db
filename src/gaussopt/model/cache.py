"""The process's in-memory caches: the model of each kind, and a registry of every cache
that a module keeps, so that one call (:func:`clear_caches`) empties them all.

A module that keeps Functions, compiled libraries or graphs for the life of the process
takes its dictionary from :func:`process_cache` instead of a bare ``{}``: it is then
cleared with the others (tests use this to start from a cold process state).
"""

from __future__ import annotations

from typing import Any

from .graph import Model, ModelKind

_REGISTRY: dict[str, dict] = {}


def process_cache(name: str) -> dict[Any, Any]:
    """A dictionary kept for the life of the process and emptied by :func:`clear_caches`.

    Parameters
    ----------
    name : str
        A unique name for the cache (its module and purpose, e.g. ``"steploop.chunks"``).
        Asking again for a name returns the same dictionary.
    """
    return _REGISTRY.setdefault(name, {})


def clear_caches() -> None:
    """Empty every cache made by :func:`process_cache` (models, compiled libraries loaded
    in this process, graphs). Files in the on-disk compile cache are kept."""
    for cache in _REGISTRY.values():
        cache.clear()


def cache_names() -> list[str]:
    """The names of the registered caches."""
    return sorted(_REGISTRY)


_MODELS: dict[ModelKind, Model] = process_cache("model.models")


def get_model(road_points: int = 2, payload: bool = False, uniform: bool = True) -> Model:
    """The model of a kind, built once per process.

    Parameters
    ----------
    road_points : int
        2 for the flat model, else the pieces of the road windows it reads
        (:data:`gaussopt.model.graph.ROAD_WINDOW` for the simulator's event path).
    payload : bool
        With a moving payload body.
    uniform : bool
        Road windows with equally spaced breakpoints (a sampled road), else searched (a
        table). Ignored for the flat model.
    """
    kind = ModelKind(road_points, payload, uniform)
    if kind not in _MODELS:
        _MODELS[kind] = kind.build()
    return _MODELS[kind]
