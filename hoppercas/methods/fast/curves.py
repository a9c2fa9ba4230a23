"""The blocks of characteristics (either family, any order): the downstream curve as an initial-value problem, Newton on the upstream one, their admissibility margins at every RK stage."""

from __future__ import annotations

import functools

import casadi as ca

from hoppercas.model.stages import N_PARAMETERS, stage
from hoppercas.tolerances import TOLERANCES
from hoppercas.methods.fast.settings import MAX_STEP, REFINE_STEP
from hoppercas.methods.fast.scheme import STAGES, TABLEAU_A, TABLEAU_B, TABLEAU_C
from hoppercas.methods.fast.unknowns import bc_functions, parametrisation, split_unknowns
from hoppercas.methods.fast.newton import BLOCK_INPUTS, BLOCK_OUTPUTS, block_inputs, newton_iterations

__all__ = []


@functools.lru_cache(maxsize=None)
def _curve_steps(name: str, fixed: tuple, shot: tuple, n_unknowns: int, margins: bool):
    """The RK6 steps of a curves stage split into the downstream curve (``fixed``, an initial-value
    problem) and the upstream one (``shot``), with ONE parametric part for both: what depends on the
    fields alone (the truncated stress T⁰ + r T¹ + r² T² needs T^k at every stage) is computed once,
    not once per curve.  With ``margins`` the nominal steps also return the curves' admissibility
    margins at their RK stages (the slopes and the margins share nearly everything).

    Returns (parametric (s, h, K, p) → q, ivp (x, q, s, h, K, p) → (x⁺, stage values, dx/ds[, margins]),
    nominal (the same for ``shot``), sensitivity (x, S, q, s, h, K, p) → (x⁺, S⁺)).
    """
    st = stage(name)
    nk = st.unknown.start
    s, h, p = ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", nk, STAGES)  # the fields at the RK stages: the curves do not couple
    m_rows = {j: st.margin_states.index(st.states[j]) for j in fixed + shot}

    def full(i, y, rows):
        states = [K[j, i] for j in range(nk)] + [ca.SX(0)] * (st.n_states - nk)
        for row, j in enumerate(rows):
            states[j] = y[row]
        return ca.vertcat(*states)

    def rk(x, rows):
        n = len(rows)
        values, rates, margin_values = [], [], []
        for i in range(STAGES):
            X = x + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rates) if a), ca.SX.zeros(n))
            values.append(X)
            state = full(i, X, rows)
            rates.append(st.rhs(s + float(TABLEAU_C[i]) * h, state, p)[list(rows)])
            if margins:
                margin_values.append(st.margins(s + float(TABLEAU_C[i]) * h, state, p)[[m_rows[j] for j in rows]])
        x_next = x + h * sum((float(b) * k for b, k in zip(TABLEAU_B, rates) if b), ca.SX.zeros(n))
        return x_next, ca.horzcat(*values), rates[0], (ca.horzcat(*margin_values) if margins else None)

    xd, xu = ca.SX.sym("x", len(fixed)), ca.SX.sym("x", len(shot))
    S = ca.SX.sym("S", len(shot), n_unknowns)
    ivp_out = [o for o in rk(xd, fixed) if o is not None]
    nominal_out = [o for o in rk(xu, shot) if o is not None]
    sens_out = [nominal_out[0], ca.jtimes(nominal_out[0], xu, S)]
    groups = (ivp_out, nominal_out, sens_out)
    everything = ca.cse(ca.vertcat(*[ca.vec(o) for group in groups for o in group]))
    flat, q, q_exprs = ca.extract_parametric(everything, ca.vertcat(s, h, ca.vec(K), p))
    q = ca.vertcat(*q) if q else ca.SX(0, 1)
    split, offset = [], 0
    for group in groups:
        parts = []
        for o in group:
            parts.append(ca.reshape(flat[offset:offset + o.numel()], o.shape))
            offset += o.numel()
        split.append(parts)
    tag = f"{name}_curves{'_m' if margins else ''}"
    parametric = ca.Function(f"{tag}_parametric", [s, h, K, p], [ca.cse(ca.vertcat(*q_exprs))])
    ivp = ca.Function(f"{tag}_rk_ivp", [xd, q, s, h, K, p], split[0])
    nominal = ca.Function(f"{tag}_rk", [xu, q, s, h, K, p], split[1])
    sensitivity = ca.Function(f"{tag}_rk_sens", [xu, S, q, s, h, K, p], split[2])
    return parametric, ivp, nominal, sensitivity


