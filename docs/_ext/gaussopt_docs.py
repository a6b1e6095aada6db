"""Sphinx directives that generate reference pages from the package itself.

- ``.. gaussopt-schema::`` renders the JSON Schema of problem files (what ``gaussopt
  schema`` writes, made by ``gaussopt.problem.sections.json_schema``) as one table per
  top-level section, so the problem-file reference is the validator's own declarations;
- ``.. gaussopt-cli::`` renders the ``gaussopt`` command line from its argparse parser
  (:func:`gaussopt.cli.main.parser`): each command's usage, description and options.

Both are built at every docs build: neither can drift from the code.
"""

from __future__ import annotations

import argparse
import json

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


LOG = logging.getLogger(__name__)


def _esc(text: object) -> str:
    """``text`` with the characters reStructuredText would read as markup escaped."""
    out = str(text).replace("\\", "\\\\")
    for ch in "*`|_[]":
        out = out.replace(ch, "\\" + ch)
    return " ".join(out.split())


def _literal(text: object) -> str:
    return "``" + str(text).replace("`", "'") + "``"


def _number(value) -> str:
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return repr(value)
    return json.dumps(value)


_CAP = 1e9
"""The bound every number of a problem file has (a finite value), left out of the tables."""


def _range(node: dict) -> str:
    low = high = ""
    node = {k: v for k, v in node.items()
            if not (k in ("minimum", "maximum") and abs(v) == _CAP)}  # the finiteness cap
    if "minimum" in node:
        low = f">= {_number(node['minimum'])}"
    if "exclusiveMinimum" in node:
        low = f"> {_number(node['exclusiveMinimum'])}"
    if "maximum" in node:
        high = f"<= {_number(node['maximum'])}"
    if "exclusiveMaximum" in node:
        high = f"< {_number(node['exclusiveMaximum'])}"
    return ", ".join(p for p in (low, high) if p)


def _kind(node: dict) -> str:
    if "enum" in node:
        return "one of " + ", ".join(_literal(v) for v in node["enum"])
    if "const" in node:
        return _literal(node["const"])
    kind = node.get("type")
    if isinstance(kind, list):
        kind = " or ".join(kind)
    if kind == "array":
        items = node.get("items")
        count = ""
        if "minItems" in node and node.get("minItems") == node.get("maxItems"):
            count = f"{node['minItems']} "
        if isinstance(items, dict) and items.get("type") not in (None, "object"):
            return f"list of {count}{items['type']}s".replace("  ", " ")
        return f"list{' of ' + count.strip() if count else ''}"
    return kind or ""


def schema_rows(node: dict, path: str, required: bool, rows: list, variant: str = "") -> None:
    """Append (key, kind, required, default, range, description) rows for ``node``."""
    if path:
        default = _literal(json.dumps(node["default"])) if "default" in node else ""
        rows.append((path + variant, _kind(node), "yes" if required else "", default,
                     _range(node), node.get("description", "")))
    props = node.get("properties", {})
    needed = set(node.get("required", []))
    for key, child in props.items():
        if not isinstance(child, dict):
            continue
        if set(child) <= {"enum", "const"} and any("then" in b for b in node.get("allOf", [])):
            continue  # the discriminating key; each variant lists it with its own value
        schema_rows(child, f"{path}.{key}" if path else key, key in needed, rows, variant)
    items = node.get("items")
    if isinstance(items, dict) and items.get("properties"):
        _items(items, path, rows, variant)
    for branch in node.get("allOf", []):
        then, cond = branch.get("then"), branch.get("if", {})
        if not isinstance(then, dict):
            continue
        tag = ", ".join(f"{k}: {v.get('const')}" for k, v in cond.get("properties", {}).items()
                        if isinstance(v, dict) and "const" in v)
        sub = {k: v for k, v in then.items() if k != "description"}
        before = len(rows)
        schema_rows(sub, path, False, rows, f" ({tag})" if tag else variant)
        if path and len(rows) > before and rows[before][0] == path + (f" ({tag})" if tag else variant):
            del rows[before]  # the variant's own node repeats its parent's row
    for branch in node.get("anyOf", []) + node.get("oneOf", []):
        if isinstance(branch, dict) and branch.get("properties"):
            schema_rows({k: v for k, v in branch.items() if k != "description"}, path, False, rows,
                        variant)


