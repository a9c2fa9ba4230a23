"""The expansion in r/a to any order, derived from the full equations (2.6)–(2.11).

The fields are the truncated series

    T = Σ_k r^(k+1) T^k(θ),        v = Σ_k r^(k−1) v^k(θ)        (k = 0 … K),

put into (2.6)–(2.11), which are coded *once* (:func:`equation_terms`).  The
coefficient of each power of r is read off by truncated Laurent-series
arithmetic on CasADi SX coefficients (:class:`Series`): nothing is typed by hand
per order.  Order k is closed as follows (docs/expansion.md derives it):

* stress, k ≥ 1: states (w_k, z_k) with T^k_rr = σ^k − w_k, T^k_rθ = −z_k,
  T^k_θθ = σ^k + w_k, T^k_φφ = σ^k + 3 e_k / 2 (so p^k = σ^k + e_k / 2 and
  T^k_φφ − p^k = e_k).  e_k is fixed by (2.9) at order r^(k−1), σ^k by (2.8) at
  order r^(k+2) (affine in σ^k), and (w_k', z_k') by (2.6), (2.7) at order r^k
  (affine in them): a linear ODE in (w_k, z_k) with coefficients from lower orders.
* stress, k = 0: states (σ⁰, ψ⁰), w₀ = τ⁰ cos 2ψ⁰, z₀ = τ⁰ sin 2ψ⁰, e₀ from (2.9) at
  order r⁻¹ (it is 0), τ⁰ the root of (2.8) at order r² (quadratic, homogeneous).
* velocity, k = 0: v_θ⁰ ≡ 0 ((2.11) at r⁻² and the walls); v_r⁰' from (2.10) at r⁻¹,
  plus the flux quadrature flux⁰' = v_r⁰.
* velocity, k ≥ 1: states (v_r^k, v_θ^k); (v_r^k', v_θ^k') from (2.10) at r^(k−1) and
  (2.11) at r^(k−2).

From k = 2 on e_k involves the velocities of orders < k: the stages are
stress 0 → (velocity 0) → stress 1 → velocity 1 → stress 2 → velocity 2 → …
(stress 1 does not need velocity 0: (2.9) is homogeneous of degree 1 in v, so e_k is a
function of the ratios v^j / v_r⁰, and at k = 1 of none).

Blocks are named ``("stress", k)`` and ``("velocity", k)``; their states are
:func:`stress_state_names` and :func:`velocity_state_names`.  Each block's rhs is a
CasADi Function of θ, the states of the blocks it depends on (:func:`dependencies`)
and p.  This is the library's only statement of every order's equations, orders 0 and 1
included (:func:`hoppercas.model.named.functions` names them); they reproduce the
hand-derived forms of the paper's appendix to round-off (the test oracle
``tests/oracle_order01.py``, ``tests/model/test_expansion.py``).  :func:`full_terms_function` puts the
truncated fields of any order into the full equations for the residual test.
"""

from __future__ import annotations

import casadi as ca

from hoppercas.model import equations
from hoppercas.model.equations import A_SCALE, DELTA, MU_HOPPER, MU_INSERT, THETA_W

__all__ = ["MAX_ORDER", "Series", "equation_terms", "LEADING_POWER", "stress_state_names",
           "velocity_state_names", "dependencies", "block_sequence", "functions", "order_bc",
           "coefficients_function", "truncated_scaled_stress", "truncated_scaled_deviator", "full_terms_function"]

#: Highest order the stages register (the derivation itself has no limit; cost grows with k).
MAX_ORDER = 6
#: Lowest power of r in each full equation for T ~ r, v ~ 1/r: order k is the coefficient of
#: r^(LEADING_POWER + k).
LEADING_POWER = {"2.6": 0, "2.7": 0, "2.8": 2, "2.9": -1, "2.10": -1, "2.11": -2}
#: The derivation's self-check that the order-0 yield condition depends on ψ⁰ through τ⁰ only: its
#: difference at sample points of order one must be at rounding level (a local numeric).
_ISOTROPY_ROUNDING = 1e-12


