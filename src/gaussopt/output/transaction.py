"""Result folders put in place whole: the transaction every command writes its outputs in.

A command writes into a hidden folder beside its target (``.NAME.partial-<stamp>``, on the
same file system) and, when it ends, :meth:`ResultFolder.settle` puts that folder in place
with :func:`os.rename`:

- the target does not exist, or is empty: the new folder becomes the target, complete or
  not (an incomplete one says so in its ``summary.json``);
- the target holds something and the new result is complete: the target is moved aside
  whole, to ``NAME.previous-<stamp>`` (the files in it, a user's own included, are kept
  as they were), and the new folder takes its name;
- the target holds something and the new result is incomplete (interrupted, failed): the
  target is left as it was and the new folder becomes ``NAME.incomplete-<stamp>``.

So no file of an earlier result is mixed in with a new one, nothing gaussopt did not write
is deleted or overwritten, and an earlier result is never lost: the one line of
:attr:`ResultFolder.note` names where it went. A folder a killed process (SIGKILL) leaves
behind keeps its hidden ``.partial-`` name.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

from ..runtime.signals import mark_result_in_place
from .atomic import OutputError, process_umask

__all__ = ["FileSet", "ResultFolder", "aside_name", "move_aside"]


def aside_name(target: Path, label: str) -> Path:
    """A free sibling name of ``target``: ``NAME.<label>-<UTC stamp>`` (``-2``, ``-3``, ...
    added when that is taken).

    Parameters
    ----------
    target : pathlib.Path
        The folder or file.
    label : str
        ``previous``, ``incomplete``, ``partial``, ...

    Returns
    -------
    pathlib.Path
        A path in the same folder that does not exist yet.
    """
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    hidden = "." if label == "partial" else ""
    base = target.parent / f"{hidden}{target.name}.{label}-{stamp}"
    candidate, n = base, 1
    while candidate.exists() or candidate.is_symlink():
        n += 1
        candidate = base.with_name(f"{base.name}-{n}")
    return candidate


def move_aside(target: Path) -> Path:
    """Rename ``target`` (a file or folder) to ``NAME.previous-<stamp>`` beside it.

    Returns
    -------
    pathlib.Path
        Where it now is.

    Raises
    ------
    OutputError
        If the rename fails (one line naming both paths and the system's reason).
    """
    aside = aside_name(target, "previous")
    try:
        os.rename(target, aside)
    except OSError as err:
        raise OutputError(f"{target}: cannot move the earlier result aside to {aside.name} "
                          f"({err.strerror or err})") from None
    return aside


class ResultFolder:
    """The outputs of one command, built beside ``target`` and put in place whole.

    Use it as a context manager: ``path`` is the folder to write into; set ``complete``
    when the result is complete and call :meth:`settle` (the ``with`` block's end settles
    an unsettled one, as incomplete if it ends by an exception).

    Parameters
    ----------
    target : str or os.PathLike
        The output folder the user asked for (``--out``). It must not be the current
        folder or one of its parents.
    """

    def __init__(self, target: str | os.PathLike[str]) -> None:
        self.target = Path(target)
        here = Path.cwd().resolve()
        resolved = self.target.resolve()
        if resolved == here or resolved in here.parents:
            raise OutputError(f"{self.target}: the outputs need a folder of their own, not the current "
                              f"folder or one that holds it (give --out a new folder's name)")
        self.path: Path = self.target
        self.complete = False
        self.final: Path = self.target
        """Where the result is once settled."""
        self.note: str | None = None
        """One line saying where an earlier result was moved, or where this one went, when
        it is not simply ``target``."""
        self.interrupted_late = False
        """Whether a signal came while a complete result was written, so that it was marked
        interrupted (exit 130) before it was put in place."""
        self._open = False

    def __enter__(self) -> ResultFolder:
        self.path = aside_name(self.target, "partial")
        try:
            self.path.mkdir(parents=True)
            os.chmod(self.path, 0o777 & ~process_umask())
        except OSError as err:
            raise OutputError(f"{self.target}: cannot write the outputs there ({err.strerror or err})") from None
        self._open = True
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._open:
            if exc_type is not None:
                self.complete = False
            with contextlib.suppress(OutputError):
                self.settle()

    def rename_in(self, text: str) -> str:
        """``text`` (a message naming files being written) with the folder being written
        replaced by where the result is once settled."""
        return text.replace(str(self.path), str(self.final))

    def fail(self, name: str, info: dict) -> None:
        """Mark the result as not complete after a write failed: write ``info`` (with
        ``"complete": false``) as ``name`` (``summary.json``, ``ensemble.json``) into
        :attr:`path`; when even that cannot be written, remove :attr:`path` and what this
        command wrote into it, so that no table is left without the file that describes it.
        """
        import shutil

        from .json_file import write_json

        self.complete = False
        try:
            write_json(self.path / name, {**info, "complete": False})
        except OSError:
            shutil.rmtree(self.path, ignore_errors=True)
            self.path.mkdir(exist_ok=True)  # empty: settling it leaves nothing

    def discard(self) -> None:
        """Remove what was written into :attr:`path` (SIGINT and SIGTERM held back
        meanwhile): settling then leaves the target as it was, for a command whose result
        is whole or nothing."""
        import shutil

        from ..runtime.signals import signals_deferred

        with signals_deferred():
            shutil.rmtree(self.path, ignore_errors=True)
            self.path.mkdir(exist_ok=True)  # empty: settling it leaves nothing
        self.complete = False

    def mark_interrupted(self, name: str) -> None:
        """Say in the JSON document ``name`` of :attr:`path` that the result is not
        complete: a signal came while it was written, before it was put in place."""
        import json

        from .json_file import write_json

        doc = self.path / name
        try:
            info = json.loads(doc.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            info = {}
        if not isinstance(info, dict):  # pragma: no cover - a document this command wrote
            info = {}
        info.update({"complete": False, "status": "interrupted",
                     "message": "interrupted while the outputs were written, before they were put in place"})
        with contextlib.suppress(OSError):
            write_json(doc, info)
        self.complete = False

    def settle(self, complete: bool | None = None, stopped=None, doc: str = "summary.json") -> Path:
        """Put the result in place (see the module's rules) and return where it is.

        The rule for signals: one that lands before the result is in place makes it
        incomplete (``doc`` then says ``"complete": false``, ``"status": "interrupted"``;
        exit 130); once a complete result is in place, SIGINT and SIGTERM are ignored
        (:func:`gaussopt.runtime.signals.mark_result_in_place`).

        Parameters
        ----------
        complete : bool, optional
            Sets :attr:`complete` first.
        stopped : callable, optional
            The command's stop poll (:class:`gaussopt.runtime.signals.StopOnSignal`); when
            it says a signal came, a complete result is marked interrupted first.
        doc : str, optional
            The JSON document that says whether the result is complete.

        Raises
        ------
        OutputError
            If a rename fails; the new result is then left in :attr:`path`.
        """
        if complete is not None:
            self.complete = complete
        if not self._open:
            return self.final
        if self.complete and stopped is not None and stopped():
            self.mark_interrupted(doc)
            self.interrupted_late = True
        self._open = False
        if not any(self.path.iterdir()):  # nothing written: nothing to put in place
            self.path.rmdir()
            self.final = self.target
            return self.final
        held = self.target.is_dir() and any(self.target.iterdir())
        try:
            if not held:
                if self.target.is_dir():
                    self.target.rmdir()
                os.rename(self.path, self.target)
                self.final = self.target
            elif self.complete:
                aside = move_aside(self.target)
                os.rename(self.path, self.target)
                self.final = self.target
                self.note = (f"the earlier contents of {self.target} were moved to {aside} "
                             f"(remove that folder when you no longer need it)")
            else:
                self.final = aside_name(self.target, "incomplete")
                os.rename(self.path, self.final)
                self.note = (f"{self.target} holds an earlier result, left as it was; this run's "
                             f"outputs are in {self.final}")
        except OSError as err:
            self.final = self.path
            if isinstance(err, OutputError):
                raise
            raise OutputError(f"{self.target}: cannot put the outputs in place ({err.strerror or err}); "
                              f"they are in {self.path}") from None
        self._name_final_place()
        if self.complete:
            mark_result_in_place()
        return self.final

    def _name_final_place(self) -> None:
        """In the result's JSON documents, the folder it was written in becomes the one it
        is in (a message naming a file that could not be written)."""
        import json

        from .atomic import atomic_write

        written, final = json.dumps(str(self.path))[1:-1], json.dumps(str(self.final))[1:-1]
        for name in ("summary.json", "ensemble.json"):
            doc = self.final / name
            try:
                text = doc.read_text(encoding="utf-8")
                if written in text:
                    atomic_write(doc, lambda fh, t=text.replace(written, final): fh.write(t))
            except OSError:  # a full disk: the message keeps the first folder's name
                pass


class FileSet:
    """A set of files (``names``) written into an existing folder that holds other files,
    put in place together or not at all: the set's files of one command, such as the load
    spectra written into the run folder they are computed from.

    The files are written into a hidden folder inside ``folder``
    (``.LABEL.partial-<stamp>``, :attr:`path`); :meth:`commit` moves the earlier set
    (every file of ``names`` that ``folder`` holds) into ``LABEL.previous-<stamp>/``
    inside ``folder``, then moves the new files in, ``last`` last (the document that says
    the set is there), with SIGINT and SIGTERM held back meanwhile, so that a re-run
    replaces the earlier set whole and no file of it is left mixed in with the new one.
    Leaving the ``with`` block without :meth:`commit` (an exception, a signal) removes
    :attr:`path` and what was written into it: ``folder`` is left as it was. Files of
    ``folder`` outside ``names`` are never touched.

    Parameters
    ----------
    folder : str or os.PathLike
        The folder the set goes into (it exists).
    label : str
        The set's name in the hidden and the kept folders' names (``spectra``).
    names : sequence of str
        Every file name the set can have.
    last : str
        The file of ``names`` moved in last.
    """

    def __init__(self, folder: str | os.PathLike[str], label: str, names, last: str) -> None:
        self.folder = Path(folder)
        self.label = label
        self.names = tuple(names)
        self.last = last
        self.path: Path = self.folder
        self.note: str | None = None
        """One line naming the folder the earlier set was moved to, when there was one."""
        self._open = False

    def __enter__(self) -> FileSet:
        self.path = aside_name(self.folder / self.label, "partial")
        try:
            self.path.mkdir()
            os.chmod(self.path, 0o777 & ~process_umask())
        except OSError as err:
            raise OutputError(f"{self.folder}: cannot write the outputs there ({err.strerror or err})") from None
        self._open = True
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._open:
            self.discard()

    def rename_in(self, text: str) -> str:
        """``text`` with the hidden folder being written replaced by ``folder``."""
        return text.replace(str(self.path), str(self.folder))

    def discard(self) -> None:
        """Remove :attr:`path` and what was written into it."""
        import shutil

        from ..runtime.signals import signals_deferred

        with signals_deferred():
            shutil.rmtree(self.path, ignore_errors=True)
        self._open = False

    def commit(self) -> list[Path]:
        """Put the new set in place (see the class), then record that the command's
        complete result is in place (:func:`gaussopt.runtime.signals.mark_result_in_place`).

        Returns
        -------
        list of pathlib.Path
            The set's files, where they now are.

        Raises
        ------
        OutputError
            If a rename fails; ``folder`` is then put back as it was, as far as the
            renames allow, and the new files are removed.
        """
        from ..runtime import signals

        new = sorted((p.name for p in self.path.iterdir() if p.name in self.names), key=lambda n: n == self.last)
        old = [n for n in self.names if (self.folder / n).exists() or (self.folder / n).is_symlink()]
        aside = aside_name(self.folder / self.label, "previous") if old else None
        moved: list[tuple[Path, Path]] = []  # (from, to), in order, to undo
        with signals.signals_deferred():
            try:
                if aside is not None:
                    aside.mkdir()
                    os.chmod(aside, 0o777 & ~process_umask())
                    for name in old:
                        os.rename(self.folder / name, aside / name)
                        moved.append((self.folder / name, aside / name))
                for name in new:
                    os.rename(self.path / name, self.folder / name)
                    moved.append((self.path / name, self.folder / name))
            except OSError as err:
                for src, dst in reversed(moved):
                    with contextlib.suppress(OSError):
                        os.rename(dst, src)
                if aside is not None:
                    with contextlib.suppress(OSError):
                        aside.rmdir()
                self.discard()
                raise OutputError(f"{self.folder}: cannot put the {self.label} files in place "
                                  f"({err.strerror or err}); the folder is as it was") from None
            with contextlib.suppress(OSError):  # the atomic writes' leftovers: none on success
                import shutil

                shutil.rmtree(self.path)
            self._open = False
            signals.mark_result_in_place()
        if aside is not None:
            self.note = (f"the earlier {self.label} files of {self.folder} were moved to {aside} "
                         f"(remove that folder when you no longer need it)")
        return [self.folder / n for n in new]
