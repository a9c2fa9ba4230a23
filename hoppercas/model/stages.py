"""What a stage is: its states, boundary conditions and the stage it needs.

The expansion gives a block-triangular ODE system (3.19): order-0 stress
(σ⁰, ψ⁰), then order-1 stress (w, z), then velocities (v_r⁰, v_r¹, v_θ¹ and
the flux quadrature).  Insert sizing adds blocks for the characteristics:
ln r of the downstream and the upstream curve at each order, with the free
scalar r* of that order.

A stage integrates its own blocks together with the blocks it depends on (so
a transcription or a shooting solver can integrate the previous blocks
alongside), but only its own blocks are unknown.  Monolithic variants make
every block unknown.

All stages use the normalised angle ``s ∈ [0, 1]``, θ = θ1 + s (θ2 − θ1) with
θ1 = −θW, θ2 = θW (:func:`hoppercas.model.geometry.theta_of_s`), so that θW may be a parameter
or even a decision variable.

Every stage is registered once in :data:`CATALOGUE`, under a :class:`StageKey` (kind, order,
characteristics, variant), together with its name; :func:`stage_name` and :func:`stage_key` are the
two directions of that one table, and the name functions (:func:`order_stage_name`,
:func:`sizing_order_stage_name`, :func:`sizing_upto_stage_name`, :func:`sizing_stage_name`,
:func:`trace_stage_name`) are lookups in it.  The names themselves are fixed: they name the
CasADi Functions (and so the generated and cached code).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

import math

import casadi as ca
import numpy as np

from hoppercas.model import equations, expansion, geometry, named
from hoppercas.model.equations import A_SCALE, DELTA, MU_HOPPER, MU_INSERT, THETA_W

__all__ = ["Stage", "stage", "STAGE_NAMES", "stages_for", "sizing_stage_name", "initial_guess", "r_top",
           "order_stage_name", "sizing_order_stage_name", "sizing_upto_stage_name", "trace_stage_name",
           "StageKey", "CATALOGUE", "STAGE_KINDS", "CURVE_KINDS", "is_curves_stage", "STAGE_VARIANTS", "stage_name", "stage_key"]

N_PARAMETERS = len(equations.PARAMETER_NAMES)


@dataclass(frozen=True)
class Stage:
    """One staged sub-problem.

    Attributes
    ----------
    name : str
    states : tuple of str
        All states integrated, shape (n,): the known blocks first, then the unknown ones.
    unknown : slice
        Which entries of the state are this stage's unknowns.
    free : tuple of str
        Scalar unknowns that are not states (r* of the sizing stages).
    requires : str or None
        The stage whose solution supplies the known blocks.
    rhs : casadi.Function
        (s, x[n], p[5]) → dx/ds[n].
    bc : casadi.Function
        (xa[n], xb[n], p[5], v[len(free)]) → residual[n_unknown + len(free)] at θ1 (xa) and θ2 (xb).
    margin_states : tuple of str
        The characteristics (their ln r states) whose admissibility margins ``margins`` returns.
    margins : casadi.Function or None
        (s, x[n], p[5]) → margins[len(margin_states)]: a curve is admissible while its margin is
        positive (:func:`hoppercas.model.named.characteristic_slopes`); None if the stage has no curves.
    """

    name: str
    states: tuple
    unknown: slice
    free: tuple
    requires: str | None
    rhs: ca.Function
    bc: ca.Function
    margin_states: tuple = ()
    margins: ca.Function | None = None

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_unknown(self) -> int:
        return self.unknown.stop - self.unknown.start

    @property
    def n_free(self) -> int:
        return len(self.free)


# ---------------------------------------------------------------------------
# Blocks: states, free scalars, right-hand side and boundary conditions
# ---------------------------------------------------------------------------

def r_top(p):
    """:func:`hoppercas.model.geometry.r_top` of a parameter vector ``p`` (floats or CasADi)."""
    return geometry.r_top(p[THETA_W], p[A_SCALE])


def _blocks():
    fn = named.functions()
    zero2 = ca.DM.zeros(2)

    def stress_block(states, rhs, bc):
        return {"states": states, "free": (), "rhs": rhs, "bc": bc}

    blocks = {
        "order0": stress_block(
            equations.ORDER0_STATES,
            lambda th, x, p: fn["order0_rhs"](th, x["order0"], p),
            lambda xa, xb, p, v: fn["order0_bc"](xa["order0"], xb["order0"], p)),
        "order1": stress_block(
            equations.ORDER1_STATES,
            lambda th, x, p: fn["order1_rhs"](th, x["order0"], x["order1"], p),
            lambda xa, xb, p, v: fn["order1_bc"](xa["order0"], xa["order1"], xb["order0"], xb["order1"], p)),
        "velocity": stress_block(
            equations.VELOCITY_STATES,
            lambda th, x, p: fn["velocity_rhs"](th, x["order0"], x["order1"], x["velocity"], p),
            lambda xa, xb, p, v: fn["velocity_bc"](xa["velocity"], xb["velocity"])),
    }
    for kind in equations.CHARACTERISTIC_KINDS:
        for order in (0, 1):
            blocks[f"char_{kind}{order}"] = _characteristic_block(fn, kind, order, zero2)
            for short in ("down", "up"):
                blocks[f"curve_{kind}{order}{short}"] = _single_curve_block(fn, kind, order, short, zero2)
    return blocks


def _expansion_block(name):
    """A block of the generic expansion: "exp_stress{k}", "exp_velocity{k}" or "exp_char_{kind}{k}"."""
    body = name[len("exp_"):]
    if body.startswith("char_"):
        kind = "stress" if body.startswith("char_stress") else "velocity"
        return _expansion_characteristic_block(kind, int(body[len("char_") + len(kind):]))
    kind = "stress" if body.startswith("stress") else "velocity"
    k = int(body[len(kind):])
    deps = expansion.dependencies(kind, k)
    names = [_exp_name(b) for b in deps]
    rhs_fn = expansion.functions(kind, k)["rhs"]
    states = expansion.stress_state_names(k) if kind == "stress" else expansion.velocity_state_names(k)

    def rhs(th, x, p):
        return rhs_fn(th, *[x[n] for n in names], p)

    def bc(xa, xb, p, v):
        return expansion.order_bc(kind, k, {b: xa[n] for b, n in zip(deps, names)},
                                  {b: xb[n] for b, n in zip(deps, names)}, p)

    return {"states": states, "free": (), "rhs": rhs, "bc": bc}


def _curve_pair_bc(name):
    """The conditions of a pair of characteristics (block ``name``: ln r_down, ln r_up; free r*)."""

    def bc(xa, xb, p, v):
        ln_r_top = ca.log(r_top(p))  # the insert's vertex
        return ca.vertcat(xa[name][0] - ln_r_top,            # downstream curve starts at the top
                          ca.exp(xa[name][1]) - v[0],        # upstream curve starts at the bottom edge r*
                          xb[name][1] - xb[name][0])         # the two meet on the hopper wall

    return bc


def _expansion_characteristic_block(kind, k):
    """ln r of the order-k downstream curve from the insert top and upstream curve from r*_k.

    The slopes are those of the stress truncated at order k, S = Σ_{j≤k} r^j T^j
    (:func:`hoppercas.model.expansion.truncated_scaled_stress`); conditions as in
    :func:`_characteristic_block`.
    """
    name = f"exp_char_{kind}{k}"
    deps = expansion.dependencies("stress", k)
    names = [_exp_name(b) for b in deps]

    def slopes(ln_r, th, x, p):
        fields = {b: x[n] for b, n in zip(deps, names)}
        if kind == "stress" and k >= 2:
            # The stress characteristics need only the deviator (X, Y): from (w_j, z_j), without σ^j
            # (which cancels, and from order 2 on needs the velocities and their derivatives).
            X, Y = expansion.truncated_scaled_deviator(k, ca.exp(ln_r), th, fields, p)
            return equations.characteristic_slopes_of_deviator(X, Y, p[DELTA])
        S = expansion.truncated_scaled_stress(k, ca.exp(ln_r), th, fields, p)
        return equations.characteristic_slopes_of(S, p[DELTA], kind)

    def rhs(th, x, p):
        return ca.vertcat(slopes(x[name][0], th, x, p)[0], slopes(x[name][1], th, x, p)[1])

    bc = _curve_pair_bc(name)

    def margins(th, x, p):
        return ca.vertcat(slopes(x[name][0], th, x, p)[2], slopes(x[name][1], th, x, p)[3])

    return {"states": (f"ln_r_down{k}", f"ln_r_up{k}"), "free": (f"r_star{k}",), "rhs": rhs, "bc": bc,
            "margins": margins}


def _single_curve_block(fn, kind, order, short, zero2):
    """One characteristic's ln r, no boundary conditions: for tracing a curve from any start."""
    slope = fn[f"characteristic_{kind}_order{order}"]
    name = f"curve_{kind}{order}{short}"
    out = 0 if short == "down" else 1

    def rhs(th, x, p):
        x1 = x["order1"] if order == 1 else zero2
        return slope(x[name][0], th, x["order0"], x1, p)[out]

    return {"states": (f"ln_r_{short}{order}",), "free": (), "rhs": rhs,
            "bc": lambda xa, xb, p, v: ca.SX(0, 1)}