def stress_state_names(k: int) -> tuple:
    """States of the order-k stress block: (σ⁰, ψ⁰), (w, z) at order 1, (w_k, z_k) above."""
    return ("sigma0", "psi0") if k == 0 else equations.ORDER1_STATES if k == 1 else (f"w{k}", f"z{k}")


def velocity_state_names(k: int) -> tuple:
    """States of the order-k velocity block: (v_r⁰, flux⁰) at order 0, (v_r^k, v_θ^k) above."""
    return ("v_r0", "flux0") if k == 0 else (f"v_r{k}", f"v_theta{k}")


def block_sequence(k_max: int) -> tuple:
    """All blocks up to order k_max in an order where each depends only on earlier ones.

    (stress 0, stress 1, velocity 0, velocity 1, stress 2, velocity 2, …).
    """
    seq = [("stress", 0), ("stress", 1), ("velocity", 0), ("velocity", 1)][:2 * min(k_max, 1) + 2]
    if k_max == 0:
        seq = [("stress", 0), ("velocity", 0)]
    for k in range(2, k_max + 1):
        seq += [("stress", k), ("velocity", k)]
    return tuple(seq)


def dependencies(kind: str, k: int) -> tuple:
    """The blocks whose states the order-k block's rhs (and closure) needs, itself included, in
    :func:`block_sequence` order."""
    if kind == "stress":
        vel = [("velocity", j) for j in range(k)] if k >= 2 else []
        blocks = [("stress", j) for j in range(k + 1)] + vel
    elif kind == "velocity":
        blocks = [("stress", j) for j in range(k + 1)] + [("velocity", j) for j in range(k + 1)]
    else:
        raise ValueError(f"kind must be 'stress' or 'velocity', got {kind!r}")
    order = block_sequence(max(k, 1))
    return tuple(sorted(blocks, key=order.index))


# ---------------------------------------------------------------------------
# Truncated Laurent series in r with SX coefficients
# ---------------------------------------------------------------------------

def _is_zero(x) -> bool:
    return isinstance(x, ca.SX) and x.is_zero() or (not isinstance(x, ca.SX) and x == 0)


class Series:
    """Σ_{n=lo}^{hi} c_n r^n, every coefficient up to ``hi`` known exactly, none beyond.

    ``cap`` is the highest power any result keeps (exact inputs such as constants or
    1/(a + r sin θ) are known up to it).  Arithmetic tracks how far a result is known, so a
    coefficient read beyond it raises instead of being silently incomplete.
    """

    __slots__ = ("lo", "c", "cap")

    def __init__(self, lo: int, coefficients, cap: int):
        self.lo = lo
        self.cap = cap
        self.c = [ca.SX(x) for x in coefficients][:max(0, cap - lo + 1)]

    @property
    def hi(self) -> int:
        return self.lo + len(self.c) - 1

    @classmethod
    def constant(cls, x, cap):
        return cls(0, [x] + [0] * cap, cap)

    @classmethod
    def power(cls, m, cap):
        """r^m, exactly."""
        return cls(m, [1] + [0] * (cap - m), cap)

    def coeff(self, n: int):
        """The coefficient of r^n."""
        if n > self.hi:
            raise RuntimeError(f"coefficient of r^{n} requested, but the series is known only up to r^{self.hi}")
        return ca.SX(0) if n < self.lo else self.c[n - self.lo]

    def _lift(self, other):
        return other if isinstance(other, Series) else Series.constant(other, self.cap)

    def __add__(self, other):
        other = self._lift(other)
        lo, hi = min(self.lo, other.lo), min(self.hi, other.hi, self.cap)
        return Series(lo, [self._get(n) + other._get(n) for n in range(lo, hi + 1)], self.cap)

    __radd__ = __add__

    def _get(self, n):
        return ca.SX(0) if n < self.lo else self.c[n - self.lo]

    def __neg__(self):
        return Series(self.lo, [-x for x in self.c], self.cap)

    def __sub__(self, other):
        return self + (-self._lift(other))

    def __rsub__(self, other):
        return self._lift(other) - self

    def __mul__(self, other):
        if not isinstance(other, Series):
            return Series(self.lo, [x * other for x in self.c], self.cap)
        lo = self.lo + other.lo
        hi = min(self.hi + other.lo, other.hi + self.lo, self.cap)
        out = []
        for n in range(lo, hi + 1):
            acc = ca.SX(0)
            for i in range(self.lo, self.hi + 1):
                j = n - i
                if other.lo <= j <= other.hi:
                    a, b = self.c[i - self.lo], other.c[j - other.lo]
                    if not (_is_zero(a) or _is_zero(b)):
                        acc = acc + a * b
            out.append(acc)
        return Series(lo, out, self.cap)

    __rmul__ = __mul__

    def __pow__(self, n: int):
        if n != 2:
            raise NotImplementedError("only squares are needed")
        return self * self

    def inverse(self):
        """1 / self; the leading coefficient must be structurally non-zero."""
        b0 = self.c[0]
        if _is_zero(b0):
            raise RuntimeError("cannot invert a series whose leading coefficient is zero")
        n_known = len(self.c)
        d = [1 / b0]
        for n in range(1, n_known):
            acc = ca.SX(0)
            for i in range(1, n + 1):
                acc = acc + self.c[i] * d[n - i]
            d.append(-acc / b0)
        return Series(-self.lo, d, self.cap)

    def __truediv__(self, other):
        if isinstance(other, Series):
            return self * other.inverse()
        return Series(self.lo, [x / other for x in self.c], self.cap)

    def __rtruediv__(self, other):
        return self._lift(other) * self.inverse()

    def d_r(self):
        """∂/∂r, term by term."""
        return Series(self.lo - 1, [n * x for n, x in zip(range(self.lo, self.hi + 1), self.c)], self.cap)

    def map(self, f):
        """Apply ``f`` to every coefficient (e.g. the total θ-derivative)."""
        return Series(self.lo, [f(x) for x in self.c], self.cap)


