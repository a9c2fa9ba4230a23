"""The linear blocks (every stress of order >= 1 and the velocities): one sweep with the sensitivities solves them exactly; the homogeneous ones sweep their tangents alone."""

from __future__ import annotations

import functools

import casadi as ca

from hoppercas.model.stages import N_PARAMETERS, is_curves_stage, stage, stage_key
from hoppercas.methods.fast.scheme import STAGES, TABLEAU_A, TABLEAU_B, TABLEAU_C
from hoppercas.methods.fast.columns import stack_rows
from hoppercas.methods.fast.unknowns import bc_functions, parametrisation
from hoppercas.methods.fast.newton import BLOCK_INPUTS, BLOCK_OUTPUTS, block_inputs

__all__ = []


def _rearrangeable(name: str) -> bool:
    """True for the blocks above order 1 (never in an order-0/1 solve): their generated code may be
    rearranged to the last bit (:func:`_shared_reciprocals`); the order-0/1 blocks' may not, so that
    orders 0 and 1 are the same numbers from every Function."""
    key = stage_key(name)
    return not is_curves_stage(name) and not (key.kind == "stress" and key.order <= 1)


def _shared_reciprocals(fn: ca.Function) -> ca.Function:
    """``fn`` (an SX Function) with every division by a value that divides more than once replaced by a
    product with its reciprocal, computed once: the same expressions to rounding (the reciprocal is
    0.5 · (2 / d), which is fl(1/d) exactly and which CasADi does not fold back into a division).
    The order-2 stress coefficients divide many times per step by far fewer distinct values (the counts:
    docs/performance.md)."""
    inputs = fn.sx_in()
    ops = [fn.instruction_id(k) for k in range(fn.n_instructions())]

    def replay(uses=None):
        work, producer, count, reciprocal = {}, {}, {}, {}
        outputs = [[None] * fn.nnz_out(i) for i in range(fn.n_out())]
        for k, op in enumerate(ops):
            if op == ca.OP_OUTPUT:
                i, nz = fn.instruction_output(k)
                outputs[i][nz] = work[fn.instruction_input(k)[0]]
                continue
            o = fn.instruction_output(k)[0]
            producer[o] = k
            if op == ca.OP_INPUT:
                i, nz = fn.instruction_input(k)
                work[o] = inputs[i].nz[nz]
            elif op == ca.OP_CONST:
                work[o] = ca.SX(fn.instruction_constant(k))
            else:
                slots = fn.instruction_input(k)
                args = [work[j] for j in slots]
                if op == ca.OP_DIV:
                    key = producer[slots[1]]
                    count[key] = count.get(key, 0) + 1
                    if uses is not None and uses[key] > 1:
                        if key not in reciprocal:
                            reciprocal[key] = 0.5 * (2 / args[1])
                        work[o] = args[0] * reciprocal[key]
                        continue
                work[o] = ca.SX.unary(op, args[0]) if len(args) == 1 else ca.SX.binary(op, args[0], args[1])
        return outputs, count

    _, uses = replay()
    outputs, _ = replay(uses)
    return ca.Function(fn.name(), inputs, [ca.SX(fn.sparsity_out(i), ca.vertcat(*o)) if o else ca.SX(fn.sparsity_out(i))
                                           for i, o in enumerate(outputs)], fn.name_in(), fn.name_out())


def _linear_coefficients(name: str, own: tuple, known: tuple):
    """The right-hand side of a linear block, A(θ) y + b(θ), at the 7 RK stages of one step, in SX:
    (s, h, p, K, pattern, [(A_i, b_i)]) with K the known blocks' stage values [len(known), 7] and
    pattern the union of the A_i's sparsity (their structural zeros — blocks of states that do not
    couple — are kept: only the nonzeros go into the parametric part)."""
    st = stage(name)
    n = len(own)
    s, h, p = ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", len(known), STAGES)
    y = ca.SX.sym("y", n)
    coefficients = []
    for i in range(STAGES):
        full = [ca.SX(0)] * st.n_states
        for row, j in enumerate(known):
            full[j] = K[row, i]
        for row, j in enumerate(own):
            full[j] = y[row]
        f = st.rhs(s + float(TABLEAU_C[i]) * h, ca.vertcat(*full), p)[list(own)]
        A = ca.jacobian(f, y)
        if ca.depends_on(A, y):
            raise RuntimeError(f"{name}: the right-hand side of {[st.states[j] for j in own]} is not linear in them")
        coefficients.append((A, ca.substitute(f, y, ca.SX.zeros(n))))
    pattern = coefficients[0][0].sparsity()
    for A, _ in coefficients[1:]:
        pattern = pattern + A.sparsity()
    return s, h, p, K, pattern, coefficients