def _characteristic_block(fn, kind, order, zero2):
    """ln r of the downstream curve from the insert top and the upstream curve from r* (order ``order``)."""
    slope = fn[f"characteristic_{kind}_order{order}"]
    name = f"char_{kind}{order}"

    def rhs(th, x, p):
        x1 = x["order1"] if order == 1 else zero2
        ln_down, ln_up = x[name][0], x[name][1]
        return ca.vertcat(slope(ln_down, th, x["order0"], x1, p)[0], slope(ln_up, th, x["order0"], x1, p)[1])

    bc = _curve_pair_bc(name)

    def margins(th, x, p):
        x1 = x["order1"] if order == 1 else zero2
        return ca.vertcat(slope(x[name][0], th, x["order0"], x1, p)[2], slope(x[name][1], th, x["order0"], x1, p)[3])

    return {"states": (f"ln_r_down{order}", f"ln_r_up{order}"), "free": (f"r_star{order}",), "rhs": rhs, "bc": bc,
            "margins": margins}


# ---------------------------------------------------------------------------
# The stage catalogue: every stage once, under its key and its name
# ---------------------------------------------------------------------------

#: What a stage solves for (the ``kind`` of a :class:`StageKey`):
#:
#: * "stress": the stress field of order k (σ⁰, ψ⁰ at k = 0; w_k, z_k above);
#: * "velocity": the velocity field of order k (v⁰ and v¹ together at k = 1);
#: * "sizing_order": the two characteristics of order k alone, r*_k free, the fields known;
#: * "sizing_upto": the characteristics of orders 0 … k in one stage, r*_0 … r*_k free;
#: * "trace": one characteristic of order k, integration only (no boundary conditions).
STAGE_KINDS = ("stress", "velocity", "sizing_order", "sizing_upto", "trace")
#: The kinds whose stages carry characteristic curves (the unknowns r*), as against the fields' stages.
CURVE_KINDS = ("sizing_order", "sizing_upto")