# ---------------------------------------------------------------------------
# The full equations (2.6)–(2.11), coded once
# ---------------------------------------------------------------------------

def equation_terms(theta, inv_r, s_over_h, c_over_h, T, p, D, dT_dr, dT_dtheta, v, dv_dr, dv_dtheta, delta):
    """Terms of (2.6)–(2.11); each equation is Σ terms = 0 (ρ g = 1).

    Works on CasADi expressions (numeric r) and on :class:`Series` alike.

    Parameters
    ----------
    inv_r, s_over_h, c_over_h : 1/r, sin θ/(a + r sin θ), cos θ/(a + r sin θ)
    T : (T_rr, T_rθ, T_θθ, T_φφ); p : mean stress; D : (T_rr − p, T_θθ − p, T_φφ − p)
    dT_dr, dT_dtheta : ∂T/∂r, ∂T/∂θ (same four components)
    v, dv_dr, dv_dtheta : (v_r, v_θ) and their r- and θ-derivatives
    The flow-rule ratios (2.9), (2.10) are cross-multiplied.
    """
    Trr, Trt, Ttt, Tpp = T
    Drr, Dtt, Dpp = D
    vr, vt = v
    s, c = ca.sin(theta), ca.cos(theta)
    return {
        "2.6": [dT_dr[0], inv_r * dT_dtheta[1], inv_r * Trr, s_over_h * Trr, c_over_h * Trt, -(inv_r * Ttt),
                -(s_over_h * Tpp), c],
        "2.7": [dT_dr[1], inv_r * dT_dtheta[2], 2 * (inv_r * Trt), s_over_h * Trt, c_over_h * Ttt,
                -(c_over_h * Tpp), -s],
        "2.8": [Drr**2, Dtt**2, Dpp**2, 2 * Trt**2, p**2 * (-2 * ca.sin(delta) ** 2)],
        "2.9": [s_over_h * vr * Dtt, c_over_h * vt * Dtt, -(inv_r * dv_dtheta[1] * Dpp), -(inv_r * vr * Dpp)],
        "2.10": [0.5 * (dv_dr[1] * Dtt), 0.5 * (inv_r * dv_dtheta[0] * Dtt), -0.5 * (inv_r * vt * Dtt),
                 -(inv_r * dv_dtheta[1] * Trt), -(inv_r * vr * Trt)],
        "2.11": [dv_dr[0], inv_r * dv_dtheta[1], inv_r * vr, s_over_h * vr, c_over_h * vt],
    }