@functools.lru_cache(maxsize=None)
def _affine_step(name: str, own: tuple, known: tuple, n_unknowns: int):
    """One RK6 step of a linear block and its tangents: (parametric, step) with step
    (x, S, q, s, h, K, p) → (x⁺, S⁺, stage values [n, 7], their tangents [7n, m], dx/ds [n],
    its tangent [n, m]).

    The right-hand side of a linear block is A(θ) x + b(θ) with A, b functions of the known
    blocks alone: they are the parametric part q (A = ∂f/∂x by AD, b = f at x = 0, at each RK
    stage), and the step is plain matrix-vector arithmetic in them — not the right-hand side's own
    expression tree, whose every node that touches x would be evaluated at every stage.
    """
    st = stage(name)
    n = len(own)
    s, h, p, K, pattern, coefficients = _linear_coefficients(name, own, known)
    nnz = pattern.nnz()
    q_exprs = ca.cse(ca.vertcat(*[ca.vertcat(*ca.project(A, pattern).nonzeros(), b) for A, b in coefficients]))
    q = ca.SX.sym("q", q_exprs.numel())
    size = nnz + n
    x, S = ca.SX.sym("x", n), ca.SX.sym("S", n, n_unknowns)
    values, tangents, rates, rate_tangents = [], [], [], []
    for i in range(STAGES):
        A = ca.SX(pattern, q[i * size:i * size + nnz])
        b = q[i * size + nnz:(i + 1) * size]
        X = x + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rates) if a), ca.SX.zeros(n))
        dX = S + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rate_tangents) if a), ca.SX.zeros(n, n_unknowns))
        values.append(X)
        tangents.append(dX)
        rates.append(ca.mtimes(A, X) + b)
        rate_tangents.append(ca.mtimes(A, dX))
    x_next = x + h * sum((float(c) * k for c, k in zip(TABLEAU_B, rates) if c), ca.SX.zeros(n))
    S_next = S + h * sum((float(c) * k for c, k in zip(TABLEAU_B, rate_tangents) if c), ca.SX.zeros(n, n_unknowns))
    tag = f"{name}_{'_'.join(st.states[i] for i in own)}"
    parametric = ca.Function(f"{tag}_affine_parametric", [s, h, K, p], [q_exprs])
    if _rearrangeable(name):
        parametric = _shared_reciprocals(parametric)
    step = ca.Function(f"{tag}_rk_affine", [x, S, q, s, h, K, p],
                       [x_next, S_next, ca.horzcat(*values), ca.vertcat(*tangents), rates[0], rate_tangents[0]])
    return parametric, step


@functools.lru_cache(maxsize=None)
def affine_block_solver(name: str, steps: int):
    """:func:`block_solver` for a block whose equations are linear in its own states (:func:`is_linear`):
    one sweep from u0 with the sensitivities, one linear solve, and the nodes, stage values and rates
    at the solution as u0's plus their sensitivities times the step — exact, as the RK6 map is affine."""
    st = stage(name)
    initial_values, rows = parametrisation(name)
    m, nk, nf = len(rows), st.unknown.start, st.n_free
    own = tuple(range(nk, st.n_states))
    known = tuple(range(nk))
    n = len(own)
    parametric, step = _affine_step(name, own, known, m)
    sweep = step.mapaccum(f"{step.name()}_N{steps}", steps, 2)
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = block_inputs(m, nk, steps)
    bc, bc_all = bc_functions(name, rows)
    x0, v, dx0, dv = initial_values(u, xa_known, p)
    q = parametric.map(steps)(s_grid, h_grid, K, P)
    X, S, V, dV, R, dR = sweep(x0, dx0, q, s_grid, h_grid, K, P)
    res, ja, jb, jv = bc(x0, X[:, -1], v, xa_known, xb_known, p)
    jac = ca.mtimes(ja, dx0) + ca.mtimes(jb, S[:, -m:]) + ca.mtimes(jv, dv)
    du = -ca.solve(jac, res)  # the step to the solution (exact: the residual is affine in u)
    u_new = u + du
    for i in range(m):  # columns of S, dV, dR: the m directions of each step, step after step
        X = X + S[:, i::m] * du[i]
        V = V + ca.reshape(dV[:, i::m] * du[i], n, STAGES * steps)
        R = R + dR[:, i::m] * du[i]
    x0_new = x0 + ca.mtimes(dx0, du)
    v_new = v + ca.mtimes(dv, du) if nf else v
    nodes = ca.horzcat(x0_new, X)
    res = bc_all(x0_new, nodes[:, -1], v_new, xa_known, xb_known, p)
    return ca.Function(f"{name}_affine_solve_N{steps}", [u, grid, K, xa_known, xb_known, p],
                       [u_new, res, nodes, V, ca.MX(1), R, v_new],
                       list(BLOCK_INPUTS), list(BLOCK_OUTPUTS))