#: Which of several stages with one (kind, order, characteristics) (the ``variant`` of a :class:`StageKey`):
#:
#: * "": the stage of the expansion's chain (order0 → order1 → velocity1 → order2 → …); the only
#:   stage where there is one;
#: * "named": built from the blocks of orders 0 and 1 by name (:mod:`hoppercas.model.named`), its
#:   own blocks unknown and the blocks below from the stage it requires;
#: * "monolithic": the same blocks as "named", every one of them unknown (no required stage);
#: * "down", "up": the downstream or the upstream curve of a "trace".
STAGE_VARIANTS = ("", "named", "monolithic", "down", "up")


class StageKey(NamedTuple):
    """The key of one stage in :data:`CATALOGUE`.

    Attributes
    ----------
    kind : str
        What the stage solves for, one of :data:`STAGE_KINDS`.
    order : int
        The expansion order k it solves for (the highest, for "sizing_upto"), 0 ≤ k ≤
        :data:`hoppercas.model.expansion.MAX_ORDER`.
    characteristics : {"stress", "velocity"} or None
        The characteristics of a sizing or trace stage; None for the field stages.
    variant : str
        One of :data:`STAGE_VARIANTS`; "" where the (kind, order, characteristics) has one stage.
    """

    kind: str
    order: int
    characteristics: str | None = None
    variant: str = ""


# name → (blocks integrated, how many trailing blocks are unknown, required stage)
_LAYOUT = {}
_NAME_OF = {}


def _register(key: StageKey, name: str, layout: tuple) -> None:
    """Enter one stage in the catalogue: its key and name each at most once."""
    if key in _NAME_OF or name in _LAYOUT:
        raise RuntimeError(f"stage {name!r} or key {key} registered twice")
    _NAME_OF[key] = name
    _LAYOUT[name] = layout


