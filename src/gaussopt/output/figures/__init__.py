"""The figures, one module per kind (with :mod:`gaussopt.output.animation`, the only modules
of gaussopt that import matplotlib):

- :mod:`.common`: size, resolution, the check of the columns, stacked axes, the samples a
  line needs, heading marks, the warm-up of a drawing process and the atomic save;
- :mod:`.run`: a run's path, speeds, currents and voltages (``simulate``);
- :mod:`.road`: the road under the robot and the body's vertical motion;
- :mod:`.slip`: the contact points' slip velocities;
- :mod:`.reactions`: the constraint reactions and Gauss's measure of constraint Z (eq. 18);
- :mod:`.optimization`: a voltage optimisation (``optimize``);
- :mod:`.ensemble`: the bands and peak histograms of an ensemble (``simulate --runs``);
- :mod:`.identify`: an identification from a measured log (``identify``);
- :mod:`.tracking`: closed-loop tracking and its ensembles (``track``);
- :mod:`.jobs`: a command's figures as jobs for :mod:`gaussopt.output.figure_process`.

Each module has a ``*_figure`` function per figure, which returns a
:class:`matplotlib.figure.Figure`, and ``plot_*`` functions that write them (PNG, 704 x 528
pixels at the default size). A new kind of figure gets a module of its own here.
"""
