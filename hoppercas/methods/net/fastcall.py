"""Low-overhead numeric calls of CasADi Functions (``Function.buffer``): a small fraction of the
per-call overhead of ``Function.__call__`` (measured on the net's coefficient Function,
docs/performance.md), which matters in the net's Python loops (top curve, regridding, tracing)."""

from __future__ import annotations

import numpy as np

__all__ = ["Buffered", "compiled"]


class Buffered:
    """``fn`` with preallocated dense argument and result arrays; ``f(*args)`` returns the results as
    arrays of the outputs' shapes (copies).  All inputs and outputs must be dense.

    The lowest-overhead use (a scalar loop): write into :attr:`inputs` (flat, column-major), call
    :meth:`evaluate`, read :attr:`outputs` (flat; overwritten by the next evaluation)."""

    def __init__(self, fn):
        self.fn = fn
        self._buf, self._eval = fn.buffer()
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._shapes = [(fn.size1_out(i), fn.size2_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self._args):
            if a.size != fn.size1_in(i) * fn.size2_in(i):
                raise ValueError(f"input {i} of {fn.name()} is sparse: Buffered needs dense inputs")
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buf.set_res(i, memoryview(r))

    @property
    def inputs(self):
        return self._args

    @property
    def outputs(self):
        return self._res

    def evaluate(self):
        self._eval()

    def __call__(self, *args):
        for a, x in zip(self._args, args):
            a[:] = np.ravel(x, order="F") if np.ndim(x) else x
        self._eval()
        return [r.reshape(s, order="F").copy() for r, s in zip(self._res, self._shapes)]


_COMPILED: dict = {}


def compiled(fn):
    """``fn`` compiled to C once (:func:`hoppercas.codegen.cache.compile_functions`, content-addressed disk
    cache), or ``fn`` itself where no C compiler is available or compilation fails.  Compiled, the net's
    row Function and the series' RK4 sweep run many times faster a call than in CasADi's virtual machine,
    for a compilation once per machine (the measurements: docs/performance.md)."""
    key = fn.name()
    if key not in _COMPILED:
        from hoppercas.codegen.cache import compile_functions, compiler_available

        out = fn
        if compiler_available():
            try:
                out = compile_functions([fn], f"hoppercas_{key}").functions[key]
            except RuntimeError:
                out = fn
        _COMPILED[key] = out
    return _COMPILED[key]