_register(StageKey("stress", 0), "order0", (("order0",), 1, None))
_register(StageKey("stress", 1), "order1", (("order0", "order1"), 1, "order0"))
_register(StageKey("velocity", 1, None, "named"), "velocity", (("order0", "order1", "velocity"), 1, "order1"))
_register(StageKey("velocity", 1, None, "monolithic"), "monolithic", (("order0", "order1", "velocity"), 3, None))
for _kind in equations.CHARACTERISTIC_KINDS:
    _blocks01 = ("order0", "order1", f"char_{_kind}0", f"char_{_kind}1")
    _register(StageKey("sizing_upto", 1, _kind, "named"), f"sizing_{_kind}", (_blocks01, 2, "order1"))
    _register(StageKey("sizing_upto", 1, _kind, "monolithic"), f"sizing_{_kind}_monolithic", (_blocks01, 4, None))
    _register(StageKey("sizing_upto", 0, _kind, "named"), f"sizing0_{_kind}",
              (("order0", f"char_{_kind}0"), 1, "order0"))
    _register(StageKey("sizing_upto", 0, _kind, "monolithic"), f"sizing0_{_kind}_monolithic",
              (("order0", f"char_{_kind}0"), 2, None))
    for _order, _stress in ((0, ("order0",)), (1, ("order0", "order1"))):
        for _short in ("down", "up"):
            # Integration only (no boundary conditions): one curve with the stresses it needs.
            _register(StageKey("trace", _order, _kind, _short), f"trace_{_kind}{_order}_{_short}",
                      (_stress + (f"curve_{_kind}{_order}{_short}",), 1, _stress[-1]))

# ---------------------------------------------------------------------------
# The expansion to any order (hoppercas.model.expansion): generic layouts, one function of k
# ---------------------------------------------------------------------------
# Blocks "exp_stress{k}", "exp_velocity{k}", "exp_char_{kind}{k}" come from the generic derivation.
# The chain is order0 → order1 (the stages above) → velocity1 → order2 → velocity2 → …: from order 2
# on the stress needs the velocities of the order below (docs/expansion.md).

def _exp_name(block):
    kind, k = block
    return f"exp_{kind}{k}"


def _exp_stress_prefix(k):
    """Blocks the order-k stress needs (itself last), in the expansion's block order."""
    return tuple(_exp_name(b) for b in expansion.dependencies("stress", k))


for _k in range(expansion.MAX_ORDER + 1):
    _vel = tuple(_exp_name(b) for b in expansion.dependencies("velocity", _k))
    if _k == 0:
        _register(StageKey("velocity", 0), "velocity0", (_vel, 1, "order0"))
    elif _k == 1:
        # v⁰ and v¹ together (order 1 does not need v⁰)
        _register(StageKey("velocity", 1), "velocity1", (_vel, 2, "order1"))
    else:
        _register(StageKey("stress", _k), f"order{_k}", (_exp_stress_prefix(_k), 1, f"velocity{_k - 1}"))
        _register(StageKey("velocity", _k), f"velocity{_k}", (_vel, 1, f"order{_k}"))
    for _kind in equations.CHARACTERISTIC_KINDS:
        _register(StageKey("sizing_order", _k, _kind), f"sizing_order{_k}_{_kind}",
                  (_exp_stress_prefix(_k) + (f"exp_char_{_kind}{_k}",), 1, f"order{_k}"))
        _chars = tuple(f"exp_char_{_kind}{j}" for j in range(_k + 1))
        _register(StageKey("sizing_upto", _k, _kind), f"sizing_upto{_k}_{_kind}",
                  (_exp_stress_prefix(_k) + _chars, len(_chars), f"order{_k}"))

#: Every stage's name, in the order of registration.
STAGE_NAMES = tuple(_LAYOUT)
#: The one stage catalogue: :class:`StageKey` → stage name, one entry per stage of :data:`STAGE_NAMES`
#: (a bijection; read-only).
CATALOGUE: Mapping[StageKey, str] = MappingProxyType(_NAME_OF)
_KEY_OF = MappingProxyType({name: key for key, name in _NAME_OF.items()})


