"""Calling CasADi Functions with NumPy arrays, without the per-call conversions.

``Function.__call__`` turns every NumPy argument into a DM and every result back, which
costs 10 to 20 us per argument: the step QP's helpers (the RK4 step, the KKT solve, the
conic QP's data) are cheap to evaluate, so on the simulator's event path that conversion
would be nearly all of the time (a 48-instruction Function takes 95 us per call so).
:class:`BufferedFunction` instead evaluates through ``Function.buffer``: the inputs are
copied into preallocated arrays that CasADi reads in place, and the outputs are read from
preallocated arrays (about 2 us per call plus the evaluation itself).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .cache import process_cache


class BufferedFunction:
    """``fn`` evaluated through its buffer interface.

    Calling it with the inputs (array-likes, or numbers, of the inputs' shapes; vectors may
    be given flat) returns the outputs as new NumPy arrays: column vectors flattened to 1-D,
    scalars as 1-element arrays, matrices 2-D (dense, structural zeros filled in).
    """

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._buf, self._eval = fn.buffer()
        self._args = []
        for i in range(fn.n_in()):
            sp = fn.sparsity_in(i)
            if not sp.is_dense():
                raise ValueError(f"{fn.name()}: input {fn.name_in(i)} is not dense")
            a = np.zeros(sp.nnz())
            self._args.append(a)
            self._buf.set_arg(i, memoryview(a))
        self._res, self._out = [], []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            r = np.zeros(sp.nnz())
            self._res.append(r)
            self._buf.set_res(i, memoryview(r))
            rows, cols = sp.get_triplet()
            shape = (sp.size1(),) if sp.size2() == 1 else (sp.size1(), sp.size2())
            self._out.append((shape, sp.is_dense(), np.array(rows, dtype=int), np.array(cols, dtype=int)))

    def stats(self) -> dict:
        """The statistics of the last call (a solver's ``success``, ``return_status``)."""
        return self._buf.stats()

    def named(self, **inputs) -> dict[str, np.ndarray]:
        """Call with inputs by name (the missing ones take the Function's defaults); the
        outputs by name."""
        unknown = set(inputs) - set(self.fn.name_in())
        if unknown:
            raise TypeError(f"{self.fn.name()}: unknown inputs {sorted(unknown)}")
        args = [inputs[n] if n in inputs else self.fn.default_in(i) for i, n in enumerate(self.fn.name_in())]
        return dict(zip(self.fn.name_out(), self(*args)))

    def __call__(self, *inputs) -> list[np.ndarray]:
        if len(inputs) != len(self._args):
            raise TypeError(f"{self.fn.name()}: expected {len(self._args)} inputs, got {len(inputs)}")
        for i, (a, v) in enumerate(zip(self._args, inputs)):
            v = np.asarray(v, dtype=float)
            if v.ndim == 2:  # CasADi stores column-major
                v = v.T
            if v.size != a.size and v.size != 1:
                raise ValueError(f"{self.fn.name()}: input {self.fn.name_in(i)} has {v.size} entries, "
                                 f"expected {a.size}")
            a[...] = v.ravel() if v.size == a.size else v.ravel()[0]
        self._eval()
        out = []
        for r, (shape, dense, rows, cols) in zip(self._res, self._out):
            if dense:
                out.append(r.reshape(shape[::-1]).T.copy() if len(shape) == 2 else r.copy())
            else:
                full = np.zeros(shape)
                if len(shape) == 2:
                    full[rows, cols] = r
                else:
                    full[rows] = r
                out.append(full)
        return out


_SHARED: dict[int, tuple[ca.Function, BufferedFunction]] = process_cache("calls.shared")


def shared(fn: ca.Function) -> BufferedFunction:
    """The :class:`BufferedFunction` of ``fn``, made once per Function object in this
    process (a model's Functions are shared by every Simulator of the model, so an ensemble
    does not set up their buffers again for each run). Its buffers are reused: not for
    calls from several threads at once."""
    entry = _SHARED.get(id(fn))
    if entry is None or entry[0] is not fn:  # (the Function is kept: its id stays its own)
        entry = (fn, BufferedFunction(fn))
        _SHARED[id(fn)] = entry
    return entry[1]
