"""
Load spectra of the reactions
=============================

An engineer sizing the axle wants the reactions as load spectra: rainflow cycles after
ASTM E1049-85, damage-equivalent loads for Woehler exponents, exceedance curves.
``gaussopt spectra FOLDER`` computes them from any run folder that holds reactions.
"""

# %%
# A run on the rough road, then its spectra
# -----------------------------------------
# The run writes ``reactions.csv``; ``gaussopt spectra`` reads it in blocks and writes
# ``spectra.csv`` (the range spectrum per reaction), ``range_mean.csv``, ``psd.csv`` and
# ``spectra.json`` with the damage-equivalent loads.
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import pyarrow.csv as pcsv

folder = Path(tempfile.mkdtemp()) / "rough"
subprocess.run([sys.executable, "-m", "gaussopt", "simulate", "rough_road", "--no-plots", "--quiet",
                "--out", str(folder)], check=True)
subprocess.run([sys.executable, "-m", "gaussopt", "spectra", str(folder), "--reactions", "R12,N1,N2",
                "--wohler-exponents", "3,5,10", "--from", "0.5"], check=True)
spectra = json.loads((folder / "spectra.json").read_text())["spectra"]
for reaction, dels in spectra["del"].items():
    print(reaction, {m: round(v, 3) for m, v in dels.items()})

# %%
# Cumulative exceedance
# ---------------------
# Cycles whose range is at least S, against S, from ``spectra.csv``.
table = pcsv.read_csv(folder / "spectra.csv").to_pydict()  # a text column: read with pyarrow
table = {k: np.asarray(v) for k, v in table.items()}
fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
for reaction in ("N1", "N2"):
    rows = table["reaction"] == reaction
    cycles = table["cycles"][rows]
    ax.step(table["range_low"][rows], np.cumsum(cycles[::-1])[::-1], where="post", label=reaction)
ax.set(xlabel="range [N]", ylabel="cycles exceeding", yscale="log")
ax.legend()

# %%
# The ``spectra`` section: the run counts as it steps
# ---------------------------------------------------
# With a ``spectra`` section in the problem, ``gaussopt simulate`` counts every step itself
# (before ``--every`` thins the tables) and puts the DELs into ``summary.json``; a road
# run's ``reactions.csv`` holds the suspension force ``F_susp`` (eq. 17). The same section
# gives an ensemble (``--runs N``) each run's DELs in ``runs.csv`` (``del_F_susp_m3``, ...)
# and their distribution in ``ensemble.json``.
import yaml

from gaussopt.problem import resolve_problem

problem = yaml.safe_load(resolve_problem("rough_road").read_text())
problem["spectra"] = {"reactions": ["F_susp", "N1", "R12"], "wohler_exponents": [3, 5, 10], "from": 0.5}
path = folder.parent / "rough_spectra.yaml"
path.write_text(yaml.safe_dump(problem))
run = folder.parent / "rough_spectra"
subprocess.run([sys.executable, "-m", "gaussopt", "simulate", str(path), "--no-plots", "--quiet", "--every", "10",
                "--out", str(run)], check=True)
summary = json.loads((run / "summary.json").read_text())
print("F_susp DELs:", {m: round(v, 3) for m, v in summary["spectra"]["del"]["F_susp"].items()})
ensemble = folder.parent / "rough_ensemble"
subprocess.run([sys.executable, "-m", "gaussopt", "simulate", str(path), "--runs", "4", "--no-plots", "--quiet",
                "--out", str(ensemble)], check=True)
spread = json.loads((ensemble / "ensemble.json").read_text())["spectra"]["del_distribution"]["F_susp"]["3"]
print("F_susp DEL (M = 3) over 4 runs: mean", round(spread["mean"], 3), "p5", round(spread["p5"], 3),
      "p95", round(spread["p95"], 3))
