"""The simulator's compiled fast path: the step loop over CHUNK steps (``mapaccum`` of
:func:`gaussopt.model.loop.loop_step`), compiled once per model structure and parameter
tests, and called through CasADi's buffer interface with no conversion per call. Besides
the states after each step it returns the row vector of the reactions at each step's start
(:func:`gaussopt.model.loop.row_layout`).

On a road the loop's body reads a road window of :data:`gaussopt.model.loop.LOOP_WINDOW`
pieces shared by all the steps of a chunk (:func:`gaussopt.model.loop.accumulate`): the
loop is the same, and costs the same to build, whatever the road's length or resolution."""

from __future__ import annotations

import bisect
from typing import Callable

import casadi as ca
import numpy as np

from ..model.cache import process_cache
from ..model.compiled import compiled_by_source
from ..model.graph import NPOWER, Model, ModelKind
from ..model.loop import ACC_SIZE, LOOP_WINDOW, accumulate, hoisted_loop, loop_step, parameter_tests, row_batch_body
from ..problem.specs import VoltageSchedule

ROW_BATCH = 512
"""Rows per call of the lean loop's row vectors (:class:`RowBatch`)."""

CHUNK = 1000
"""Steps per call of the compiled step loop (``mapaccum``) on the fast path (1 s at the
usual dt = 1 ms: a run of whole seconds is whole chunks, with no steps computed past its
end)."""

SHORT = 100
"""Steps per call of the short step loop, the same body over fewer steps: for a stretch of
at most SHORT steps (a control period of a closed loop, the end of a run), which would
otherwise pay for CHUNK."""

_CHUNKS: dict = process_cache("steploop.chunks")
_TESTS: dict = process_cache("steploop.tests")
_TILED: dict = process_cache("steploop.tiled")


def tiled(*rows):
    """Each row repeated CHUNK times (the last call's result is kept: the rows of a
    chunk's constant columns are then filled by a copy)."""
    key = b"".join(np.ascontiguousarray(r, dtype=float).tobytes() for r in rows)
    cached = _TILED.get("last")  # (key, tiles), replaced whole
    if cached is None or cached[0] != key or len(cached[1][0]) != CHUNK:
        cached = (key, tuple(np.tile(r, (CHUNK, 1)) for r in rows))
        _TILED["last"] = cached
    return cached[1]


