"""Fuzzed problem files through ``gaussopt validate``, in this process and, for the worst
of them, in a child under an address-space limit.

Every input gives exit code 0 (a valid file) or 2 (one line on stderr, starting with
``gaussopt:``), never a traceback, and stays within bounded time and memory. The inputs
(hypothesis, derandomized, a fixed budget of examples):

- the shipped problems with one value replaced (by a random scalar, a list, a mapping, a
  huge or tiny number, a string with control characters), a key removed or an unknown key
  added, at a random key path;
- random YAML documents (nested lists and mappings of random scalars);
- YAML text from fragments: aliases and alias bombs, merge keys, recursive anchors, deep
  nesting, integers of thousands of digits, tags, huge strings;
- binary junk and text that is not UTF-8.
"""

from __future__ import annotations

import contextlib
import copy
import io
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gaussopt.cli import main
from gaussopt.problem import shipped_problems
from gaussopt.problem.files import parse_yaml

from helpers import subprocess_env

pytestmark = pytest.mark.slow

EXAMPLES = 200
"""Examples per strategy (a fixed budget: the suite's run time stays bounded)."""
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
ADDRESS_SPACE = 2_000_000_000
"""The address-space limit of the child that validates the worst inputs [bytes]."""

_SHIPPED = {p.stem: parse_yaml(p.read_text(encoding="utf-8")) for p in shipped_problems()}
_DIR = Path(tempfile.mkdtemp(prefix="gaussopt-fuzz-"))


def _validate(data: bytes) -> tuple[int, str, str]:
    """``gaussopt validate`` of a file holding ``data``, in this process: (code, stdout,
    stderr)."""
    path = _DIR / "fuzzed.yaml"
    path.write_bytes(data)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["validate", str(path)])
    return code, out.getvalue(), err.getvalue()


def _check(data: bytes) -> None:
    code, out, err = _validate(data)
    assert "Traceback" not in err and "Traceback" not in out, err
    if code == 0:
        assert err == "" and out.splitlines()[0].endswith(": ok"), (out, err)
    else:
        assert code == 2, (code, err)
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("gaussopt: ") and err.endswith("\n"), err
        assert len(lines[0]) < 2000, lines[0][:300]


# ---- strategies ---------------------------------------------------------------------------

_texts = st.one_of(
    st.text(max_size=30),
    st.text(alphabet=st.characters(min_codepoint=0, max_codepoint=0x1F), max_size=5),
    st.sampled_from(["", " ", "../../escaped", "/abs/path", "zero_order", "linear", "mpc", "rti",
                     "kind", "nan", ".inf", "1e-3", "~", "yes", "0x1F", "1:30"]),
)
_numbers = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -0.0, 5e-324, 1e-310, 1e-170, 1e9, 1e9 + 1, 2**63, 2**63 - 1, -1, 1e308]),
)
_scalars = st.one_of(st.none(), st.booleans(), _numbers, _texts)
_values = st.recursive(_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.one_of(_texts, st.integers()), inner, max_size=5)),
    max_leaves=20)


