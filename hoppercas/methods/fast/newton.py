"""One nonlinear block (the order-0 stress) on RK6 steps: its steps and their sensitivities, and Newton on the conditions at θ2 as unrolled conditionals."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca

from hoppercas.model.equations import DELTA
from hoppercas.model.stages import N_PARAMETERS, stage
from hoppercas.methods.fast.columns import all_finite
from hoppercas.methods.fast.settings import MAX_STEP, SAFEGUARD_ORDER0, STEP_TOLERANCE
from hoppercas.methods.fast.scheme import STAGES, hoist_parametric, rk_stages
from hoppercas.methods.fast.unknowns import bc_functions, parametrisation, split_unknowns

__all__ = ["BLOCK_INPUTS", "BLOCK_OUTPUTS"]


@dataclass(frozen=True)
class _Block:
    name: str                 # the stage it belongs to
    own: tuple                # the stage's states integrated here (indices into Stage.states)
    known: tuple              # the states its equations need: RK stage values given as inputs
    parametric: ca.Function   # map: (s, h, K, p) → q, what the steps need that does not depend on x
    nominal: ca.Function      # mapaccum: (x, q, s, h, K, p) → (x after each step, stage values, dx/ds at each start)
    sensitivity: ca.Function  # mapaccum: (x, S, q, s, h, K, p) → (x, S after each step)


@functools.lru_cache(maxsize=None)
def _step(name: str, own: tuple, known: tuple, n_unknowns: int):
    """One RK6 step of the states ``own`` of stage ``name`` from s to s + h, the ``known`` ones'
    stage values as inputs: (parametric, nominal step, sensitivity step along ``n_unknowns``
    directions), built once so that every grid length shares the same generated code."""
    st = stage(name)
    n = len(own)
    x, s, h, p = ca.SX.sym("x", n), ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", len(known), STAGES)  # the known states at the RK stages of this step
    x_next, values, rates = rk_stages(st, own, known, x, s, h, K, p)
    k1 = rates[0]
    tag = f"{name}_{'_'.join(st.states[i] for i in own)}"
    # The derivative of the discrete step (not of the ODE): Newton then solves the RK equations
    # exactly.  Forward directional derivatives, or the Jacobian (its structural zeros) times S,
    # whichever takes fewer operations.
    S = ca.SX.sym("S", n, n_unknowns)
    tangent = min((ca.jtimes(x_next, x, S), ca.mtimes(ca.jacobian(x_next, x), S)),
                  key=lambda e: ca.Function("count", [x, S, s, h, K, p], [e]).n_instructions())
    parts, q, q_exprs = hoist_parametric([x_next, ca.horzcat(*values), k1, tangent], s, h, K, p)
    parametric = ca.Function(f"{tag}_parametric", [s, h, K, p], [q_exprs])
    step = ca.Function(f"{tag}_rk", [x, q, s, h, K, p], parts[:3])
    step_s = ca.Function(f"{tag}_rk_sens", [x, S, q, s, h, K, p], [parts[0], parts[3]])
    return parametric, step, step_s


def _block(name: str, steps: int, own: tuple, known: tuple, n_unknowns: int) -> _Block:
    """RK6 on ``steps`` steps (any grid) of the states ``own`` of stage ``name``.

    The equations of ``own`` must not involve states outside ``own`` and ``known``.
    """
    parametric, step, step_s = _step(name, own, known, n_unknowns)
    tag = step.name().removesuffix("_rk")
    return _Block(name=name, own=own, known=known, parametric=parametric.map(steps),
                  nominal=step.mapaccum(f"{tag}_rk_N{steps}", steps, 1),
                  sensitivity=step_s.mapaccum(f"{tag}_rk_sens_N{steps}", steps, 2))


def newton_iterations(tag: str, newton_in: list, u_new, size, max_iterations: int, args: list, allowed=None):
    """Up to ``max_iterations`` Newton steps as unrolled conditionals: (u, iterations run).

    ``newton_in`` are the step's symbols (the first the unknowns u), ``u_new`` and ``size`` (the
    step's max-norm relative to max(1, |u|)) expressions in them, ``args`` the values of
    ``newton_in`` but u.  Iteration i runs unless the previous step was already below
    STEP_TOLERANCE (or ``allowed`` is false: then none runs).
    """
    u_s = newton_in[0]
    step = ca.Function(f"{tag}_newton_step", newton_in, [u_new, size / ca.fmax(1, ca.mmax(ca.fabs(u_s)))])
    stay = ca.Function(f"{tag}_converged", newton_in, [u_s, ca.MX(0)])
    iterate = ca.Function.conditional(f"{tag}_newton_iteration", [stay], step)
    u, last, count = args[0], ca.MX(math.inf), ca.MX(0)
    for _ in range(max_iterations):
        go = last > STEP_TOLERANCE if allowed is None else ca.logic_and(last > STEP_TOLERANCE, allowed)
        u, last = iterate(go, u, *args[1:])
        count = count + go
    return u, count


def _principal_band(st, nodes, p):
    """1 where ψ⁰ stays inside the principal band |ψ⁰| < π/4 + δ/2 at every node (and every node is
    finite): between the stress singularities (3.20), where D = cos 2ψ⁰ + sin δ > 0.  A sweep that
    leaves the band has integrated through a singularity (its residual and Jacobian mean nothing)."""
    psi = nodes[st.states.index("psi0"), :]
    bound = ca.pi / 4 + p[DELTA] / 2
    return ca.logic_and(all_finite(nodes), ca.mmax(ca.fabs(psi)) < bound)


def _safeguarded_iterations(tag: str, newton_in: list, u_new, size, max_iterations: int, args: list, valid, du):
    """:func:`newton_iterations` for the order-0 stress, safeguarded against the stress singularity.

    Near Φ = δ the wall value ψ_w lies just inside the band of :func:`_principal_band`, and the
    residual ψ⁰(θ2) − ψ_w, a decreasing function of ln σ⁰(θ1), exists only above a critical σ⁰(θ1),
    below which the sweep reaches D = 0 before θ2; near that edge it behaves like a square root, and
    a full Newton step from above lands below it.  So: where the sweep at the iterate stays in the
    band, the usual (shortened) Newton step, and the iterate is remembered as the last valid one;
    where it does not, the iterate goes halfway back to the last valid one, or, with none yet, up
    by MAX_STEP (larger σ⁰(θ1) is the side where the sweep reaches θ2: docs/sizing.md, "Near Φ = δ").
    Where every sweep stays in the band the iterates are exactly those of :func:`newton_iterations`.
    Returns (u, iterations run)."""
    u_s = newton_in[0]
    uv_s, hv_s = ca.MX.sym("u_valid", u_s.sparsity()), ca.MX.sym("has_valid")
    ok = ca.logic_and(valid, all_finite(du))
    back = ca.if_else(hv_s > 0, (u_s + uv_s) / 2, u_s + MAX_STEP)
    u_next = ca.if_else(ok, u_new, back)
    step_size = ca.if_else(ok, size / ca.fmax(1, ca.mmax(ca.fabs(u_s))), math.inf)
    inputs = [u_s, uv_s, hv_s] + newton_in[1:]
    step = ca.Function(f"{tag}_safe_newton_step", inputs,
                       [u_next, ca.if_else(ok, u_s, uv_s), ca.fmax(hv_s, ok), step_size])
    stay = ca.Function(f"{tag}_safe_converged", inputs, [u_s, uv_s, hv_s, ca.MX(0)])
    iterate = ca.Function.conditional(f"{tag}_safe_newton_iteration", [stay], step)
    u, uv, hv, last, count = args[0], args[0], ca.MX(0), ca.MX(math.inf), ca.MX(0)
    for _ in range(max_iterations):
        go = last > STEP_TOLERANCE
        u, uv, hv, last = iterate(go, u, uv, hv, *args[1:])
        count = count + go
    return u, count


#: The input and output names of every block solver's Function (:func:`block_inputs`).
BLOCK_INPUTS = ("u0", "grid", "K", "xa_known", "xb_known", "p")


BLOCK_OUTPUTS = ("u", "residual", "nodes", "stages", "iterations", "rates_ds", "free")


def block_inputs(m: int, nk: int, steps: int) -> tuple:
    """The symbols of a block solver on ``steps`` steps, m unknowns, nk known states: (u, grid
    [1, steps + 1], its step starts s and lengths h [1, steps], K [nk, 7 steps], xa_known, xb_known,
    p, P = p repeated per step)."""
    u = ca.MX.sym("u", m)
    grid = ca.MX.sym("grid", 1, steps + 1)
    s_grid, h_grid = grid[:, :steps], grid[:, 1:] - grid[:, :steps]
    K = ca.MX.sym("K", nk, STAGES * steps)
    xa_known, xb_known = ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk)
    p = ca.MX.sym("p", N_PARAMETERS)
    return u, grid, s_grid, h_grid, K, xa_known, xb_known, p, ca.repmat(p, 1, steps)


@functools.lru_cache(maxsize=None)
def block_solver(name: str, steps: int, max_iterations: int):
    """The solve of a nonlinear block without an initial-value part (the order-0 stress) on a grid of
    ``steps`` RK6 steps, as a Function.

    (u0, grid [1, steps + 1], K, xa_known, xb_known, p) → (u, residual, nodes, stage values,
    iterations, dx/ds, free), where K, xa_known, xb_known hold the states before the block
    (stage order) and nodes, stage values and dx/ds the block's states in stage order.  Newton on
    the conditions at θ2 through the RK steps' sensitivities, each step shortened to MAX_STEP.
    """
    st = stage(name)
    initial_values, rows = parametrisation(name)
    fixed, shot = split_unknowns(name, initial_values)
    if fixed:
        raise RuntimeError(f"{name}: a block with an initial-value part is solved by curves_block_solver")
    m, nk = len(rows), st.unknown.start
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = block_inputs(m, nk, steps)
    shooting = _block(name, steps, shot, tuple(range(nk)), m)
    bc, bc_all = bc_functions(name, rows)

    # One Newton step on the conditions left (at θ2), through the RK steps' sensitivities.
    q = shooting.parametric(s_grid, h_grid, K, P)
    u_s, K_s = ca.MX.sym("u", m), ca.MX.sym("K", nk, STAGES * steps)
    q_s = ca.MX.sym("q", q.shape[0], q.shape[1])
    g_s = ca.MX.sym("grid", 1, steps + 1)
    xa_s, xb_s, p_s = ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk), ca.MX.sym("p", N_PARAMETERS)
    x0, v, dx0, dv = initial_values(u_s, xa_s, p_s)
    X, S = shooting.sensitivity(x0, dx0, q_s, g_s[:, :steps], g_s[:, 1:] - g_s[:, :steps], K_s,
                                ca.repmat(p_s, 1, steps))
    res, ja, jb, jv = bc(x0, X[:, -1], v, xa_s, xb_s, p_s)
    du = ca.solve(ca.mtimes(ja, dx0) + ca.mtimes(jb, S[:, -m:]) + ca.mtimes(jv, dv), res)
    size = ca.mmax(ca.fabs(du))
    newton_in = [u_s, q_s, g_s, K_s, xa_s, xb_s, p_s]
    newton_u = u_s - ca.fmin(1, MAX_STEP / size) * du
    if name == "order0" and SAFEGUARD_ORDER0:
        it_u, count = _safeguarded_iterations(f"{name}_N{steps}", newton_in, newton_u, size, max_iterations,
                                              [u, q, grid, K, xa_known, xb_known, p],
                                              _principal_band(st, ca.horzcat(x0, X), p_s), du)
    else:
        it_u, count = newton_iterations(f"{name}_N{steps}", newton_in, newton_u, size, max_iterations,
                                         [u, q, grid, K, xa_known, xb_known, p])
    x0, v, _, _ = initial_values(it_u, xa_known, p)
    X, values, rates = shooting.nominal(x0, q, s_grid, h_grid, K, P)
    nodes = ca.horzcat(x0, X)
    res = bc_all(x0, nodes[:, -1], v, xa_known, xb_known, p)
    return ca.Function(f"{name}_solve_N{steps}_it{max_iterations}", [u, grid, K, xa_known, xb_known, p],
                       [it_u, res, nodes, values, count, rates, v],
                       list(BLOCK_INPUTS), list(BLOCK_OUTPUTS))