@functools.lru_cache(maxsize=None)
def _curve_refine_step(name: str, fixed: tuple, shot: tuple):
    """One RK6 step of the downstream curves (``fixed``, from the top: no unknown) and of the upstream
    curve (``shot``, one state, one unknown) with the tangents of all the latter gives, in one step, so
    that the two latency-bound chains (an exp, a square root and a division per stage each) overlap:
    (x_fixed, x, S, s, h, K, p) → (x_fixed⁺, its stage values [n_fixed, 7], its dx/ds, its margins
    [n_fixed, 7]; x⁺, S⁺, stage values [1, 7], their tangents, dx/ds, its tangent, the margins at the
    stages [1, 7], their tangents)."""
    st = stage(name)
    nk = st.unknown.start
    if len(shot) != 1:
        raise RuntimeError(f"{name}: the refining solve is for one upstream curve")
    s, h, p = ca.SX.sym("s"), ca.SX.sym("h"), ca.SX.sym("p", N_PARAMETERS)
    K = ca.SX.sym("K", nk, STAGES)
    xf, x, S = ca.SX.sym("x_fixed", len(fixed)), ca.SX.sym("x"), ca.SX.sym("S")
    m_rows = [st.margin_states.index(st.states[j]) for j in fixed + shot]

    def full(i, y):
        states = [K[j, i] for j in range(nk)] + [ca.SX(0)] * (st.n_states - nk)
        for row, j in enumerate(fixed + shot):
            states[j] = y[row]
        return ca.vertcat(*states)

    y = ca.vertcat(xf, x)
    n = y.numel()
    values, rates, margins = [], [], []
    for i in range(STAGES):
        Y = y + h * sum((float(a) * k for a, k in zip(TABLEAU_A[i], rates) if a), ca.SX.zeros(n))
        values.append(Y)
        theta_s = s + float(TABLEAU_C[i]) * h
        rates.append(st.rhs(theta_s, full(i, Y), p)[list(fixed + shot)])
        margins.append(st.margins(theta_s, full(i, Y), p)[m_rows])
    y_next = y + h * sum((float(b) * k for b, k in zip(TABLEAU_B, rates) if b), ca.SX.zeros(n))
    V, M = ca.horzcat(*values), ca.horzcat(*margins)
    nf = len(fixed)
    # The upstream rows and their tangents along S (the downstream rows do not depend on x).
    upstream = ca.vertcat(y_next[nf], V[nf, :].T, rates[0][nf], M[nf, :].T)
    both = ca.cse(ca.vertcat(y_next[:nf], ca.vec(V[:nf, :]), rates[0][:nf], ca.vec(M[:nf, :]),
                             upstream, ca.jtimes(upstream, x, S)))
    parts, offset = [], 0
    for size in (nf, nf * STAGES, nf, nf * STAGES):
        parts.append(both[offset:offset + size])
        offset += size
    xfn, Vf, Rf, Mf = parts[0], ca.reshape(parts[1], nf, STAGES), parts[2], ca.reshape(parts[3], nf, STAGES)
    m = upstream.numel()
    tail = []
    for base in (offset, offset + m):
        tail.append((both[base], both[base + 1:base + 1 + STAGES].T, both[base + 1 + STAGES],
                     both[base + 2 + STAGES:base + m].T))
    (xn, Vu, Ru, Mu), (dxn, dVu, dRu, dMu) = tail
    return ca.Function(f"{name}_curves_refine_rk", [xf, x, S, s, h, K, p],
                       [xfn, Vf, Rf, Mf, xn, dxn, Vu, dVu, Ru, dRu, Mu, dMu])


