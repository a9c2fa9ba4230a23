"""A chain of blocks solved one after the other on one grid, each with the earlier blocks' RK stage values as inputs."""

from __future__ import annotations

import functools

import casadi as ca

from hoppercas.model.stages import N_PARAMETERS, is_curves_stage, stage
from hoppercas.methods.fast.scheme import STAGES
from hoppercas.methods.fast.columns import stack_rows
from hoppercas.methods.fast.unknowns import stage_chain, iteration_limit, is_linear, shooting_unknowns
from hoppercas.methods.fast.newton import BLOCK_INPUTS, block_solver
from hoppercas.methods.fast.linear import affine_block_solver, is_homogeneous, homogeneous_block_solver
from hoppercas.methods.fast.curves import curves_block_solver

__all__ = []


def _solver_of(name: str, steps: int, max_iterations: int, margins: bool = False, refine: bool = False):
    """The block solve of one stage (affine for the order-2 stress, the shared-parametric curve solver
    for the curves of every order, with their stage margins if ``margins``; ``refine``: from the
    half-step solution, :data:`REFINE_STEP`)."""
    if is_linear(name):
        return homogeneous_block_solver(name, steps) if is_homogeneous(name) else affine_block_solver(name, steps)
    if is_curves_stage(name):
        return curves_block_solver(name, steps, max_iterations, margins, refine)
    return block_solver(name, steps, max_iterations)


@functools.lru_cache(maxsize=None)
def chain_solve(kind: str, steps: int, limits: str, margins: bool = False) -> ca.Function:
    """One block-by-block solve of the order-1 chain on a grid of ``steps`` steps: (u0 (all blocks), grid, p) →
    (u, residual, iterations, nodes, stage values, dx/ds, r*[, the curves' margins at their RK stages])."""
    solve = chain_solve_from(kind, steps, limits, 1, 0, margins)
    u0, grid, p = ca.MX.sym("u0", solve.size1_in(0)), ca.MX.sym("grid", 1, steps + 1), ca.MX.sym("p", N_PARAMETERS)
    nothing = ca.MX(0, 1)
    out = solve(u0, grid, ca.MX(0, STAGES * steps), nothing, nothing, p)
    return ca.Function(f"{kind}_chain_N{steps}_{limits}{'_m' if margins else ''}", [u0, grid, p], out,
                       ["u0", "grid", "p"], solve.name_out())


@functools.lru_cache(maxsize=None)
def chain_solve_from(kind: str, steps: int, limits: str, order: int, first: int, margins: bool = False,
                      refine: bool = False) -> ca.Function:
    """The blocks ``stage_chain(kind, order)[first:]`` on a grid of ``steps`` steps, the blocks before them
    given: (u0 (those blocks), grid, K (the given blocks' RK stage values), xa_known, xb_known, p) →
    (u, residual, iterations, nodes, stage values, dx/ds, r*[, margins of the last block's curves at
    its RK stages]) of those blocks (``first = 0``: the whole chain, K empty); ``refine``: u0 is the
    half-step solution (:data:`REFINE_STEP`)."""
    chain = stage_chain(kind, order)
    nk = stage(chain[first]).unknown.start
    solvers = [_solver_of(name, steps, iteration_limit(name, limits), margins, refine) for name in chain[first:]]
    u0 = ca.MX.sym("u0", sum(len(shooting_unknowns(n)) for n in chain[first:]))
    p, grid = ca.MX.sym("p", N_PARAMETERS), ca.MX.sym("grid", 1, steps + 1)
    K0, xa0, xb0 = ca.MX.sym("K", nk, STAGES * steps), ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk)
    K, xa_known, xb_known = K0, xa0, xb0
    offset, outs = 0, {key: [] for key in ("u", "residual", "iterations", "nodes", "stages", "rates_ds")}
    for name, solver in zip(chain[first:], solvers):
        m = len(shooting_unknowns(name))
        u, res, nodes, values, count, rates, free, *stage_margins = solver(u0[offset:offset + m], grid, K, xa_known,
                                                                           xb_known, p)
        offset += m
        for key, value in zip(("u", "residual", "iterations", "nodes", "stages", "rates_ds"),
                              (u, res, count, nodes, values, rates)):
            outs[key].append(value)
        K = stack_rows(K, values)
        xa_known, xb_known = ca.vertcat(xa_known, nodes[:, 0]), ca.vertcat(xb_known, nodes[:, -1])
    return ca.Function(f"{kind}_chain_order{order}_from{first}_N{steps}_{limits}{'_m' if margins else ''}"
                       f"{'_r' if refine else ''}",
                       [u0, grid, K0, xa0, xb0, p],
                       [stack_rows(*outs[key]) for key in outs] + [free] + stage_margins,
                       list(BLOCK_INPUTS),
                       list(outs) + ["free"] + (["margins"] if margins else []))
