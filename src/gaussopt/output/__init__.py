"""The output stage: files written whole or not at all, figures, reports and animations.

- :mod:`.atomic`: files written whole or not at all, the output folder, :class:`OutputError`;
- :mod:`.tables`: CSV and Parquet tables, whole or streamed in blocks, and their readers;
- :mod:`.json_file`: JSON documents (numpy values, NaN as null);
- :mod:`.folders`: reading back the folders this tool writes;
- :mod:`.figures`: the figures, one module per kind (with :mod:`.animation`, the only
  modules that import matplotlib); :mod:`.figure_process` draws a command's figures in
  forked processes;
- :mod:`.report`: the HTML and Markdown report of a folder;
- :mod:`.scene`: what an animation shows (pure numpy), drawn by :mod:`.animation`.

It depends on the problem layer only: the computing stages call it, never the reverse.
"""