# ---------------------------------------------------------------------------
# The derivation, order by order
# ---------------------------------------------------------------------------

class _Derivation:
    """Symbols and derived expressions of all orders derived so far (grown on demand)."""

    def __init__(self):
        self.theta = ca.SX.sym("theta")
        self.p = ca.SX.sym("p", len(equations.PARAMETER_NAMES))
        self.x = {}      # ("stress"|"velocity", k) → state symbols (2,)
        self.rate = {}   # block → d(states)/dθ (2,)
        self.T, self.pm, self.D = {}, {}, {}  # k → closure: T^k (4 list), p^k, (D_rr, D_θθ, D_φφ)^k
        self.sigma, self.e = {}, {}
        self.wz = {}     # k → (w_k, z_k) of the closure: T^k_rr − T^k_θθ = −2 w_k, T^k_rθ = −z_k
        self.dT = {}     # k → dT^k/dθ (4 list), once all rates it needs are known
        self.velocity_done = -1
        self.stress_done = -1

    def sym(self, block):
        """The state symbols (2,) of a block, created on first use."""
        if block not in self.x:
            kind, k = block
            self.x[block] = ca.SX.sym(f"{kind}{k}", 2)
        return self.x[block]

    def d_theta(self, expr, extra=()):
        """Total θ-derivative by the chain rule through every block whose rate is known (and ``extra``)."""
        syms = [self.x[b] for b in self.rate] + [s for s, _ in extra]
        rates = [self.rate[b] for b in self.rate] + [r for _, r in extra]
        d = ca.jacobian(expr, self.theta)
        if syms:
            d = d + ca.jtimes(expr, ca.vertcat(*syms), ca.vertcat(*rates))
        return d

    # -- series of the fields -------------------------------------------------

    def _stress_series(self, k, cap, Tk=None, pk=None, Dk=None, dTk=None):
        """Series of T, p, D, ∂T/∂r, ∂T/∂θ through order k (order k from the arguments if given)."""
        T_list = [self.T[j] for j in range(k)] + [Tk if Tk is not None else self.T[k]]
        p_list = [self.pm[j] for j in range(k)] + [pk if pk is not None else self.pm[k]]
        D_list = [self.D[j] for j in range(k)] + [Dk if Dk is not None else self.D[k]]
        T = [Series(1, [t[i] for t in T_list], cap) for i in range(4)]
        D = [Series(1, [d[i] for d in D_list], cap) for i in range(3)]
        p = Series(1, p_list, cap)
        dT = None
        if dTk is not None:
            dT_list = [self.dT[j] for j in range(k)] + [dTk]
            dT = [Series(1, [t[i] for t in dT_list], cap) for i in range(4)]
        return T, p, D, [t.d_r() for t in T], dT

    def _velocity_series(self, k, cap, rates):
        """Series of v, ∂v/∂r, ∂v/∂θ through order k; ``rates[j]`` = (v_r^j', v_θ^j')."""
        vr, vt, dvr, dvt = [], [], [], []
        for j in range(k + 1):
            x = self.sym(("velocity", j))
            if j == 0:  # v_θ⁰ ≡ 0; the second state is the flux quadrature, not a velocity
                vr.append(x[0]), vt.append(ca.SX(0)), dvr.append(rates[0][0]), dvt.append(ca.SX(0))
            else:
                vr.append(x[0]), vt.append(x[1]), dvr.append(rates[j][0]), dvt.append(rates[j][1])
        v = [Series(-1, vr, cap), Series(-1, vt, cap)]
        return v, [s.d_r() for s in v], [Series(-1, dvr, cap), Series(-1, dvt, cap)]

    def _terms(self, k, cap, stress, velocity):
        theta, a = self.theta, self.p[A_SCALE]
        T, p, D, dT_dr, dT_dtheta = stress
        v, dv_dr, dv_dtheta = velocity
        inv_h = Series(0, [a, ca.sin(theta)] + [0] * cap, cap).inverse()  # 1/(a + r sin θ), exact to the cap
        return equation_terms(theta, Series.power(-1, cap), inv_h * ca.sin(theta), inv_h * ca.cos(theta), T, p, D,
                              dT_dr, dT_dtheta if dT_dtheta is not None else [Series(1, [], cap)] * 4, v, dv_dr,
                              dv_dtheta, self.p[DELTA])

    def _coefficient(self, terms, eq, k):
        return equations.sum_terms(terms[eq]).coeff(LEADING_POWER[eq] + k)

    def _velocity_rates(self, k):
        """Known velocity rates below order k, and placeholder symbols at order k (must drop out)."""
        rates = {j: self.rate[("velocity", j)] for j in range(k)}
        placeholder_x = self.sym(("velocity", k))
        placeholder_rate = ca.SX.sym(f"placeholder_dv{k}", 2)
        rates[k] = placeholder_rate
        return rates, [placeholder_x, placeholder_rate]

    def velocity_ratio(self, expr, k):
        """expr, homogeneous of degree 0 in the velocities of orders < k, at v_r⁰ = 1 (v^j → v^j/v_r⁰)."""
        if k < 1:
            return expr
        v_r0 = self.sym(("velocity", 0))[0]
        old, new = [v_r0], [ca.SX(1)]
        for j in range(1, k):
            x = self.sym(("velocity", j))
            old += [x[0], x[1]]
            new += [x[0] / v_r0, x[1] / v_r0]
        return ca.substitute(expr, ca.vertcat(*old), ca.vertcat(*new))

    # -- stress of order k -----------------------------------------------------

    def derive_stress(self, k):
        if k <= self.stress_done:
            return
        if k >= 1:
            # the velocities of order k − 1 enter e_k (they drop out at k = 1, see the module docstring)
            self.derive_velocity(k - 1)
        cap = k + 3
        xk = self.sym(("stress", k))
        E = ca.SX.sym(f"e{k}")
        # e_k from (2.9) at r^(k−1) (T^k enters only through T^k_φφ − p^k = e_k).
        if k == 0:
            tau = ca.SX.sym("tau0")
            sig = xk[0]
            w, z = tau * ca.cos(2 * xk[1]), tau * ca.sin(2 * xk[1])
        else:
            sig = ca.SX.sym(f"sigma{k}")
            w, z = xk[0], xk[1]

        def closure(sigma_, e_):
            # w, z: this order's (w_k, z_k), or (τ⁰ cos 2ψ⁰, τ⁰ sin 2ψ⁰) at order 0 (read at call time)
            return ([sigma_ - w, -z, sigma_ + w, sigma_ + 1.5 * e_], sigma_ + 0.5 * e_,
                    [-w - 0.5 * e_, w - 0.5 * e_, e_])

        Tk, pk, Dk = closure(sig, E)
        rates, placeholders = self._velocity_rates(k)
        stress = self._stress_series(k, cap, Tk, pk, Dk)
        velocity = self._velocity_series(k, cap, rates)
        c9 = self._coefficient(self._terms(k, cap, stress, velocity), "2.9", k)
        b = ca.substitute(c9, E, 0)
        e_k = ca.SX(0) if b.is_zero() else self.velocity_ratio(equations.solve_affine(c9, E), k)
        self._check_free_of(e_k, placeholders + [sig, E] + ([tau] if k == 0 else []), f"e{k}")
        # σ^k (τ⁰ at order 0) from (2.8) at r^(k+2).
        Tk, pk, Dk = closure(sig, e_k)
        c8 = self._coefficient(self._terms(k, cap, self._stress_series(k, cap, Tk, pk, Dk), velocity), "2.8", k)
        if k == 0:
            # Homogeneous quadratic in (τ⁰, σ⁰): τ⁰ = κ σ⁰ with κ the positive root at σ⁰ = 1.  The yield
            # condition is isotropic in the (r, θ) plane: it depends on (w₀, z₀) = τ⁰ (cos 2ψ⁰, sin 2ψ⁰) only
            # through τ⁰, so κ is read off at ψ⁰ = 0 (where CasADi does not need cos² + sin² = 1); the
            # isotropy is checked numerically.
            self._check_isotropic(ca.substitute(c8, sig, 1), tau, xk[1])
            q = ca.substitute(ca.substitute(c8, sig, 1), xk[1], 0)
            A = ca.substitute(ca.hessian(q, tau)[0], tau, 0) / 2
            B = ca.substitute(ca.jacobian(q, tau), tau, 0)
            if not B.is_zero():
                raise RuntimeError("the order-0 yield condition has a linear term in tau0")
            tau_k = sig * ca.sqrt(-ca.substitute(q, tau, 0) / A)
            w, z = tau_k * ca.cos(2 * xk[1]), tau_k * ca.sin(2 * xk[1])
            sigma_k = sig
        else:
            sigma_k = equations.solve_affine(c8, sig)
        self._check_free_of(sigma_k if k else tau_k, placeholders + [E, sig if k else tau], f"sigma{k}")
        Tk, pk, Dk = closure(sigma_k, e_k)
        # (x_k)' from (2.6), (2.7) at r^k, affine in the unknown rates.
        dxk = ca.SX.sym(f"dx{k}", 2)
        dTk = [self.d_theta(t, [(xk, dxk)]) for t in Tk]
        stress = self._stress_series(k, cap, Tk, pk, Dk, dTk)
        terms = self._terms(k, cap, stress, velocity)
        res = ca.vertcat(self._coefficient(terms, "2.6", k), self._coefficient(terms, "2.7", k))
        rate = equations.solve_affine(res, dxk)
        self._check_free_of(rate, placeholders, f"stress{k} rate")
        self.T[k], self.pm[k], self.D[k], self.sigma[k], self.e[k] = Tk, pk, Dk, sigma_k, e_k
        self.wz[k] = (w, z)
        self.rate[("stress", k)] = rate
        self.dT[k] = [self.d_theta(t) for t in Tk]
        self.stress_done = k

    # -- velocity of order k ---------------------------------------------------

    def derive_velocity(self, k):
        if k <= self.velocity_done:
            return
        self.derive_stress(k)
        if k >= 1:
            self.derive_velocity(k - 1)
        cap = k + 3
        uk = self.sym(("velocity", k))
        duk = ca.SX.sym(f"du{k}", 2)
        rates = {j: self.rate[("velocity", j)] for j in range(k)}
        rates[k] = duk
        stress = self._stress_series(k, cap)
        terms = self._terms(k, cap, stress, self._velocity_series(k, cap, rates))
        if k == 0:
            dv_r0 = equations.solve_affine(self._coefficient(terms, "2.10", 0), duk[0])
            rate = ca.vertcat(dv_r0, uk[0])  # flux⁰' = v_r⁰
        else:
            res = ca.vertcat(self._coefficient(terms, "2.10", k), self._coefficient(terms, "2.11", k))
            rate = equations.solve_affine(res, duk)
        self.rate[("velocity", k)] = rate
        self.velocity_done = k

    def _check_isotropic(self, q, tau, psi):
        """Raise unless q(τ, ψ) = q(τ, 0) at sample points (q the order-0 yield condition at σ⁰ = 1)."""
        f = ca.Function("yield0", [tau, psi, self.p], [q - ca.substitute(q, psi, 0)])
        for t, angle, delta in ((0.3, 0.4, 0.7), (1.1, -0.9, 0.3), (0.7, 1.3, 1.1)):
            value = float(f(t, angle, [delta, 0.2, 0.3, 0.5, 1.0]))
            if abs(value) > _ISOTROPY_ROUNDING:
                raise RuntimeError(f"the order-0 yield condition depends on psi0 beyond tau0 ({value:g})")

    @staticmethod
    def _check_free_of(expr, symbols, what):
        for s in symbols:
            if ca.depends_on(expr, s):
                raise RuntimeError(f"the derived {what} depends on {s}: the expansion is not closed at this order")