def _items(items: dict, path: str, rows: list, variant: str) -> None:
    needed = set(items.get("required", []))
    for key, child in items["properties"].items():
        schema_rows(child, f"{path}[k].{key}", key in needed, rows, variant)


def _dedupe(rows: list) -> list:
    seen, out = set(), []
    for row in rows:
        if row not in seen:
            seen.add(row)
            out.append(row)
    return out


def _list_table(header: tuple, rows: list, widths: str) -> list[str]:
    lines = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", ""]
    for row in [header] + rows:
        first = True
        for cell in row:
            lines.append(("   * - " if first else "     - ") + cell)
            first = False
    return lines + [""]


def problem_schema() -> dict:
    """The JSON Schema of problem files, as ``gaussopt schema`` writes it."""
    import tempfile
    from pathlib import Path

    from gaussopt.cli import main

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "problem.schema.json"
        code = main(["schema", "--out", str(out)])
        if code != 0:
            raise RuntimeError(f"gaussopt schema exited with {code}")
        return json.loads(out.read_text(encoding="utf-8"))


class SchemaDirective(SphinxDirective):
    """The problem-file keys, one table per top-level section, from the JSON Schema."""

    has_content = False

    def run(self):
        schema = problem_schema()
        needed = set(schema.get("required", []))
        lines: list[str] = []
        for key, node in schema["properties"].items():
            lines += [key, "~" * max(len(key), 4), ""]
            if node.get("description"):
                lines += [_esc(node["description"][0].upper() + node["description"][1:]) + "."
                          + (" Required." if key in needed else ""), ""]
            rows: list = []
            schema_rows(node, key, key in needed, rows)
            rows = [r for r in _dedupe(rows) if r[0] != key] or rows[:1]
            body = [(_literal(k), _esc(kind), req, d, _esc(rng), _esc(desc))
                    for k, kind, req, d, rng, desc in rows]
            lines += _list_table(("key", "type", "required", "default", "range", "meaning"), body,
                                 "26 12 8 10 14 30")
        return _parse(self, lines)


def _parse(directive: SphinxDirective, lines: list[str]):
    box = nodes.section()
    box.document = directive.state.document
    nested_parse_with_titles(directive.state, StringList(lines, source="gaussopt-docs"), box)
    return box.children


def _option_rows(ap: argparse.ArgumentParser) -> list:
    rows = []
    for action in ap._actions:  # argparse has no public list of its arguments
        if isinstance(action, (argparse._SubParsersAction, argparse._HelpAction)):
            continue
        if action.option_strings:
            name = ", ".join(action.option_strings)
            if action.nargs != 0:
                name += " " + str(action.metavar or action.dest.upper())
        else:
            name = str(action.metavar or action.dest)
            if action.nargs in ("?", "*"):
                name = f"[{name}]" + ("..." if action.nargs == "*" else "")
            elif action.nargs == "+":
                name += "..."
        choices = ", ".join(_literal(c) for c in action.choices) if action.choices else ""
        default = ""
        if action.option_strings and action.nargs != 0 and action.default not in (None, argparse.SUPPRESS):
            default = _literal(action.default)
        helptext = (action.help or "") % {"default": action.default, "prog": ap.prog} \
            if action.help and "%(" in action.help else (action.help or "")
        rows.append((_literal(name), _esc(helptext), choices, default))
    return rows