class StepLoop:
    """The compiled step loop (:func:`gaussopt.model.loop.loop_step` mapped over CHUNK steps by
    ``mapaccum``), called through CasADi's buffer interface: its inputs are preallocated
    NumPy arrays (a matrix input (r x CHUNK) is a C-ordered (CHUNK, r) array, the same
    memory) and its outputs are written into arrays the caller gives, with no conversion
    per call. The inputs that stay the same over a run of steps are refilled only when
    they change.

    With ``road`` (a road model's loop), the last two inputs are the road window (``grid``
    (LOOP_WINDOW + 1,), ``pieces`` (PIECE LOOP_WINDOW,)), shared by all the steps: see
    :meth:`run`. Without, the flat road's two-point table is part of ``c``. With
    ``constants`` (a flat loop of :func:`gaussopt.model.loop.hoisted_loop`), the loop's
    constant vector is ``c`` followed by ``constants(c)``, filled once per c."""

    def __init__(self, fn, payload: bool, road: bool = False, rows: ca.Function | None = None,
                 short: ca.Function | None = None, constants: ca.Function | None = None):
        self.fn = fn
        self.constants = constants
        """c -> k (or None): the loop's constant vector is (c, k), k computed once per c
        (:func:`gaussopt.model.loop.hoisted_loop`), through its buffers."""
        if constants is not None:
            self._k_in, self._k_out = np.zeros(constants.size1_in(0)), np.zeros(constants.size1_out(0))
            self._k_buf, self._k_eval = constants.buffer()
            self._k_buf.set_arg(0, memoryview(self._k_in))
            self._k_buf.set_res(0, memoryview(self._k_out))
        self.buf, self.eval = fn.buffer()
        self.short = short
        """The same loop over SHORT steps (or None): :meth:`run` with ``n <= SHORT`` calls it."""
        self._short = short.buffer() if short is not None else None
        self.payload = payload
        self.road = road
        self.lean = rows is not None
        """A lean loop (:func:`gaussopt.model.loop.loop_step` with ``rows=False``): its fourth
        output is the peak accumulator after each step, and the rows it keeps get their row
        vectors from :attr:`rows`."""
        self.rows = RowBatch(rows, payload) if rows is not None else None
        self.x, self.xr, self.E = np.zeros(12), np.zeros(3), np.zeros(NPOWER)
        self.acc = np.zeros(ACC_SIZE)
        self.U = np.zeros((CHUNK + 1, 2))
        """Voltages at the start of each step and, last, at the end of the chunk."""
        self.dU = np.zeros((CHUNK, 2))
        self.rp3 = np.zeros((CHUNK, 18)) if payload else None
        nc = fn.n_in() - (3 if road else 1)
        self.c = np.zeros((CHUNK, fn.size1_in(nc)))
        self._c = None
        self._linear = False
        args = [self.x, self.xr, self.E] + ([self.acc] if self.lean else []) + [self.U[:CHUNK], self.dU]
        args += ([self.rp3] if payload else []) + [self.c]
        if road:
            self.grid, self.pieces = np.zeros(fn.size1_in(nc + 1)), np.zeros(fn.size1_in(nc + 2))
            self._window = None
            args += [self.grid, self.pieces]
        for i, a in enumerate(args):
            self.buf.set_arg(i, memoryview(a))
            if self._short is not None:  # the mapped inputs' first SHORT columns
                mapped = a.ndim == 2 and a.shape[0] >= CHUNK
                self._short[0].set_arg(i, memoryview(a[:SHORT] if mapped else a))
        self._ar = np.arange(CHUNK + 1, dtype=float)
        self._tj = np.empty(CHUNK + 1)
        self._u = None
        self.nrow = fn.size1_out(3)
        self._own = (np.zeros((CHUNK, 12)), np.zeros((CHUNK, 3)), np.zeros((CHUNK, NPOWER)),
                     np.zeros((CHUNK, self.nrow)))
        self.accs = self._own[3]
        """The lean loop's accumulator after each step of the last call (CHUNK, ACC_SIZE)."""
        self.release()

    def release(self) -> None:
        """Point the outputs back at buffers of its own (the buffer interface holds bare
        pointers: the arrays of a finished run may be freed)."""
        for i, a in enumerate(self._own):
            self.buf.set_res(i, memoryview(a))
            if self._short is not None:
                self._short[0].set_res(i, memoryview(a[:SHORT]))

    def voltages(self, schedule: VoltageSchedule, k: int, dt: float, nudge: float, tol: float,
                 n: int = CHUNK) -> np.ndarray:
        """Fill the voltages (and their slopes) of steps k ... k + n - 1 (U also at the
        end of the last); return the times (k + j) dt, j = 0 ... CHUNK (a buffer of its own,
        valid until the next call; the first n + 1 are those of the steps)."""
        tj = np.multiply(np.add(self._ar, k, out=self._tj), dt, out=self._tj)  # (k + j) dt
        times = schedule.times
        linear = schedule.hold == "linear" and len(times) > 1
        seg0 = bisect.bisect_right(times, tj[0] + nudge)
        if not linear and seg0 == bisect.bisect_right(times, tj[n] + nudge):  # one segment
            u = (schedule.U1[max(seg0 - 1, 0)], schedule.U2[max(seg0 - 1, 0)])
            if n < CHUNK:
                self.U[:n + 1] = u
                self._u = None
            elif u != self._u:
                self.U[:] = u
                self._u = u
        else:
            self.U[:n + 1] = schedule.at_many(tj[:n + 1] + nudge)
            self._u = None
        if linear:
            self.dU[:n] = schedule.slope_many(tj[:n] + tol)
            self._linear = True
        elif self._linear:
            self.dU[:] = 0.0
            self._linear = False
        return tj

    def steps(self, m: int) -> int:
        """The steps that a call computes to take m (<= CHUNK): SHORT or CHUNK."""
        return SHORT if self._short is not None and m <= SHORT else CHUNK

    def run(self, x, xr, E, p, grid, heights, s, h, X, XR, EE, Q) -> None:
        """n = len(X) steps (CHUNK, or SHORT: :meth:`steps`) from (x, xr) with the energies E
        so far, the rolling wheels' spin signs s, step h: the states, road states and
        energies after each step go to X (n, 12), XR (n, 3) and EE (n, NPOWER), the row
        vector at each step's start to Q (n, :func:`gaussopt.model.loop.row_size`) (the
        voltages of :meth:`voltages` with the same n); a lean loop's Q is None, its peak
        accumulator after each step goes to :attr:`accs` (from the one in :attr:`acc`).

        ``grid``, ``heights``: the flat road's two-point table, or for a road loop the road
        window's ``grid`` and ``pieces`` (a :class:`gaussopt.simulation.disturbances.RoadWindow`'s
        read-only arrays: they are copied in when they are other arrays than the last call's).
        The steps are valid while every RK4 stage stays in the window's valid range; the
        caller checks that on the states returned."""
        if self.road:
            if self._window is None or self._window[0] is not grid or self._window[1] is not heights:
                self.grid[:], self.pieces[:] = grid, heights
                self._window = (grid, heights)
            key = b"".join((p.tobytes(), s.tobytes(), np.float64(h).tobytes()))
            if key != self._c:
                self.c[:] = np.concatenate([p, s, [h]])
                self._c = key
        else:
            key = b"".join((p.tobytes(), grid.tobytes(), heights.tobytes(), s.tobytes(), np.float64(h).tobytes()))
            if key != self._c:
                c = np.concatenate([p, grid, heights, s, [h]])
                if self.constants is not None:
                    self._k_in[:] = c
                    self._k_eval()
                    c = np.concatenate([c, self._k_out])
                self.c[:] = c
                self._c = key
        self.x[:], self.xr[:], self.E[:] = x, xr, E
        buf, call = self._short if len(X) < CHUNK else (self.buf, self.eval)
        buf.set_res(0, memoryview(X))
        buf.set_res(1, memoryview(XR))
        buf.set_res(2, memoryview(EE))
        if Q is not None:
            buf.set_res(3, memoryview(Q))
        call()
        self.release()