_DERIVATION: list = []


def _derivation() -> _Derivation:
    if not _DERIVATION:
        _DERIVATION.append(_Derivation())
    return _DERIVATION[0]


# ---------------------------------------------------------------------------
# CasADi Functions, per block
# ---------------------------------------------------------------------------

_FUNCTIONS: dict = {}


def _inputs(d, blocks):
    return [d.theta] + [d.sym(b) for b in blocks] + [d.p]


def _input_names(blocks):
    return ["theta"] + [f"x_{kind}{k}" for kind, k in blocks] + ["p"]


def functions(kind: str, k: int) -> dict:
    """CasADi Functions of the order-k block; inputs (θ, states of :func:`dependencies`, p).

    ``kind == "stress"``: ``rhs`` → d(x_k)/dθ; ``closure`` → (T^k (4), σ^k, e_k, dT^k/dθ (4)).
    ``kind == "velocity"``: ``rhs`` → d(u_k)/dθ.
    """
    key = (kind, k)
    if key in _FUNCTIONS:
        return _FUNCTIONS[key]
    if not (isinstance(k, int) and 0 <= k):
        raise ValueError(f"order must be an integer >= 0, got {k!r}")
    d = _derivation()
    blocks = dependencies(kind, k)
    if kind == "stress":
        d.derive_stress(k)
    else:
        d.derive_velocity(k)
    args, names = _inputs(d, blocks), _input_names(blocks)
    rate = ca.cse(d.rate[(kind, k)])
    out = {"rhs": ca.Function(f"exp_{kind}{k}_rhs", args, [rate], names, ["rate"])}
    if kind == "stress":
        out["closure"] = ca.Function(f"exp_stress{k}_closure", args,
                                     [ca.vertcat(*d.T[k]), d.sigma[k], d.e[k], ca.vertcat(*d.dT[k])],
                                     names, ["T", "sigma", "e", "dT"])
        out["deviator"] = ca.Function(f"exp_stress{k}_deviator", args, [ca.vertcat(*d.wz[k])], names, ["wz"])
    _FUNCTIONS[key] = out
    return out