def _paths(node, prefix=()):
    """Every key path of a parsed document (mappings and lists)."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for k, v in enumerate(node):
            yield from _paths(v, prefix + (k,))


@st.composite
def _mutated(draw):
    """A shipped problem with one change at a random key path."""
    name = draw(st.sampled_from(sorted(_SHIPPED)))
    data = copy.deepcopy(_SHIPPED[name])
    paths = [p for p in _paths(data) if p]
    path = draw(st.sampled_from(paths))
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
    if action == "replace":
        parent[path[-1]] = draw(_values)
    elif action == "delete":
        del parent[path[-1]]
    elif isinstance(parent, dict):
        parent[draw(_texts)] = draw(_values)
    else:
        parent.append(draw(_values))
    return yaml.safe_dump(data, allow_unicode=True).encode("utf-8")


def _bomb(levels: int, width: int) -> str:
    """The billion laughs under ``robot`` (see ``test_edges_input``)."""
    items = ["&a0 [lol, lol]"] + [f"&a{k} [{', '.join([f'*a{k - 1}'] * width)}]" for k in range(1, levels + 1)]
    return "robot: [" + ", ".join(items) + "]\n"


_fragments = st.one_of(
    st.builds(_bomb, st.integers(1, 12), st.integers(2, 12)),
    st.builds(lambda n: "robot: " + "[" * n + "]" * n + "\n", st.integers(1, 3000)),
    st.builds(lambda n: "robot: " + "{a: " * n + "1" + "}" * n + "\n", st.integers(1, 2000)),
    st.builds(lambda d, s: f"seed: {s}{'9' * d}\n", st.integers(1, 20000), st.sampled_from(["", "-", "+", "0x", "0o"])),
    st.builds(lambda d: f"robot: {{platform: {{mass: {'1' * d}.5e3}}}}\n", st.integers(1, 5000)),
    st.builds(lambda n: f"name: '{'x' * n}'\n", st.integers(0, 400_000)),
    st.sampled_from([
        "a: &x [1, *x]\n", "a: &x {b: *x}\n", "base: &b {mass: 1}\nrobot: {platform: {<<: *b}}\n",
        "robot: !!python/object/apply:os.system ['true']\n", "robot: !!binary aGVsbG8=\n",
        "robot: !!set {a, b}\n", "robot: !!timestamp 2001-12-14\n", "? [1, 2]\n: 3\n", "--- 1\n--- 2\n",
        "robot: *undefined\n", "\ufeffrobot: 1\n", "robot:\n\t- 1\n", "%YAML 1.1\n---\nrobot: 1\n",
        "robot: {a: 1, a: 2}\n", "name: ok\nname: again\n", "", "~\n", "[]\n", "1\n", "'text'\n",
    ]),
)


# ---- the fuzz tests -------------------------------------------------------------------------

@FUZZ
@given(_mutated())
def test_mutated_shipped_problems(data):
    _check(data)


@FUZZ
@given(_values)
def test_random_yaml_documents(value):
    _check(yaml.safe_dump(value, allow_unicode=True).encode("utf-8"))


@FUZZ
@given(_fragments)
def test_hostile_yaml_text(text):
    _check(text.encode("utf-8", "surrogatepass"))


@FUZZ
@given(st.binary(max_size=2000))
def test_binary_junk(data):
    _check(data)


@settings(max_examples=50, deadline=None, derandomize=True, database=None)
@given(st.binary(min_size=1, max_size=50), st.integers(0, 200))
def test_junk_inside_a_valid_file(junk, where):
    text = (shipped_problems()[0]).read_bytes()
    k = min(where * 8, len(text))
    _check(text[:k] + junk + text[k:])


# ---- the worst inputs under an address-space limit --------------------------------------

WORST = {
    "alias_bomb": _bomb(12, 12),
    "alias_bomb_merge": "a: &a {x: 1, y: 2}\n" + "".join(
        f"b{k}: &b{k} {{<<: [{', '.join(['*a' if k == 0 else f'*b{k - 1}'] * 1)}], z{k}: {k}}}\n"
        for k in range(200)),
    "deep_lists": "robot: " + "[" * 100_000 + "]" * 100_000 + "\n",
    "huge_int": "seed: " + "9" * 400_000 + "\n",
    "huge_hex": "seed: 0x" + "f" * 400_000 + "\n",
    "huge_float": "robot: {platform: {mass: " + "1" * 400_000 + ".0}}\n",
    "huge_string": "name: '" + "x" * 490_000 + "'\n",
    "many_keys": "robot: {" + ", ".join(f"k{k}: {k}" for k in range(30_000)) + "}\n",
    "valid_long_name": "name: '" + "x/" * 200_000 + "'\n" + shipped_problems()[0].read_text(encoding="utf-8")
    .replace("\nname:", "\n#name:"),
    "wide_list": "voltages: [" + ",".join("1" for _ in range(240_000)) + "]\n",
}


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


@pytest.mark.parametrize("case", sorted(WORST))
def test_the_worst_inputs_under_an_address_space_limit(tmp_path, case):
    path = tmp_path / f"{case}.yaml"
    path.write_text(WORST[case], encoding="utf-8")
    assert path.stat().st_size <= 500_000
    res = subprocess.run([sys.executable, "-m", "gaussopt", "validate", str(path)], capture_output=True,
                         text=True, env=subprocess_env(), timeout=120, preexec_fn=_limited)
    assert res.returncode in (0, 2), res.stderr[-2000:]
    assert res.stderr.count("\n") == (res.returncode == 2) and "Traceback" not in res.stderr and "MemoryError" not in res.stderr, \
        res.stderr[-2000:]


# ---- logs: the reader gives a log or one LogError line --------------------------------------

_cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.sampled_from(["", " ", "nan", "inf", "-inf", "1e308", "1e400", "1e150", "-0", "0x10", "1_000", "\x00",
                     "\ufeff1", "1,5", '"1"', "e", "--1"]),
    st.text(max_size=8),
)


@st.composite
def _logs(draw):
    columns = draw(st.lists(st.sampled_from(["t", "U1", "U2", "V", "Omega", "x", "", "t "]), min_size=0,
                            max_size=6))
    rows = draw(st.lists(st.lists(_cells, min_size=0, max_size=7), max_size=12))
    text = "\n".join([",".join(columns)] + [",".join(r) for r in rows])
    return (b"\xef\xbb\xbf" if draw(st.booleans()) else b"") + text.encode("utf-8", "surrogatepass")


@FUZZ
@given(_logs())
def test_fuzzed_logs_give_a_log_or_one_line(data):
    from gaussopt.estimation.log import LogError, read_log

    path = _DIR / "fuzzed.csv"
    path.write_bytes(data)
    try:
        read_log(path, ("V",))
    except LogError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