@functools.lru_cache(maxsize=None)
def curves_block_solver(name: str, steps: int, max_iterations: int, margins: bool, refine: bool = False):
    """The solve of a curves block (either family, any order: one shared parametric part,
    :func:`_curve_steps`), the outputs of :func:`block_solver`; with ``margins`` an eighth, the
    curves' margins at every RK stage [n_curves, 7 steps] (margin_states order), and Newton on the
    upstream curves is not run where a downstream one is already inadmissible.  ``refine`` (with
    ``margins``; u0 the half-step solution): see :data:`REFINE_STEP`; the downstream curves then come
    from the same sweep (:func:`_curve_refine_step`)."""
    st = stage(name)
    initial_values, rows = parametrisation(name)
    fixed, shot = split_unknowns(name, initial_values)
    m, nk = len(rows), st.unknown.start
    parametric, ivp, nominal, sensitivity = _curve_steps(name, fixed, shot, m, margins)
    u, grid, s_grid, h_grid, K, xa_known, xb_known, p, P = block_inputs(m, nk, steps)
    block = tuple(range(nk, st.n_states))
    local = {j: i for i, j in enumerate(block)}

    def rows_of(matrix, indices):
        return matrix[[local[j] for j in indices], :]

    def assemble(fixed_part, shot_part):
        parts = {j: fixed_part[i, :] for i, j in enumerate(fixed)} | {j: shot_part[i, :] for i, j in enumerate(shot)}
        return ca.vertcat(*[parts[j] for j in block])

    if refine and (not margins or m != 1):
        raise RuntimeError(f"{name}: the refining solve needs the margins and one unknown")
    x0_all, v_all, dx0_all, dv_all = initial_values(u, xa_known, p)
    if refine:
        # The downstream curves and the upstream one with its tangent in one sweep (_curve_refine_step).
        step_r = _curve_refine_step(name, fixed, shot)
        X_fixed, V_fixed, R_fixed, M_fixed, Xr, Sr, Vr, dVr, Rr, dRr, Mr, dMr = step_r.mapaccum(
            f"{step_r.name()}_N{steps}", steps, [0, 1, 2], [0, 4, 5])(
            rows_of(x0_all, fixed), rows_of(x0_all, shot), rows_of(dx0_all, shot), s_grid, h_grid, K, P)
        ivp_out = (X_fixed, V_fixed, R_fixed, M_fixed)
    else:
        q = parametric.map(steps)(s_grid, h_grid, K, P)
        ivp_out = ivp.mapaccum(f"{ivp.name()}_N{steps}", steps, 1)(rows_of(x0_all, fixed), q, s_grid, h_grid, K, P)
        X_fixed, V_fixed, R_fixed = ivp_out[:3]
    nodes_fixed = ca.horzcat(rows_of(x0_all, fixed), X_fixed)
    xb_fixed = nodes_fixed[:, -1]
    sweep = sensitivity.mapaccum(f"{sensitivity.name()}_N{steps}", steps, 2)
    bc, bc_all = bc_functions(name, rows)

    u_s, q_s, g_s, K_s = (ca.MX.sym("u", m), ca.MX.sym("q", parametric.size1_out(0), steps),
                          ca.MX.sym("grid", 1, steps + 1), ca.MX.sym("K", nk, STAGES * steps))
    xa_s, xb_s, xbf_s, p_s = (ca.MX.sym("xa_known", nk), ca.MX.sym("xb_known", nk),
                              ca.MX.sym("xb_fixed", len(fixed)), ca.MX.sym("p", N_PARAMETERS))
    newton_in = [u_s, q_s, g_s, K_s, xa_s, xb_s, xbf_s, p_s]
    x0, v, dx0, dv = initial_values(u_s, xa_s, p_s)
    X, S = sweep(rows_of(x0, shot), rows_of(dx0, shot), q_s, g_s[:, :steps], g_s[:, 1:] - g_s[:, :steps], K_s,
                 ca.repmat(p_s, 1, steps))
    res, ja, jb, jv = bc(x0, assemble(xbf_s, X[:, -1]), v, xa_s, xb_s, p_s)
    jac = ca.mtimes(ja, dx0) + ca.mtimes(jb, assemble(ca.MX(len(fixed), m), S[:, -m:])) + ca.mtimes(jv, dv)
    du = ca.solve(jac, res)
    size = ca.mmax(ca.fabs(du))
    # Where the downstream curve (from the top, independent of u) is already inadmissible, the
    # criterion is undefined whatever u: Newton on the upstream curve is not run (BREAKDOWN).
    admissible = ca.mmin(ivp_out[3]) > TOLERANCES["margin"] if margins else None
    tag = f"{name}_curves_N{steps}{'_r' if refine else ''}"
    if not refine:
        it_u, count = newton_iterations(tag, newton_in, u_s - ca.fmin(1, MAX_STEP / size) * du, size,
                                         max_iterations, [u, q, grid, K, xa_known, xb_known, xb_fixed, p], admissible)
        x0, v, _, _ = initial_values(it_u, xa_known, p)
        shot_out = nominal.mapaccum(f"{nominal.name()}_N{steps}", steps, 1)(rows_of(x0, shot), q, s_grid, h_grid,
                                                                           K, P)
    else:
        adm_s = ca.MX.sym("admissible")
        sg_s, hg_s, P_s = g_s[:, :steps], g_s[:, 1:] - g_s[:, :steps], ca.repmat(p_s, 1, steps)
        # Newton as usual (the branch taken where the first step is large; its parametric part is
        # computed there only) ...
        it_s, count_s = newton_iterations(tag, newton_in, u_s - ca.fmin(1, MAX_STEP / size) * du, size,
                                           max_iterations, newton_in, adm_s > 0)
        x0s = initial_values(it_s, xa_s, p_s)[0]
        usual = ca.Function(f"{tag}_usual", newton_in + [adm_s], [it_s, count_s] + list(nominal.mapaccum(
            f"{nominal.name()}_N{steps}", steps, 1)(rows_of(x0s, shot), q_s, sg_s, hg_s, K_s, P_s))[:4])
        # ... else the first sweep plus its tangents times the step.
        res1, ja1, jb1, jv1 = bc(x0_all, assemble(xb_fixed, Xr[:, -1]), v_all, xa_known, xb_known, p)
        du1 = ca.solve(ca.mtimes(ja1, dx0_all) + ca.mtimes(jb1, assemble(ca.MX(len(fixed), m), Sr[:, -1]))
                       + ca.mtimes(jv1, dv_all), res1)
        linear = [u - du1, ca.MX(1), Xr - Sr * du1, Vr - dVr * du1, Rr - dRr * du1, Mr - dMr * du1]
        small = ca.logic_and(ca.mmax(ca.fabs(du1)) / ca.fmax(1, ca.mmax(ca.fabs(u))) <= REFINE_STEP, admissible)
        branch_in = [u_s, g_s, K_s, xa_s, xb_s, xbf_s, p_s, adm_s]
        prev = [ca.MX.sym(f"l{i}", o.sparsity()) for i, o in enumerate(linear)]
        keep = ca.Function(f"{tag}_keep", branch_in + prev, prev)
        q_r = parametric.map(steps)(sg_s, hg_s, K_s, P_s)
        redo = ca.Function(f"{tag}_redo", branch_in + prev,
                           usual(u_s, q_r, g_s, K_s, xa_s, xb_s, xbf_s, p_s, adm_s))
        it_u, count, *shot_out = ca.Function.conditional(f"{tag}_refine", [keep], redo)(
            ca.logic_not(small), u, grid, K, xa_known, xb_known, xb_fixed, p, admissible, *linear)
        x0, v, _, _ = initial_values(it_u, xa_known, p)
    X, values, rates = shot_out[:3]
    nodes = assemble(nodes_fixed, ca.horzcat(rows_of(x0, shot), X))
    res = bc_all(x0, nodes[:, -1], v, xa_known, xb_known, p)
    outputs = [it_u, res, nodes, assemble(V_fixed, values), count, assemble(R_fixed, rates), v]
    names = list(BLOCK_OUTPUTS)
    if margins:
        order = {j: row for j, row in zip(fixed + shot, [ivp_out[3][i, :] for i in range(len(fixed))]
                                           + [shot_out[3][i, :] for i in range(len(shot))])}
        outputs.append(ca.vertcat(*[order[st.states.index(state)] for state in st.margin_states]))
        names.append("margins")
    return ca.Function(f"{name}_curves_solve_N{steps}_it{max_iterations}{'_m' if margins else ''}{'_r' if refine else ''}",
                       [u, grid, K, xa_known, xb_known, p], outputs,
                       list(BLOCK_INPUTS), names)