def order_bc(kind: str, k: int, xa: dict, xb: dict, p):
    """Boundary residuals of the order-k block; ``xa``, ``xb``: block → states at θ1, θ2.

    Stress k ≥ 1: the friction condition (2.12) T_rθ = ±μ T_θθ at order r^(k+1), i.e.
    T^k_rθ − μ1 T^k_θθ = 0 at θ1, T^k_rθ + μ2 T^k_θθ = 0 at θ2.  Stress 0: its root (3.6).
    Velocity 0: flux⁰(θ1) = 0, flux⁰(θ2) = −1 (∫ v_r⁰ dθ = −1).  Velocity k ≥ 1: v_θ^k = 0 on
    both walls ((2.13) at order r^(k−1)); nothing else is free (docs/expansion.md).
    """
    theta_w = p[THETA_W]
    if kind == "velocity":
        ua, ub = xa[("velocity", k)], xb[("velocity", k)]
        if k == 0:
            return ca.vertcat(ua[1], ub[1] + 1)
        return ca.vertcat(ua[1], ub[1])
    if k == 0:
        return equations.order0_bc(xa[("stress", 0)], xb[("stress", 0)], p)
    closure = functions("stress", k)["closure"]
    blocks = dependencies("stress", k)
    Ta = closure(-theta_w, *[xa[b] for b in blocks], p)[0]
    Tb = closure(theta_w, *[xb[b] for b in blocks], p)[0]
    return ca.vertcat(equations.wall_traction(-theta_w, Ta, p[MU_INSERT], -1),
                      equations.wall_traction(theta_w, Tb, p[MU_HOPPER], +1))