def is_homogeneous(name: str) -> bool:
    """A linear block whose right-hand side has no inhomogeneous part (b ≡ 0, structurally) and whose
    initial values are linear in the shooting unknowns (x(θ1) = 0 at u = 0): the velocities.  Its RK6
    solution is then the tangents times u, and :func:`homogeneous_block_solver` sweeps the tangents
    alone, in their structural sparsity."""
    st = stage(name)
    nk = st.unknown.start
    initial_values, _ = parametrisation(name)
    u = ca.SX.sym("u", initial_values.size1_in(0))
    x0 = initial_values(u, ca.SX.sym("k", initial_values.size1_in(1)), ca.SX.sym("p", N_PARAMETERS))[0]
    x = ca.SX.sym("x", st.n_states)
    f = st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))[nk:]
    return (ca.substitute(f, x[nk:], ca.SX.zeros(st.n_unknown)).is_zero()
            and ca.substitute(x0, u, ca.SX.zeros(u.numel())).is_zero())


@functools.lru_cache(maxsize=None)
def _homogeneous_step(name: str, own: tuple, known: tuple, tangent_triplet: tuple):
    """:func:`_affine_step` for a homogeneous block (:func:`is_homogeneous`): (parametric, step) with step
    (S, q, s, h, K, p) → (S⁺, stage tangents [7 nnz], dx/ds's tangent [nnz]), S and its images held as
    the nonzeros of the pattern ``tangent_triplet`` (n, m, rows, columns: which states depend on which
    unknown), and q the nonzeros of A at the 7 stages (b is zero)."""
    st = stage(name)
    n, m, nz_rows, nz_cols = tangent_triplet
    tangent_pattern = ca.Sparsity.triplet(n, m, list(nz_rows), list(nz_cols))
    s, h, p, K, pattern, coefficients = _linear_coefficients(name, own, known)  # (b = 0: homogeneous)
    nnz = pattern.nnz()
    q_exprs = ca.cse(ca.vertcat(*[ca.vertcat(*ca.project(A, pattern).nonzeros()) for A, _ in coefficients]))
    q = ca.SX.sym("q", q_exprs.numel())
    S_nz = ca.SX.sym("S", tangent_pattern.nnz())
    S = ca.SX(tangent_pattern, S_nz)

    def held(M):
        return ca.vertcat(*ca.project(M, tangent_pattern).nonzeros())

    tangents, rate_tangents = [], []
    for i in range(STAGES):
        A = ca.SX(pattern, q[i * nnz:(i + 1) * nnz])
        dX = S + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rate_tangents) if a), ca.SX(n, m))
        tangents.append(dX)
        rate_tangents.append(ca.mtimes(A, dX))
    S_next = S + h * sum((float(c) * k for c, k in zip(TABLEAU_B, rate_tangents) if c), ca.SX(n, m))
    tag = f"{name}_{'_'.join(st.states[i] for i in own)}"
    parametric = ca.Function(f"{tag}_homogeneous_parametric", [s, h, K, p], [q_exprs])
    if _rearrangeable(name):
        parametric = _shared_reciprocals(parametric)
    step = ca.Function(f"{tag}_rk_homogeneous", [S_nz, q, s, h, K, p],
                       [held(S_next), ca.vertcat(*[held(t) for t in tangents]), held(rate_tangents[0])])
    return parametric, step