def stage_name(kind: str, order: int, characteristics: str | None = None, variant: str = "") -> str:
    """The name of the stage with key ``StageKey(kind, order, characteristics, variant)``.

    Raises
    ------
    ValueError
        No stage has that key (the message names the keys of that kind).
    """
    key = StageKey(kind, order, characteristics, variant)
    try:
        return CATALOGUE[key]
    except (KeyError, TypeError):
        if kind not in STAGE_KINDS:
            raise ValueError(f"kind must be one of {STAGE_KINDS}, got {kind!r}") from None
        known = ", ".join(f"({k.order}, {k.characteristics!r}, {k.variant!r})" for k in CATALOGUE if k.kind == kind)
        raise ValueError(f"no {kind!r} stage of order {order!r}, characteristics {characteristics!r}, "
                         f"variant {variant!r}; the {kind!r} stages have (order, characteristics, variant) "
                         f"among {known}") from None


def stage_key(name: str) -> StageKey:
    """The :class:`StageKey` of the stage called ``name`` (one of :data:`STAGE_NAMES`)."""
    try:
        return _KEY_OF[name]
    except (KeyError, TypeError):
        raise ValueError(f"stage must be one of {STAGE_NAMES}, got {name!r}") from None


def is_curves_stage(name: str) -> bool:
    """True for a stage of :data:`CURVE_KINDS` (its last block the characteristic curves), False for a
    stage of the fields (stress, velocity) or a trace."""
    return stage_key(name).kind in CURVE_KINDS


def _check_order(k) -> None:
    if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= expansion.MAX_ORDER:
        raise ValueError(f"order must be an integer in [0, {expansion.MAX_ORDER}], got {k!r}")


def _check_characteristics(kind) -> None:
    if kind not in equations.CHARACTERISTIC_KINDS:
        raise ValueError(f"characteristics must be one of {equations.CHARACTERISTIC_KINDS}, got {kind!r}")


def order_stage_name(kind: str, k: int) -> str:
    """Name of the order-k field stage: ``kind`` "stress" → "order{k}", "velocity" → "velocity{k}".

    (The velocities of order 0 and 1 together are "velocity1"; "velocity" is today's stage with
    the same fields, key ``StageKey("velocity", 1, None, "named")``.)
    """
    if kind not in ("stress", "velocity"):
        raise ValueError(f"kind must be 'stress' or 'velocity', got {kind!r}")
    _check_order(k)
    return stage_name(kind, k)


def sizing_order_stage_name(kind: str, k: int) -> str:
    """The characteristics of order k alone (r*_k free), the fields of order ≤ k known."""
    _check_order(k)
    _check_characteristics(kind)
    return stage_name("sizing_order", k, kind)


def sizing_upto_stage_name(kind: str, K: int) -> str:
    """The characteristics of orders 0..K with r*_0 … r*_K free, in one stage (one NLP); the
    fields are known from the chain up to "order{K}"."""
    _check_order(K)
    _check_characteristics(kind)
    return stage_name("sizing_upto", K, kind)


def sizing_stage_name(kind: str, orders: int = 1, monolithic: bool = True) -> str:
    """Name of the sizing stage for characteristics ``kind`` up to order ``orders`` (0 or 1), built
    from the blocks of orders 0 and 1 by name: every block unknown (``monolithic``) or only the curves."""
    _check_characteristics(kind)
    if orders not in (0, 1) or isinstance(orders, bool):
        raise ValueError(f"orders must be 0 or 1, got {orders!r}")
    return stage_name("sizing_upto", orders, kind, "monolithic" if monolithic else "named")


def trace_stage_name(kind: str, order: int, curve: str) -> str:
    """The stage that traces one characteristic (``curve`` "down" or "up") of order 0 or 1 for
    characteristics ``kind``, with the stresses it needs known."""
    _check_characteristics(kind)
    if order not in (0, 1) or isinstance(order, bool):
        raise ValueError(f"order must be 0 or 1, got {order!r}")
    if curve not in ("down", "up"):
        raise ValueError(f"curve must be 'down' or 'up', got {curve!r}")
    return stage_name("trace", order, kind, curve)