def truncated_scaled_stress(k: int, r, theta, x: dict, p):
    """S = T/r = Σ_{j≤k} r^j T^j (components rr, rθ, θθ, φφ); ``x``: block → states."""
    S = 0
    for j in range(k + 1):
        closure = functions("stress", j)["closure"]
        Tj = closure(theta, *[x[b] for b in dependencies("stress", j)], p)[0]
        S = Tj if j == 0 else S + r**j * Tj
    return S


def truncated_scaled_deviator(k: int, r, theta, x: dict, p):
    """(X, Y) = (−(S_rr − S_θθ)/2, −S_rθ) of S = :func:`truncated_scaled_stress`, = Σ_{j≤k} r^j (w_j, z_j):
    what the stress characteristics depend on (:func:`hoppercas.model.equations.characteristic_slopes_of_deviator`),
    from the closure's (w_j, z_j) directly — σ^j, which cancels in S_rr − S_θθ, is not computed."""
    X = Y = 0
    for j in range(k + 1):
        deviator = functions("stress", j)["deviator"]
        wz = deviator(theta, *[x[b] for b in dependencies("stress", j)], p)
        X, Y = (wz[0], wz[1]) if j == 0 else (X + r**j * wz[0], Y + r**j * wz[1])
    return X, Y


def coefficients_function(K: int) -> ca.Function:
    """(θ, states of every block up to order K in :func:`block_sequence` order, p) →
    T (4, K+1), dT/dθ (4, K+1), v (2, K+1), dv/dθ (2, K+1): the expansion's coefficients.

    Used by the residual-order test and by :func:`hoppercas.tasks.expansion.fields_by_order`.
    """
    key = ("coefficients", K)
    if key in _FUNCTIONS:
        return _FUNCTIONS[key]
    d = _derivation()
    d.derive_velocity(K)
    blocks = block_sequence(K)
    T = ca.horzcat(*[ca.vertcat(*d.T[k]) for k in range(K + 1)])
    dT = ca.horzcat(*[ca.vertcat(*d.dT[k]) for k in range(K + 1)])
    v, dv = [], []
    for k in range(K + 1):
        x, r = d.sym(("velocity", k)), d.rate[("velocity", k)]
        v.append(ca.vertcat(x[0], 0) if k == 0 else x)
        dv.append(ca.vertcat(r[0], 0) if k == 0 else r)
    fn = ca.Function(f"exp_coefficients{K}", _inputs(d, blocks), [T, dT, ca.horzcat(*v), ca.horzcat(*dv)],
                     _input_names(blocks), ["T", "dT", "v", "dv"])
    _FUNCTIONS[key] = fn
    return fn


