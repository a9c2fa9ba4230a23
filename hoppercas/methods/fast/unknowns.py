"""What each block iterates on: the shooting unknowns derived from its boundary rows, whether it is linear, its Newton limits, the chain of blocks of an order, and the start from the boundary values alone."""

from __future__ import annotations

import functools

import casadi as ca

from hoppercas.model import geometry
from hoppercas.model.equations import A_SCALE, THETA_W
from hoppercas.model.stages import (N_PARAMETERS, is_curves_stage, sizing_order_stage_name, sizing_stage_name, stage,
                                     stage_key, stages_for)
from hoppercas.methods.fast.settings import MAX_ITERATIONS

__all__ = ["shooting_unknowns", "is_linear", "default_guess"]


#: The shooting unknowns of each block: the initial values Newton iterates on.  Every other
#: initial value and free scalar follows from the block's boundary conditions at θ1, each of
#: which is affine in one of them (ψ⁰(θ1) = −ψ_w; ln r_down(θ1) = ln r_top; r* = exp(ln r_up(θ1))),
#: so Newton solves only the conditions at θ2 — the paper's shooting formulation.  σ⁰(θ1) > 0 is
#: iterated on as its logarithm.  Order 1 keeps both initial values unknown: solving its θ1
#: condition for z(θ1) divides by 1 + μ sin 2ψ⁰(θ1)/sin δ, which vanishes where ψ_w = 45°.
#: At order 2 (docs/expansion.md, "The fast path at order 2"): the velocities of orders 0 and 1
#: start from v_r⁰(θ1), v_r¹(θ1) (flux⁰(θ1) = 0 and v_θ¹(θ1) = 0 fix the others), the order-2 stress
#: keeps both (w₂, z₂)(θ1) for the reason order 1 does, and the order-2 curves iterate on
#: ln r_up2(θ1) = ln r*₂ (the downstream curve from the top is an initial-value problem).
_LOGARITHMIC = ("sigma0",)


@functools.lru_cache(maxsize=None)
def shooting_unknowns(name: str) -> tuple:
    """The shooting unknowns of a stage's block, derived from its boundary rows at θ1: every state of
    the block that no θ1 row fixes alone.  A row fixes a state alone where it involves that one state
    of the block and no free scalar, affinely with a coefficient free of the block's states
    (ψ⁰(θ1) = −ψ_w, flux⁰(θ1) = 0, v_θ^k(θ1) = 0, ln r_down(θ1) = ln r_top).  So σ⁰(θ1) (no row),
    both (w_k, z_k)(θ1) (their friction row couples them, and solving it for one divides by
    1 + μ sin 2ψ⁰(θ1)/sin δ, which vanishes where ψ_w = 45°), v_r^k(θ1) and ln r_up(θ1) (its row
    also holds the free r*) are iterated on: the paper's shooting formulation."""
    st = stage(name)
    n, nk, nf = st.n_unknown, st.unknown.start, st.n_free
    xa, xb, v = ca.SX.sym("xa", n), ca.SX.sym("xb", n), ca.SX.sym("v", nf)
    r = st.bc(ca.vertcat(ca.SX.sym("xa_known", nk), xa), ca.vertcat(ca.SX.sym("xb_known", nk), xb),
              ca.SX.sym("p", N_PARAMETERS), v)
    fixed = set()
    for row in range(r.numel()):
        expr = r[row]
        if ca.depends_on(expr, xb) or (nf and ca.depends_on(expr, v)):
            continue
        involved = [i for i in range(n) if ca.depends_on(expr, xa[i])]
        if len(involved) == 1 and not ca.depends_on(ca.jacobian(expr, xa), xa):
            fixed.add(involved[0])
    return tuple(state for i, state in enumerate(st.states[st.unknown]) if i not in fixed)