class CliDirective(SphinxDirective):
    """Every command of ``gaussopt``: usage, description and options, from the parser."""

    has_content = False

    def run(self):
        from gaussopt.cli.main import parser

        top = parser()
        lines = ["gaussopt", "~~~~~~~~", "", ".. code-block:: text", ""]
        lines += ["   " + ln for ln in top.format_help().splitlines()] + [""]
        subs = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
        helps = {c.dest: c.help for c in subs._choices_actions}
        for name, sub in subs.choices.items():
            title = f"gaussopt {name}"
            lines += [title, "~" * len(title), ""]
            if helps.get(name):
                lines += [_esc(helps[name][0].upper() + helps[name][1:]) + ".", ""]
            lines += [".. code-block:: text", ""]
            lines += ["   " + ln for ln in sub.format_usage().splitlines()] + [""]
            if sub.description:
                lines += [_esc(sub.description), ""]
            rows = _option_rows(sub)
            if rows:
                lines += _list_table(("argument", "meaning", "choices", "default"), rows, "28 50 12 10")
        return _parse(self, lines)


class ApiDirective(SphinxDirective):
    """The public names of a package (its ``__all__``), each documented by autodoc.

    A public class or function without a docstring is a warning (an error under ``-W``).

    A name that ``import gaussopt`` also exposes is documented once, at the top level
    (``.. gaussopt-api:: gaussopt``); the package's page links to it.
    """

    required_arguments = 1
    has_content = False

    def run(self):
        import importlib
        import inspect

        import gaussopt

        name = self.arguments[0]
        module = importlib.import_module(name)
        top = set(gaussopt.__all__) if name != "gaussopt" else set()
        lines = [f".. automodule:: {name}", "   :no-members:", ""]
        for public in getattr(module, "__all__", []):
            obj = getattr(module, public)
            if (inspect.isclass(obj) or callable(obj)) and not inspect.getdoc(obj):
                LOG.warning("%s.%s is public and has no docstring", name, public,
                            location=(self.env.docname, self.lineno))
            if public in top and getattr(gaussopt, public) is obj:
                role = "class" if inspect.isclass(obj) else "func" if callable(obj) else "data"
                lines += [f".. rubric:: {public}", "",
                          f"Also ``gaussopt.{public}``: see :py:{role}:`gaussopt.{public}`.", ""]
            elif inspect.isclass(obj):
                lines += [f".. autoclass:: {name}.{public}", "   :members:", ""]
            elif callable(obj):
                lines += [f".. autofunction:: {name}.{public}", ""]
            else:
                lines += [f".. autodata:: {name}.{public}", "   :no-value:", ""]
        return _parse(self, lines)


def _escape_bars(line: str) -> str:
    """``line`` with the bars of |x| (a norm, an absolute value) escaped, outside literals.

    reStructuredText reads ``|x|`` as a substitution; the docstrings write norms that way.
    A bar with a space on both sides (a table's border) is left alone.
    """
    parts = line.split("``")
    for i in range(0, len(parts), 2):  # the even parts are outside ``literals``
        text, out = parts[i], []
        for j, ch in enumerate(text):
            before = text[j - 1] if j else " "
            after = text[j + 1] if j + 1 < len(text) else " "
            if ch == "|" and before != "\\" and not (before.isspace() and after.isspace()):
                out.append("\\|")
            else:
                out.append(ch)
        parts[i] = "".join(out)
    return "``".join(parts)


def escape_docstring_bars(app, what, name, obj, options, lines) -> None:
    """autodoc hook: escape the bars of norms in docstrings, keeping literal blocks as they are."""
    literal_indent = None
    for k, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None:
            if stripped and indent <= literal_indent:
                literal_indent = None
            else:
                continue
        if stripped.startswith(">>>") or stripped.startswith("..."):
            continue
        lines[k] = _escape_bars(line)
        if line.rstrip().endswith("::"):
            literal_indent = indent


def setup(app):
    app.connect("autodoc-process-docstring", escape_docstring_bars, priority=400)
    app.add_directive("gaussopt-api", ApiDirective)
    app.add_directive("gaussopt-schema", SchemaDirective)
    app.add_directive("gaussopt-cli", CliDirective)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