def full_terms_function(K: int) -> ca.Function:
    """(r, θ, states of every block up to order K in :func:`block_sequence` order, p) → the terms of
    (2.6)–(2.11) (:func:`equation_terms`, one column per equation in
    :data:`hoppercas.model.equations.FULL_EQUATIONS` order) for the truncated fields
    T = Σ_{k≤K} r^(k+1) T^k, v = Σ_{k≤K} r^(k−1) v^k at a numeric r (> 0).

    Each equation's terms sum to zero up to the truncation: the residual-order test
    (:func:`hoppercas.verification.expansion_residuals`) measures how fast.
    """
    key = ("full_terms", K)
    if key in _FUNCTIONS:
        return _FUNCTIONS[key]
    d = _derivation()
    d.derive_velocity(K)
    blocks = block_sequence(K)
    inputs, names = _inputs(d, blocks), _input_names(blocks)
    T, dT, v, dv = coefficients_function(K)(*inputs)
    r, theta, p = ca.SX.sym("r"), d.theta, d.p
    orders = range(K + 1)
    Tf = sum(r ** (k + 1) * T[:, k] for k in orders)
    dT_dr = sum((k + 1) * r ** k * T[:, k] for k in orders)
    dT_dtheta = sum(r ** (k + 1) * dT[:, k] for k in orders)
    vf = sum(r ** (k - 1) * v[:, k] for k in orders)
    dv_dr = sum((k - 1) * r ** (k - 2) * v[:, k] for k in orders)
    dv_dtheta = sum(r ** (k - 1) * dv[:, k] for k in orders)
    mean = (Tf[0] + Tf[2] + Tf[3]) / 3
    h = p[A_SCALE] + r * ca.sin(theta)
    terms = equation_terms(theta, 1 / r, ca.sin(theta) / h, ca.cos(theta) / h, [Tf[i] for i in range(4)], mean,
                           [Tf[0] - mean, Tf[2] - mean, Tf[3] - mean], [dT_dr[i] for i in range(4)],
                           [dT_dtheta[i] for i in range(4)], [vf[0], vf[1]], [dv_dr[0], dv_dr[1]],
                           [dv_dtheta[0], dv_dtheta[1]], p[DELTA])
    fn = ca.Function(f"exp_full_terms{K}", [r] + inputs, [ca.vertcat(*terms[eq]) for eq in equations.FULL_EQUATIONS],
                     ["r"] + names, [f"eq{eq.replace('.', '_')}" for eq in equations.FULL_EQUATIONS])
    _FUNCTIONS[key] = fn
    return fn
