"""The package's layout: no import circles (imports inside functions included), no private
name taken from another module, and a problem layer that imports no computing stage.

The imports are read from the source with :mod:`ast`, so a deferred import counts like any
other: hiding a circle inside a function does not make it go away.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "gaussopt"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` names."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(modules: dict[str, Path]) -> dict[str, list[tuple[str, str, int]]]:
    """module -> [(imported module, imported name or "", line)], every import in the file
    (top level or inside a function), resolved to modules of the package."""
    out: dict[str, list[tuple[str, str, int]]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        found = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("gaussopt"):
                        found.append((alias.name, "", node.lineno))
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(name, is_package, node)
                if not target.startswith("gaussopt"):
                    continue
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    if sub in modules:  # `from . import plotting`: a module, not a name
                        found.append((sub, "", node.lineno))
                    else:
                        found.append((target, alias.name, node.lineno))
        out[name] = found
    return out


MODULES = _modules()
IMPORTS = _imports(MODULES)


def _edges() -> dict[str, set[str]]:
    """module -> the package modules it imports. Importing ``a.b.c`` runs ``a`` and ``a.b``
    too, but a package's face only hands names on: its own edges stand for that."""
    edges = {m: set() for m in MODULES}
    for mod, found in IMPORTS.items():
        for target, _, _ in found:
            if target in MODULES and target != mod:
                edges[mod].add(target)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_reader_finds_imports():
    """A check of the check: known imports are found, deferred ones included."""
    edges = _edges()
    assert "gaussopt.model.graph" in edges["gaussopt.simulation.simulator"]
    assert "gaussopt.problem.robot" in edges["gaussopt.problem.specs"]
    # matplotlib is imported only when plotting: a deferred import, still an edge
    assert "gaussopt.output.figures.run" in edges["gaussopt.simulation.result"]
    fake = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(fake) == [["a", "b", "c"]]


def test_no_import_circles():
    cycles = _cycles(_edges())
    assert not cycles, f"import circles: {cycles}"


def test_no_private_names_across_modules():
    taken = [
        f"{mod}: line {line}: {name} from {target}"
        for mod, found in IMPORTS.items()
        for target, name, line in found
        if name.startswith("_") and target != mod
    ]
    assert not taken, "private names imported from other modules:\n" + "\n".join(taken)


STAGES = ("runtime", "model", "simulation", "optimal", "fatigue", "output", "cli")
"""The stages in their order; ``runtime`` (processes, signals, memory, progress) is a layer
below the simulation that imports no computing stage."""

COMPUTING = ("model", "simulation", "optimal", "control", "estimation", "output", "cli")
"""The stages that compute or present; the runtime imports none of them."""


@pytest.mark.parametrize("stage", STAGES)
def test_problem_layer_imports_no_stage(stage):
    bad = [
        f"{mod}: line {line}: {target}"
        for mod, found in IMPORTS.items() if mod.startswith("gaussopt.problem")
        for target, _, line in found if target.startswith(f"gaussopt.{stage}")
    ]
    assert not bad, f"the problem layer imports the {stage} stage:\n" + "\n".join(bad)


def test_output_imports_no_computing_stage():
    """The computing stages call the output stage (results save and plot themselves); the
    output stage reads files and problems, never a simulator or an optimiser."""
    bad = [
        f"{mod}: line {line}: {target}"
        for mod, found in IMPORTS.items() if mod.startswith("gaussopt.output")
        for target, _, line in found
        if target.split(".")[1:2] and target.split(".")[1] in ("model", "simulation", "optimal", "fatigue", "cli")
    ]
    assert not bad, "\n".join(bad)


def _external_imports(path: Path) -> set[str]:
    """The top-level names of the modules outside the package that a file imports."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out - {"gaussopt"}


def test_fatigue_imports_only_the_problem_layer():
    """The load spectra stage computes from rows: of the package it imports only the
    problem layer, and outside it numpy, scipy and rainflow (no matplotlib, no CasADi)."""
    mods = {name: path for name, path in MODULES.items() if name.startswith("gaussopt.fatigue")}
    assert mods, "no gaussopt.fatigue modules found"
    bad = [
        f"{mod}: line {line}: {target}"
        for mod in mods for target, _, line in IMPORTS[mod]
        if not target.startswith(("gaussopt.problem", "gaussopt.fatigue"))
    ]
    allowed = {"numpy", "scipy", "rainflow", "__future__", "math", "collections", "dataclasses", "typing"}
    bad += [f"{mod}: imports {ext}" for mod, path in mods.items() for ext in _external_imports(path) - allowed]
    assert not bad, "\n".join(bad)


def test_runtime_imports_no_computing_stage():
    """The runtime takes functions and tasks from its callers (the ensembles), so that
    ``simulate --runs`` and ``track --runs`` share it: it imports none of their stages."""
    assert any(m.startswith("gaussopt.runtime.") for m in MODULES)
    bad = [
        f"{mod}: line {line}: {target}"
        for mod, found in IMPORTS.items() if mod.startswith("gaussopt.runtime")
        for target, _, line in found
        if target.split(".")[1:2] and target.split(".")[1] in COMPUTING
    ]
    assert not bad, "\n".join(bad)


def test_only_model_optimal_and_estimation_create_casadi_symbols():
    """Symbols in, casadi.Function out: SX/MX symbols are made in the model (the step's
    graph), optimal and estimation stages (the NLPs each of them solves) only."""
    bad = []
    for name, path in MODULES.items():
        if name.split(".")[1:2] and name.split(".")[1] in ("model", "optimal", "estimation"):
            continue
        text = path.read_text(encoding="utf-8")
        for sym in ("SX.sym(", "MX.sym("):
            if sym in text:
                bad.append(f"{name}: {sym}")
    assert not bad, bad