@functools.lru_cache(maxsize=None)
def is_linear(name: str) -> bool:
    """True where the block's right-hand side is affine in its own states (one Newton step solves it):
    every stress block of order k >= 1 and every velocity block; not σ⁰, ψ⁰ nor the curves."""
    st = stage(name)
    x = ca.SX.sym("x", st.n_states)
    f = st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))[st.unknown.start:]
    own = x[st.unknown.start:]
    return not is_curves_stage(name) and not ca.depends_on(ca.jacobian(f, own), own)


def _block_key(name):
    """The role of a nonlinear stage in MAX_ITERATIONS: "order0", "sizing" (the order-0/1 curves) or
    "sizing_order" (the curves of one order k >= 2, either kind)."""
    kind = stage_key(name).kind
    return {"sizing_order": "sizing_order", "sizing_upto": "sizing"}.get(kind, name)


def iteration_limit(name: str, limits: str) -> int:
    """Newton iterations allowed to stage ``name`` under ``limits`` ("fine", "coarse", "homotopy")."""
    return 1 if is_linear(name) else MAX_ITERATIONS[limits][_block_key(name)]


def stage_chain(kind: str, order: int = 1) -> tuple:
    """The stages solved block by block: order0, order1, sizing_<kind> (order 1); order0, order1,
    velocity1, order2, sizing_order2_<kind> (order 2: the order-2 curves alone)."""
    if order == 1:
        return stages_for(sizing_stage_name(kind, 1, monolithic=False))
    return stages_for(sizing_order_stage_name(kind, order))


def parametrisation(name: str) -> tuple:
    """(u, xa_known, p) → (x(θ1) of the block, free scalars v, dx(θ1)/du, dv/du) for the shooting unknowns u.

    Also returns the indices of the boundary residual rows left to Newton (those at θ2, and any
    at θ1 not used to fix an initial value).
    """
    st = stage(name)
    n, nk, nf = st.n_unknown, st.unknown.start, st.n_free
    block_states = st.states[st.unknown]
    chosen = shooting_unknowns(name)
    u = ca.SX.sym("u", len(chosen))
    xa, xb, v = ca.SX.sym("xa", n), ca.SX.sym("xb", n), ca.SX.sym("v", nf)
    xa_known, xb_known, p = ca.SX.sym("xa_known", nk), ca.SX.sym("xb_known", nk), ca.SX.sym("p", N_PARAMETERS)
    r = st.bc(ca.vertcat(xa_known, xa), ca.vertcat(xb_known, xb), p, v)
    value = {}  # variable (an entry of xa or v, by key) → expression in u, xa_known, p
    for i, state in enumerate(chosen):
        value[("x", block_states.index(state))] = ca.exp(u[i]) if state in _LOGARITHMIC else u[i]
    symbols = {("x", i): xa[i] for i in range(n)} | {("v", i): v[i] for i in range(nf)}
    equations_left = []
    for row in range(r.numel()):
        expr = r[row]
        if ca.depends_on(expr, xb):
            equations_left.append(row)
            continue
        open_vars = [key for key, sym in symbols.items() if key not in value and ca.depends_on(expr, sym)]
        if not open_vars:
            equations_left.append(row)
            continue
        if len(open_vars) > 1:
            raise RuntimeError(f"{name}: boundary row {row} at theta1 involves {open_vars}: cannot fix one from it")
        key = open_vars[0]
        coefficient = ca.jacobian(expr, symbols[key])
        if ca.depends_on(coefficient, symbols[key]):
            raise RuntimeError(f"{name}: boundary row {row} at theta1 is not affine in {key}")
        value[key] = -ca.substitute(expr, symbols[key], 0) / coefficient
    missing = [key for key in symbols if key not in value]
    if missing or len(equations_left) != len(chosen):
        raise RuntimeError(f"{name}: shooting unknowns {chosen} leave {missing} undetermined and "
                           f"{len(equations_left)} equations for {len(chosen)} unknowns")
    # Substitute until the expressions are in u, xa_known, p only (a row may use a fixed value).
    keys = list(symbols)
    exprs = ca.vertcat(*[value[k] for k in keys])
    for _ in range(len(keys)):
        exprs = ca.substitute(exprs, ca.vertcat(*[symbols[k] for k in keys]), exprs)
    x0 = ca.vertcat(*[exprs[keys.index(("x", i))] for i in range(n)])
    v0 = ca.vertcat(*[exprs[keys.index(("v", i))] for i in range(nf)]) if nf else ca.SX(0, 1)
    fn = ca.Function(f"{name}_initial_values", [u, xa_known, p],
                     [x0, v0, ca.jacobian(x0, u), ca.jacobian(v0, u) if nf else ca.SX(0, len(chosen))])
    return fn, tuple(equations_left)