@functools.lru_cache(maxsize=None)
def homogeneous_block_solver(name: str, steps: int):
    """:func:`affine_block_solver` for a homogeneous block (:func:`is_homogeneous`): one sweep of the
    tangents alone (in their structural sparsity), the solution their combination with u — the same
    numbers as the affine solver's from u0 = 0 (its nominal sweep is zero there), in half the work."""
    st = stage(name)
    initial_values, rows = parametrisation(name)
    m, nk, nf = len(rows), st.unknown.start, st.n_free
    own = tuple(range(nk, st.n_states))
    n = len(own)
    # Which states depend on which unknown: the initial values' pattern, closed under A's.
    x = ca.SX.sym("x", st.n_states)
    coupling = ca.jacobian(st.rhs(ca.SX.sym("s"), x, ca.SX.sym("p", N_PARAMETERS))[nk:], x[nk:]).sparsity()
    u_sym = ca.SX.sym("u", m)
    tangent = ca.jacobian(initial_values(u_sym, ca.SX.sym("k", nk), ca.SX.sym("p", N_PARAMETERS))[0], u_sym).sparsity()
    while True:
        grown = tangent + ca.mtimes(ca.DM(coupling, 1), ca.DM(tangent, 1)).sparsity()
        if grown.nnz() == tangent.nnz():
            break
        tangent = grown
    nz_rows, nz_cols = tangent.get_triplet()
    parametric, step = _homogeneous_step(name, own, tuple(range(nk)), (n, m, tuple(nz_rows), tuple(nz_cols)))
    sweep = step.mapaccum(f"{step.name()}_N{steps}", steps, 1)
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = block_inputs(m, nk, steps)
    bc, bc_all = bc_functions(name, rows)
    x0, v, dx0, dv = initial_values(u, xa_known, p)
    q = parametric.map(steps)(s_grid, h_grid, K, P)
    S0 = ca.vertcat(*[dx0[r, c] for r, c in zip(nz_rows, nz_cols)])
    S, dV, dR = sweep(S0, q, s_grid, h_grid, K, P)

    # The solution at u: Σ_c (tangent column c) u[c], per step for the node, stage values and rate.
    nnz = len(nz_rows)
    w_s, T_s = ca.SX.sym("u", m), ca.SX.sym("T", nnz, STAGES + 2)
    combination = ca.mtimes(ca.SX(ca.Sparsity.triplet(n, nnz, list(nz_rows), list(range(nnz))),
                                  ca.vertcat(*[w_s[c] for c in nz_cols])), T_s)
    combine = ca.Function(f"{name}_homogeneous_combination", [w_s, T_s], [combination]).map(steps)
    S_end = ca.MX(tangent, S[:, -1])
    x_end = ca.Function(f"{name}_homogeneous_end", [w_s, T_s[:, 0]], [combination[:, 0]])
    res, ja, jb, jv = bc(x0, x_end(u, S[:, -1]), v, xa_known, xb_known, p)
    jac = ca.mtimes(ja, dx0) + ca.mtimes(jb, ca.densify(S_end)) + ca.mtimes(jv, dv)
    du = -ca.solve(jac, res)
    u_new = u + du
    # per step: the node after it, its 7 stage values and its first stage's rate
    held = stack_rows(S, dV, dR)  # (nnz (1 + 7 + 1)) × steps
    XVR = combine(u_new, ca.reshape(held, nnz, (STAGES + 2) * steps))
    XVR = ca.reshape(XVR, n * (STAGES + 2), steps)
    X = XVR[:n, :]
    V = ca.reshape(XVR[n:n * (STAGES + 1), :], n, STAGES * steps)
    R = XVR[n * (STAGES + 1):, :]
    x0_new = x0 + ca.mtimes(dx0, du)
    v_new = v + ca.mtimes(dv, du) if nf else v
    nodes = ca.horzcat(x0_new, X)
    res = bc_all(x0_new, nodes[:, -1], v_new, xa_known, xb_known, p)
    return ca.Function(f"{name}_homogeneous_solve_N{steps}", [u, grid, K, xa_known, xb_known, p],
                       [u_new, res, nodes, V, ca.MX(1), R, v_new],
                       list(BLOCK_INPUTS), list(BLOCK_OUTPUTS))
