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
