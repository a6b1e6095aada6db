"""Make a measured log for ``gaussopt identify`` from a simulation with known parameters.

The shipped ``src/gaussopt/problems/identify_demo.csv`` is made by running this script with
its defaults from the repository root::

    python scripts/make_identify_log.py

What it does:

1. loads the problem (default ``identify_demo``) and replaces the values of the parameters
   its ``identify`` section names by the true ones: by default those of the seed's default
   robot (``gaussopt.problem.default_robot()``: mu_n = 5 N s/m, mu_b = 1 N m s,
   c = 0.05 V s/rad, R = 1 ohm, ...), or ``--true KEY=VALUE``;
2. simulates the problem's voltage schedule from its ``initial`` state with that robot,
   RK4 at ``simulation.dt`` (1 ms), stick and breakaway included (``gaussopt.simulate``);
3. samples the run every 1/``--rate`` s (100 Hz), keeping ``t``, the applied ``U1, U2``
   (each holds until the next row: the schedule's knots are at multiples of 10 ms) and the
   columns of ``identify.noise``;
4. adds Gaussian noise of those standard deviations (``--noise COL=STD`` overrides one,
   ``--noise-scale`` multiplies all; 0 for a clean log), drawn from
   ``numpy.random.default_rng(--seed)`` column by column in the order of
   ``identify.noise``: the same seed gives the same file;
5. writes the CSV (``--out``, default the log the problem names) with 10 significant
   digits (far below the noise).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from gaussopt.estimation.identifier import default_log_path  # noqa: E402
from gaussopt.problem import default_robot, load_problem  # noqa: E402
from gaussopt.problem.robot import robot_value, robot_with  # noqa: E402
from gaussopt.simulation import simulate  # noqa: E402

DIGITS = 10
"""Significant digits of the written samples."""


def make_log(problem, true_values: dict[str, float], rate: float, noise: dict[str, float], seed: int,
             columns: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """The log's columns: ``t, U1, U2`` and the noisy measured columns (see the module
    docstring). ``noise`` maps each written column to its std (0: clean)."""
    robot = robot_with(problem.robot, true_values)
    truth = replace(problem, robot=robot)
    res = simulate(truth)
    if not res.success:
        raise SystemExit(f"make_identify_log: the simulation failed: {res.message}")
    c = res.columns()
    dt = truth.simulation.dt
    every = int(round(1.0 / (rate * dt)))
    if abs(every * dt * rate - 1.0) > 1e-9:
        raise SystemExit(f"make_identify_log: --rate {rate} is not a whole number of steps of dt = {dt}")
    idx = np.arange(0, len(c["t"]), every)
    rng = np.random.default_rng(seed)
    out = {"t": c["t"][idx], "U1": c["U1"][idx], "U2": c["U2"][idx]}
    for name in columns or tuple(noise):
        sd = float(noise.get(name, 0.0))
        out[name] = c[name][idx] + sd * rng.standard_normal(idx.size)
    return out


def write_log(path: Path, cols: dict[str, np.ndarray]) -> None:
    names = list(cols)
    lines = [",".join(names)]
    for k in range(len(cols["t"])):
        lines.append(",".join(f"{float(cols[n][k]):.{DIGITS}g}" for n in names))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(path)


def _pairs(items: list[str], what: str) -> dict[str, float]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"make_identify_log: {what}: expected KEY=VALUE, got {item!r}")
        out[key.strip()] = float(value)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="identify_demo", help="problem file or shipped name (default identify_demo)")
    ap.add_argument("--out", default=None, help="output CSV (default: the log the problem's identify.log names)")
    ap.add_argument("--seed", type=int, default=16, help="seed of the noise (default 16)")
    ap.add_argument("--rate", type=float, default=100.0, help="sampling rate [Hz] (default 100)")
    ap.add_argument("--true", action="append", default=[], metavar="KEY=VALUE",
                    help="true value of a robot key (default: the seed's default robot)")
    ap.add_argument("--noise", action="append", default=[], metavar="COL=STD", help="noise std of a column")
    ap.add_argument("--noise-scale", type=float, default=1.0, help="multiply every noise std (0: a clean log)")
    ap.add_argument("--columns", default=None, help="comma-separated measured columns to write (default: identify.noise's)")
    args = ap.parse_args(argv)
    problem = load_problem(args.problem)
    if problem.identify is None:
        raise SystemExit(f"make_identify_log: {problem.source}: no identify section")
    truth = {k: robot_value(default_robot(), k) for k in problem.identify.parameters}
    truth.update(_pairs(args.true, "--true"))
    noise = {k: args.noise_scale * v for k, v in problem.identify.noise.items()}
    noise.update({k: args.noise_scale * v for k, v in _pairs(args.noise, "--noise").items()})
    columns = tuple(c.strip() for c in args.columns.split(",")) if args.columns else None
    cols = make_log(problem, truth, args.rate, noise, args.seed, columns)
    out = Path(args.out) if args.out else default_log_path(problem)
    write_log(out, cols)
    print(f"{out}: {len(cols['t'])} rows, columns {', '.join(cols)}; true values "
          + ", ".join(f"{k} = {v:g}" for k, v in truth.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