def _build(name: str) -> Stage:
    block_names, n_unknown_blocks, requires = _LAYOUT[name]
    blocks = _blocks()
    blocks.update({b: _expansion_block(b) for b in block_names if b.startswith("exp_")})
    states, slices, start = [], {}, 0
    for b in block_names:
        k = len(blocks[b]["states"])
        slices[b] = slice(start, start + k)
        states.extend(blocks[b]["states"])
        start += k
    unknown_blocks = block_names[len(block_names) - n_unknown_blocks:]
    free = tuple(f for b in unknown_blocks for f in blocks[b]["free"])
    n = len(states)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", N_PARAMETERS)
    x, xa, xb = ca.SX.sym("x", n), ca.SX.sym("xa", n), ca.SX.sym("xb", n)
    v = ca.SX.sym("v", len(free))
    theta = geometry.theta_of_s(s, p[THETA_W])

    def split(vec):
        return {b: vec[sl] for b, sl in slices.items()}

    # The equation Functions are called (not the expression builders): their
    # arguments here are expressions (θ(s), slices of x), not pure symbols.
    dx_ds = geometry.dtheta_ds(p[THETA_W]) * ca.vertcat(*[blocks[b]["rhs"](theta, split(x), p) for b in block_names])
    # Blocks repeat sub-expressions (the order-1 rhs needs the order-0 rhs, the slopes the stresses):
    # common-subexpression elimination makes every integrator step cheaper.
    dx_ds = ca.cse(dx_ds)
    bcs, offset = [], 0
    for b in unknown_blocks:
        nf = len(blocks[b]["free"])
        bcs.append(blocks[b]["bc"](split(xa), split(xb), p, v[offset:offset + nf]))
        offset += nf
    unknown = slice(slices[unknown_blocks[0]].start, n)
    curves = [b for b in block_names if "margins" in blocks[b]]
    margins = None
    if curves:
        # The curves share T⁰ and T¹: common-subexpression elimination halves the operations.
        margins = ca.Function(f"{name}_margins", [s, x, p],
                              [ca.cse(ca.vertcat(*[blocks[b]["margins"](theta, split(x), p) for b in curves]))],
                              ["s", "x", "p"], ["margins"])
    return Stage(
        name=name, states=tuple(states), unknown=unknown, free=free, requires=requires,
        rhs=ca.Function(f"{name}_rhs", [s, x, p], [dx_ds], ["s", "x", "p"], ["dx_ds"]),
        bc=ca.Function(f"{name}_bc", [xa, xb, p, v], [ca.vertcat(*bcs)], ["xa", "xb", "p", "v"], ["residual"]),
        margin_states=tuple(state for b in curves for state in blocks[b]["states"]), margins=margins,
    )


_CACHE: dict[str, Stage] = {}


def stage(name: str) -> Stage:
    """The stage called ``name`` (one of :data:`STAGE_NAMES`), built once."""
    if name not in STAGE_NAMES:
        raise ValueError(f"stage must be one of {STAGE_NAMES}, got {name!r}")
    if name not in _CACHE:
        _CACHE[name] = _build(name)
    return _CACHE[name]


def stages_for(last: str) -> tuple[str, ...]:
    """The chain of staged solves needed to reach ``last``, e.g. ('order0', 'order1')."""
    chain = []
    name = last
    while name is not None:
        chain.append(name)
        name = stage(name).requires
    return tuple(reversed(chain))


def initial_guess(st: Stage, s, p) -> tuple:
    """A stage's starting point from its boundary values alone (never from a solution).

    Parameters
    ----------
    st : Stage
    s : (m,) array, normalised angles of the nodes; p : (5,) parameter vector.

    Returns
    -------
    (values (n_unknown, m), free (n_free,)):  σ⁰ = 1, ψ⁰ linear between its wall values, v_r⁰
    uniform with unit inflow, the flux linear; the downstream characteristics at the insert's top
    (ln r_top), the upstream ones one e-fold below it, and r* = r_top / e; order-1 fields zero
    (their systems are linear).  Every method starts from this (the fast path's shooting unknowns,
    ``methods.fast.default_guess``, are its values at θ1: a test checks it).
    """
    s = np.asarray(s, dtype=float)
    names = st.states[st.unknown]
    values = np.zeros((len(names), s.size))
    for i, name in enumerate(names):
        if name == "sigma0":
            values[i] = 1.0
        elif name == "psi0":
            psi1, psi2 = equations.psi_wall(p[DELTA], p[MU_INSERT]), equations.psi_wall(p[DELTA], p[MU_HOPPER])
            values[i] = -psi1 + (psi1 + psi2) * s
        elif name == "v_r0":
            values[i] = -1.0 / geometry.dtheta_ds(p[THETA_W])  # unit inflow, uniform over the gap
        elif name == "flux0":
            values[i] = -s
        elif name.startswith("ln_r_down"):
            values[i] = math.log(r_top(p))
        elif name.startswith("ln_r_"):
            values[i] = math.log(r_top(p)) - 1.0
    return values, np.full(st.n_free, r_top(p) / math.e)
