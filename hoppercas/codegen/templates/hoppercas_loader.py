"""ctypes loader for libhoppercas_sizing.so (written by hoppercas export; no CasADi needed).

    from hoppercas_loader import FastSizingLibrary
    lib = FastSizingLibrary()            # ./libhoppercas_sizing.so (build it with make)
    out = lib.w_over_r([delta, mu_insert, mu_hopper, theta_w, a])   # radians, coefficients
    out["status"], out["W_over_R"]      # use an order's numbers only where its status is 0

@NAME@ sizes orders 0 ... @ORDER@. ``status`` is hoppercas.Status (orders 0 and 1; ``status_by_order``
has one per order), ``detail`` the fast path's finer reason (hoppercas.codegen.export.Detail).

Status codes: @STATUS_TEXT@
Detail codes: @DETAIL_TEXT@
"""

import ctypes
import os
import sys

NAME = "@NAME@"
ORDER = @ORDER@
#: code -> (name, meaning, what to do), from hoppercas.Status
STATUS = @STATUS_TABLE@
#: code -> (name, meaning, Status code), from hoppercas.codegen.export.Detail
DETAIL = @DETAIL_TABLE@
OUTPUTS = @OUTPUTS@
EXAMPLE = @EXAMPLE@
_casadi_int = ctypes.c_longlong  # CasADi's default casadi_int
_real = ctypes.c_double


class FastSizingLibrary:
    """The exported fast sizing function of one shared library."""

    def __init__(self, path=None):
        path = path or os.path.join(os.path.dirname(os.path.abspath(__file__)), "libhoppercas_sizing.so")
        self._lib = ctypes.CDLL(path)
        self._f = getattr(self._lib, NAME)
        self._f.restype = ctypes.c_int
        self._f.argtypes = [ctypes.POINTER(ctypes.POINTER(_real)), ctypes.POINTER(ctypes.POINTER(_real)),
                            ctypes.POINTER(_casadi_int), ctypes.POINTER(_real), ctypes.c_int]
        self._checkout = getattr(self._lib, NAME + "_checkout")
        self._checkout.restype = ctypes.c_int
        self._release = getattr(self._lib, NAME + "_release")
        self._release.argtypes = [ctypes.c_int]
        sizes = [_casadi_int() for _ in range(4)]
        getattr(self._lib, NAME + "_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (max(1, s.value) for s in sizes)
        self._arg = (ctypes.POINTER(_real) * n_arg)()
        self._res = (ctypes.POINTER(_real) * n_res)()
        self._iw = (_casadi_int * n_iw)()
        self._w = (_real * n_w)()
        self._p = (_real * 5)()
        self._out = {key: (_real * n)() for key, n in OUTPUTS}
        self._arg[0] = ctypes.cast(self._p, ctypes.POINTER(_real))
        for i, (key, _) in enumerate(OUTPUTS):
            self._res[i] = ctypes.cast(self._out[key], ctypes.POINTER(_real))

    def w_over_r(self, p):
        """dict for p (5,): ``status``, ``status_name``, ``detail``, ``detail_name`` (ints and names of
        orders 0 and 1), ``status_by_order``, ``detail_by_order`` (one per order 0 ... ORDER), and
        ``W_over_R``, ``r_star``, ``r_wall``, ``estimate`` (lists, one per order)."""
        values = [float(v) for v in p]
        if len(values) != 5:
            raise ValueError(f"p must hold 5 numbers (delta, mu_insert, mu_hopper, theta_w, a), got {len(values)}")
        for i, v in enumerate(values):
            self._p[i] = v
        mem = self._checkout()
        try:
            flag = self._f(self._arg, self._res, self._iw, self._w, mem)
        finally:
            self._release(mem)
        if flag:
            raise RuntimeError(f"{NAME} returned {flag}")
        out = {key: list(self._out[key]) for key, _ in OUTPUTS}
        status, detail = [int(v) for v in out.pop("status")], [int(v) for v in out.pop("detail")]
        out["status_by_order"] = status[:1] + status
        out["detail_by_order"] = detail[:1] + detail
        out["status"], out["detail"] = status[0], detail[0]
        out["status_name"] = STATUS.get(status[0], ("UNKNOWN",))[0]
        out["detail_name"] = DETAIL.get(detail[0], ("UNKNOWN",))[0]
        return out


if __name__ == "__main__":
    args = [float(a) for a in sys.argv[1:]] or EXAMPLE
    out = FastSizingLibrary().w_over_r(args)
    for k in range(ORDER + 1):
        s, d = out["status_by_order"][k], out["detail_by_order"][k]
        print(f"order{k} status {s} {STATUS.get(s, ('UNKNOWN',))[0]} detail {d} {DETAIL.get(d, ('UNKNOWN',))[0]} "
              f"W/R {out['W_over_R'][k]!r}")
