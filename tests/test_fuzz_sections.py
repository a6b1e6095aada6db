"""Fuzzed ``control`` (the closed loop of ``gaussopt track``: MPC, LQR, open loop),
``identify`` and ``spectra`` sections, through ``gaussopt validate`` in this process and,
for a smaller budget, through the command that uses them (``track``, ``identify``,
``simulate``) in a child under an address-space limit.

Every fuzzed file gives exit 0 (valid), 2 (one line on stderr) and, from the command,
0, 2, 3 (a failure in the work: one line) or 4 (an answer not to be trusted), never a
traceback, within bounded time and memory. Each field of a section is left out, given a
value near its bounds, or given a random YAML value (hypothesis, derandomized, a fixed
budget of examples).
"""

from __future__ import annotations

import copy
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fuzz_inputs import ADDRESS_SPACE, _DIR, _check, _numbers, _texts, _values

from gaussopt.problem import resolve_problem
from gaussopt.problem.files import parse_yaml
from gaussopt.problem.specs import IDENTIFIABLE, LOG_MEASURABLE, SPECTRA_REACTIONS

from helpers import subprocess_env

pytestmark = pytest.mark.slow

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
RUN = settings(max_examples=8, deadline=None, derandomize=True, database=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
"""The commands' budget: each example is a real track, identify or simulate."""
COMMAND_SECONDS = 600


def _base(name: str) -> dict:
    return parse_yaml(resolve_problem(name).read_text(encoding="utf-8"))


def _field(draw, near):
    """A field's value: left out (None is returned as the marker ``...``), one near its
    bounds, or a random YAML value."""
    how = draw(st.sampled_from(["omit", "near", "near", "random"]))
    if how == "omit":
        return ...
    return draw(near) if how == "near" else draw(_values)


def _section(draw, fields: dict) -> dict:
    out = {}
    for key, near in fields.items():
        value = _field(draw, near)
        if value is not ...:
            out[key] = value
    if draw(st.integers(0, 9)) == 0:
        out[draw(_texts)] = draw(_values)
    return out


_positive = st.one_of(st.sampled_from([1e-9, 1e-3, 0.001, 0.0015, 0.05, 0.05000001, 1.0, 20.0, 1e6, 1e300, 0,
                                       -1.0]), _numbers)
_counts = st.one_of(st.sampled_from([0, 1, 2, 10, 999, 1000, 1001, 10**6, -1, True, 10.5, "10"]),
                    st.integers(-5, 2000))
_noise_keys = ("x", "y", "psi", "V", "Omega", "i1", "i2")

CONTROL = {
    "kind": st.sampled_from(["mpc", "lqr", "open_loop", "MPC", "pid", ""]),
    "period": _positive,
    "horizon": _positive,
    "intervals": _counts,
    "weights": st.one_of(st.fixed_dictionaries({"tracking": _positive, "effort": _positive}),
                         st.dictionaries(st.sampled_from(["tracking", "effort", "x"]), _positive, max_size=3)),
    "delay": _positive,
    "noise": st.dictionaries(st.sampled_from(_noise_keys + ("z",)), _positive, max_size=8),
    "solver": st.sampled_from(["rti", "sqp", "ipopt", "osqp", ""]),
    "max_failures": _counts,
}
IDENTIFY = {
    "log": st.sampled_from(["identify_demo.csv", "missing.csv", "../../../etc/passwd", "/dev/zero", "/", ".", "",
                            "identify_demo.yaml", "identify_demo.csv\x00", "a" * 5000]),
    "parameters": st.lists(st.sampled_from(tuple(IDENTIFIABLE) + ("robot.gravity", "robot", "")), max_size=6),
    "measured": st.lists(st.sampled_from(LOG_MEASURABLE + ("t", "U1", "")), max_size=8),
    "noise": st.dictionaries(st.sampled_from(LOG_MEASURABLE + ("t",)), _positive, max_size=6),
    "bounds": st.dictionaries(st.sampled_from(tuple(IDENTIFIABLE) + ("robot.gravity",)),
                              st.lists(_positive, min_size=0, max_size=3), max_size=3),
    "initial_state": st.sampled_from(["free", "given", "fixed"]),
    "voltage_hold": st.sampled_from(["zero_order", "linear", "cubic"]),
    "scheme": st.sampled_from(["legendre", "radau", "euler"]),
    "degree": _counts,
    "max_step": _positive,
    "friction_smoothing": _positive,
    "max_iterations": _counts,
    "tolerance": _positive,
    "starts": _counts,
    "loss": st.sampled_from(["squared", "soft_l1", "huber"]),
    "loss_scale": _positive,
    "bootstrap": _counts,
}
SPECTRA = {
    "reactions": st.lists(st.sampled_from(SPECTRA_REACTIONS + ("R13", "", "N1 ")), max_size=6),
    "wohler_exponents": st.lists(_positive, max_size=5),
    "reference_cycles": _positive,
    "reference_distance": _positive,
    "bins": _counts,
    "from": _positive,
}


@st.composite
def _control_file(draw) -> dict:
    data = copy.deepcopy(_base("track_rough"))
    data["control"] = _section(draw, CONTROL)
    return data


@st.composite
def _identify_file(draw) -> dict:
    data = copy.deepcopy(_base("identify_demo"))
    data["identify"] = _section(draw, IDENTIFY)
    return data


@st.composite
def _spectra_file(draw) -> dict:
    data = copy.deepcopy(_base(draw(st.sampled_from(["seed_turn", "rough_road"]))))
    data["spectra"] = _section(draw, SPECTRA)
    return data


def _dump(data: dict) -> bytes:
    return yaml.safe_dump(data, allow_unicode=True).encode("utf-8")


@pytest.fixture(scope="module", autouse=True)
def _log_beside_the_files():
    """The identify problem's log, beside the fuzzed files (its path is relative to them)."""
    shutil.copy(resolve_problem("identify_demo").with_name("identify_demo.csv"), _DIR / "identify_demo.csv")


# ---- validate, in this process --------------------------------------------------------------

@FUZZ
@given(_control_file())
def test_fuzzed_control_sections_validate_or_one_line(data):
    _check(_dump(data))


@FUZZ
@given(_identify_file())
def test_fuzzed_identify_sections_validate_or_one_line(data):
    _check(_dump(data))


@FUZZ
@given(_spectra_file())
def test_fuzzed_spectra_sections_validate_or_one_line(data):
    _check(_dump(data))


# ---- the commands, in a child under an address-space limit -----------------------------------

def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def _command(argv: list[str], data: dict, where: Path) -> None:
    path = where / "fuzzed.yaml"
    path.write_bytes(_dump(data))
    out = where / "out"
    shutil.rmtree(out, ignore_errors=True)
    res = subprocess.run([sys.executable, "-m", "gaussopt", argv[0], str(path), *argv[1:], "--out", str(out),
                          "--quiet", "--no-plots"], capture_output=True, text=True, env=subprocess_env(),
                         timeout=COMMAND_SECONDS, preexec_fn=_limited)
    err = [line for line in res.stderr.splitlines()  # the error, without the notes and warnings beside it
           if line.strip() and not any(w in line for w in (": warning:", ": note:"))]
    assert res.returncode in (0, 2, 3, 4), res.stderr[-2000:]
    assert "Traceback" not in res.stderr and "MemoryError" not in res.stderr, res.stderr[-2000:]
    assert len(err) <= 1 and all(line.startswith("gaussopt: ") for line in err), res.stderr[-2000:]
    assert (res.returncode == 0) == (err == []) or res.returncode == 4, res.stderr[-2000:]


def _short_track(data: dict) -> dict:
    """The fuzzed control on a short plan (a 4 s figure eight, 20 intervals), to keep each
    example to seconds."""
    data["target"]["duration"] = 4.0
    data["target"]["ramp_up"] = data["target"]["ramp_down"] = 1.0
    data["optimize"]["intervals"] = 20
    data["disturbances"]["payload"]["time"] = 2.0
    return data


@RUN
@given(_control_file())
def test_fuzzed_control_sections_through_track(tmp_path_factory, data):
    _command(["track"], _short_track(data), tmp_path_factory.mktemp("track"))


@RUN
@given(_identify_file())
def test_fuzzed_identify_sections_through_identify(tmp_path_factory, data):
    where = tmp_path_factory.mktemp("identify")
    shutil.copy(_DIR / "identify_demo.csv", where / "identify_demo.csv")
    section = data["identify"]
    if isinstance(section, dict):  # bounded: a few iterations of one start
        section.update({"max_iterations": 5, "starts": 1, "bootstrap": 0})
    _command(["identify"], data, where)


@RUN
@given(_spectra_file())
def test_fuzzed_spectra_sections_through_simulate(tmp_path_factory, data):
    data["simulation"]["duration"] = min(float(data["simulation"].get("duration", 1.0)), 1.0)
    _command(["simulate"], data, tmp_path_factory.mktemp("simulate"))


# ---- valid settings near their bounds, through the commands -----------------------------------

VALID = settings(max_examples=5, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@st.composite
def _valid_control(draw) -> dict:
    period = draw(st.sampled_from([0.01, 0.05, 0.2]))
    horizon = draw(st.sampled_from([period, 0.5, 2.0]))
    control = {"kind": draw(st.sampled_from(["mpc", "lqr", "open_loop"])), "period": period, "horizon": horizon,
               "intervals": draw(st.sampled_from([1, 2, 10, 30])),
               "delay": draw(st.sampled_from([0.0, period, horizon])),
               "solver": draw(st.sampled_from(["rti", "sqp", "ipopt"])),
               "noise": draw(st.dictionaries(st.sampled_from(_noise_keys), st.sampled_from([0.0, 1e-3, 0.1]))),
               "max_failures": draw(st.sampled_from([1, 5]))}
    if draw(st.booleans()):
        control["weights"] = {"tracking": draw(st.sampled_from([0.0, 1.0, 1e6])),
                              "effort": draw(st.sampled_from([1e-9, 1e-4, 10.0]))}
    data = copy.deepcopy(_base("track_rough"))
    data["control"] = control
    return data


@st.composite
def _valid_identify(draw) -> dict:
    data = copy.deepcopy(_base("identify_demo"))
    scheme = draw(st.sampled_from(["legendre", "radau", "hermite_simpson"]))
    data["identify"].update({
        "scheme": scheme, "voltage_hold": draw(st.sampled_from(["zero_order", "linear"])),
        "initial_state": draw(st.sampled_from(["free", "given"])),
        "loss": draw(st.sampled_from(["squared", "soft_l1"])), "loss_scale": draw(st.sampled_from([0.1, 3.0, 1e3])),
        "friction_smoothing": draw(st.sampled_from([1e-9, 1e-2, 10.0])), "max_iterations": draw(st.integers(1, 8)),
        "starts": draw(st.integers(1, 2)), "bootstrap": draw(st.integers(0, 2)),
        "tolerance": draw(st.sampled_from([1e-12, 1e-8, 1.0])),
    })
    if scheme != "hermite_simpson":
        data["identify"]["degree"] = draw(st.integers(1, 4))
    return data


@st.composite
def _valid_spectra(draw) -> dict:
    data = copy.deepcopy(_base("rough_road"))
    data["spectra"] = {
        "reactions": draw(st.lists(st.sampled_from(SPECTRA_REACTIONS), min_size=1, max_size=4, unique=True)),
        "wohler_exponents": draw(st.lists(st.sampled_from([0.5, 1.0, 3.0, 12.0, 50.0]), min_size=1, max_size=3,
                                          unique=True)),
        "bins": draw(st.sampled_from([1, 2, 64, 1000])), "from": draw(st.sampled_from([0.0, 0.5, 0.999])),
    }
    return data


@VALID
@given(_valid_control())
def test_valid_control_sections_through_track(tmp_path_factory, data):
    _command(["track"], _short_track(data), tmp_path_factory.mktemp("track"))


@VALID
@given(_valid_identify())
def test_valid_identify_sections_through_identify(tmp_path_factory, data):
    where = tmp_path_factory.mktemp("identify")
    shutil.copy(_DIR / "identify_demo.csv", where / "identify_demo.csv")
    _command(["identify"], data, where)


@VALID
@given(_valid_spectra())
def test_valid_spectra_sections_through_simulate(tmp_path_factory, data):
    data["simulation"]["duration"] = 1.0
    _command(["simulate"], data, tmp_path_factory.mktemp("simulate"))
