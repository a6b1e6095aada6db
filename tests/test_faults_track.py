"""Cases the fuzzing of ``track`` configurations found: a horizon so long that the plan's
nominal trajectory (to the end of the last horizon past the plan) cannot be held is one
line and exit 2, found before the closed loop runs, under an address-space limit and
without one, and leaves no output folder."""

from __future__ import annotations

import resource
import subprocess
import sys

import pytest
import yaml

from gaussopt.problem import resolve_problem

from helpers import subprocess_env

pytestmark = pytest.mark.slow  # a plan is solved first
ADDRESS_SPACE = 2_000_000_000


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


@pytest.mark.parametrize("limited", [True, False])
def test_a_horizon_too_long_to_hold_is_one_line_and_exit_2(tmp_path, limited):
    data = yaml.safe_load(resolve_problem("track_rough").read_text())
    data["target"].update(duration=4.0, ramp_up=1.0, ramp_down=1.0)
    data["optimize"]["intervals"] = 20
    data["disturbances"]["payload"]["time"] = 2.0
    data["control"] = {"kind": "mpc", "period": 0.5, "horizon": 1e6, "intervals": 10}
    path = tmp_path / "long_horizon.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "deep" / "out"
    res = subprocess.run([sys.executable, "-m", "gaussopt", "track", str(path), "--out", str(out), "--quiet",
                          "--no-plots"], capture_output=True, text=True, env=subprocess_env(), timeout=600,
                         preexec_fn=_limited if limited else None)
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert res.returncode == 2, res.stderr[-2000:]
    assert len(lines) == 1 and "control.horizon" in lines[0] and "200,001,001 points" in lines[0], res.stderr
    assert not (tmp_path / "deep").exists()