class RowBatch:
    """The lean loop's row vectors at chosen rows (:func:`gaussopt.model.loop.row_batch_body`
    mapped over :data:`ROW_BATCH` rows, the loop's own expressions), called through its
    buffers: :meth:`fill` writes them into a run's row array."""

    def __init__(self, fn: ca.Function, payload: bool):
        self.fn, self.payload = fn, payload
        self.buf, self.eval = fn.buffer()
        nc = fn.size1_in(fn.n_in() - 1)
        self.ins = [np.zeros((ROW_BATCH, 12)), np.zeros((ROW_BATCH, 3)), np.zeros((ROW_BATCH, 2))]
        if payload:
            self.ins.append(np.zeros((ROW_BATCH, 6)))
        self.ins.append(np.zeros((ROW_BATCH, nc)))
        self.out = np.zeros((ROW_BATCH, fn.size1_out(0)))
        for i, a in enumerate(self.ins):
            self.buf.set_arg(i, memoryview(a))
        self.buf.set_res(0, memoryview(self.out))

    def fill(self, Q, idx, X, XR, U, RP, P, S, road: np.ndarray, h: float) -> None:
        """Q[idx] = the row vectors at the rows idx of the states X, road states XR,
        voltages U (payload states RP), parameters P and friction signs S (the rolling
        wheels' in its first two columns), with the flat road's table ``road`` (grid and
        heights) and the step h: the loop's constant vector c of each row."""
        x, xr, u, cc = self.ins[0], self.ins[1], self.ins[2], self.ins[-1]
        npar = P.shape[1]
        cc[:, npar:npar + len(road)] = road
        cc[:, -1] = h
        for a in range(0, len(idx), ROW_BATCH):
            rows = idx[a:a + ROW_BATCH]
            k = len(rows)
            x[:k], xr[:k], u[:k] = X[rows], XR[rows], U[rows]
            if self.payload:
                self.ins[3][:k] = RP[rows]
            cc[:k, :npar] = P[rows]
            cc[:k, npar + len(road):npar + len(road) + 2] = S[rows, :2]
            self.eval()
            Q[rows] = self.out[:k]


def parameter_tests_of(kind: ModelKind, model: Callable[[], Model]) -> ca.Function:
    """p -> the truth values of the parameter tests of a model's loop body
    (:func:`gaussopt.model.loop.parameter_tests`), compiled and cached on disk by the
    model's kind: a warm cache loads it without building ``model()``."""
    if kind not in _TESTS:
        lib = compiled_by_source(f"gaussopt_tests{kind.tag}", f"kind {kind}", ["parameter_tests"],
                                 lambda: [parameter_tests(model())])
        _TESTS[kind] = lib["parameter_tests"]
    return _TESTS[kind]