def split_unknowns(name: str, initial_values) -> tuple:
    """The stage's unknown block as (states fixed at θ1, states that depend on the shooting unknowns).

    A state whose initial value does not depend on the unknowns, and whose equation does not
    involve the states that do (the downstream curves: they start at the insert's top), is an
    initial-value problem: it is integrated once, outside Newton's iterations.
    """
    st = stage(name)
    block = tuple(range(st.unknown.start, st.n_states))
    u = ca.SX.sym("u", initial_values.size1_in(0))
    x0 = initial_values(u, ca.SX.sym("k", initial_values.size1_in(1)), ca.SX.sym("p", N_PARAMETERS))[0]
    shot = [j for row, j in enumerate(block) if ca.depends_on(x0[row], u)]
    fixed = [j for j in block if j not in shot]
    x = ca.SX.sym("x", st.n_states)
    rates = st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))
    if any(ca.depends_on(rates[j], x[k]) for j in fixed for k in shot):
        return (), block
    return tuple(fixed), tuple(shot)


def bc_functions(name: str, rows: tuple):
    """The boundary conditions of a stage's block, in SX: (bc, bc_all) with
    bc: (xa, xb, v, xa_known, xb_known, p) → (the ``rows`` left to Newton, their Jacobians in xa, xb, v)
    and bc_all: the same arguments → every boundary row (the caller's convergence check)."""
    st = stage(name)
    nk, n, nf = st.unknown.start, st.n_states - st.unknown.start, st.n_free
    sa, sb = ca.SX.sym("xa", n), ca.SX.sym("xb", n)
    ska, skb = ca.SX.sym("xa_known", nk), ca.SX.sym("xb_known", nk)
    sv, sp = ca.SX.sym("v", nf), ca.SX.sym("p", N_PARAMETERS)
    r_all = st.bc(ca.vertcat(ska, sa), ca.vertcat(skb, sb), sp, sv)
    r = r_all[list(rows)]
    bc = ca.Function(f"{name}_bc_jac", [sa, sb, sv, ska, skb, sp],
                     [r, ca.jacobian(r, sa), ca.jacobian(r, sb), ca.jacobian(r, sv)])
    return bc, ca.Function(f"{name}_bc", [sa, sb, sv, ska, skb, sp], [r_all])


def chain_unknown_names(chain):
    return tuple(("ln_" if state in _LOGARITHMIC else "") + f"{state}_theta1"
                 for name in chain for state in shooting_unknowns(name))


def default_guess(p):
    """The shooting unknowns' start from the boundary values alone, for p (floats or CasADi).

    σ⁰(θ1) = 1 (ρ g a units); order 1 zero (linear: any start); the upstream curves of both
    orders from one e-fold below the insert's top.
    """
    ln_top = ca.log(geometry.r_top(p[THETA_W], p[A_SCALE]))
    return ca.vertcat(0, 0, 0, ln_top - 1, ln_top - 1)


def default_unknowns(chain: tuple, p):
    """The shooting unknowns of ``chain`` from the boundary values alone (:func:`default_guess`, for any
    chain): ln σ⁰(θ1) = 0, the linear blocks' zero (one step solves them from any start), every
    upstream curve from one e-fold below the insert's top."""
    ln_top = ca.log(geometry.r_top(p[THETA_W], p[A_SCALE]))
    return ca.vertcat(*[ln_top - 1 if state.startswith("ln_r_up") else 0
                        for name in chain for state in shooting_unknowns(name)])