def compiled_chunk(kind: ModelKind | Model, p: np.ndarray, model: Callable[[], Model] | None = None,
                   lean: bool = False) -> StepLoop:
    """The fast-path step loop of a model of ``kind`` for parameters p
    (:func:`gaussopt.model.loop.loop_step`, specialised to p's tests such as which masses
    are positive, mapped over CHUNK steps with ``mapaccum``, or
    :func:`gaussopt.model.loop.accumulate` on a road), compiled (cached per kind, CHUNK
    and tests in this process, and on disk across processes). ``model()`` gives the model
    (built on first use): it is called only when the cache on disk does not have the loop.
    ``kind`` may be a built model instead (then ``model`` is not needed). ``lean`` (a flat
    model): the lean loop (peaks accumulated, row vectors only at the rows asked for,
    :class:`RowBatch`)."""
    if isinstance(kind, Model):
        built = kind
        kind, model = built.kind, (lambda: built)
    elif model is None:
        raise TypeError("compiled_chunk: a model kind needs model, the callable that builds the model")
    lean = lean and not kind.has_road
    pkey = (kind, CHUNK, p.tobytes(), lean)
    if pkey in _CHUNKS:
        return _CHUNKS[pkey]
    tests = tuple(int(v) for v in np.array(parameter_tests_of(kind, model)(p)).ravel())
    key = (kind, CHUNK, tests, lean)
    if key not in _CHUNKS:
        if lean:
            fns = _lean_chunk(kind, p, tests, model)
            _CHUNKS[key] = StepLoop(fns["step_chunk"], kind.payload, False, rows=fns["row_batch"],
                                    constants=fns["step_constants"])
        else:
            fns = _road_chunk(kind, p, tests, model) if kind.has_road else _flat_chunk(kind, p, tests, model)
            _CHUNKS[key] = StepLoop(fns["step_chunk"], kind.payload, kind.has_road, short=fns["step_short"],
                                    constants=fns.get("step_constants"))
    _CHUNKS[pkey] = _CHUNKS[key]
    return _CHUNKS[key]


def _lean_chunk(kind: ModelKind, p: np.ndarray, tests: tuple, model: Callable[[], Model]):
    """The lean loop over CHUNK steps and its row vectors over ROW_BATCH rows, one library."""
    def build():
        m = model()
        body, consts = hoisted_loop(m, p, rows=False, name="step_constants")
        rows = row_batch_body(m, p).map("row_batch", "serial", ROW_BATCH, [], [])
        return [_mapped(body, "step_chunk", CHUNK, 4), rows, consts]

    text = f"kind {kind} chunk {CHUNK} rows {ROW_BATCH} tests {tests}"
    return compiled_by_source(f"gaussopt_lean{kind.tag}", text, ["step_chunk", "row_batch", "step_constants"], build)


def _flat_chunk(kind: ModelKind, p: np.ndarray, tests: tuple, model: Callable[[], Model]):
    def build():
        body, consts = hoisted_loop(model(), p, name="step_constants")
        return [_mapped(body, "step_chunk", CHUNK, 3), _mapped(body, "step_short", SHORT, 3), consts]

    # CHUNK is in the text: a caller may set it (a benchmark of chunk sizes)
    return compiled_by_source(f"gaussopt_step{kind.tag}", f"kind {kind} chunk {CHUNK} short {SHORT} tests {tests}",
                              ["step_chunk", "step_short", "step_constants"], build)


def _mapped(body: ca.Function, name: str, n: int, n_acc: int) -> ca.Function:
    """``body`` over n steps (``mapaccum``, its first n_acc inputs and outputs carried), named
    ``name`` (mapaccum names a power of its base after the nesting: a wrapper of fixed name)."""
    acc = body.mapaccum(name, n, list(range(n_acc)), list(range(n_acc)))
    args = acc.mx_in()
    return ca.Function(name, args, acc.call(args), acc.name_in(), acc.name_out())


def _road_chunk(kind: ModelKind, p: np.ndarray, tests: tuple, model: Callable[[], Model]):
    # the road window is shared by the steps (never a mapped input: see accumulate)
    def build():
        body = loop_step(model(), p)
        return [accumulate("step_chunk", body, CHUNK, 3, 2), accumulate("step_short", body, SHORT, 3, 2)]

    text = f"kind {kind} window {LOOP_WINDOW} chunk {CHUNK} short {SHORT} tests {tests}"
    return compiled_by_source(f"gaussopt_road{LOOP_WINDOW}{kind.tag}", text, ["step_chunk", "step_short"], build)
