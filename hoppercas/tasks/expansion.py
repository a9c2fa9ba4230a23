"""Insert sizing and fields at every order of the expansion in r/a, and an error bar on W/R.

The expansion T = Σ r^(k+1) T^k, v = Σ r^(k−1) v^k is derived to any order by
:mod:`hoppercas.model.expansion`; its stages are solved in the chain
order0 → order1 → velocity1 → order2 → velocity2 → … (from order 2 on the stress
needs the velocities of the order below, so where the velocity equations are
singular, |ψ⁰| ≥ 45°, orders ≥ 2 are undefined).

:func:`size_by_order` sizes the insert with the characteristics of the stress
truncated at each order k = 0 … K (Johanson's criterion, as
:func:`hoppercas.tasks.sizing.size_insert` does for orders 0 and 1) and judges
the series: the corrections |W/R_k − W/R_{k−1}|, their ratios, and a verdict
(rule in :class:`ExpansionSizing`, argued in docs/expansion.md).
:func:`fields_by_order` returns the coefficients T^k, v^k on a θ grid.

Two methods: ``"shooting"`` (the reference: CVODES and Newton on each stage, one
Newton per order for the characteristics) and ``"nlp"`` (one multiple-shooting
NLP, IPOPT, with every field the order-K stress needs, the characteristics of all
orders and r*_0 … r*_K free).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas.model import equations, expansion, geometry
from hoppercas.model.parameters import Hopper, Material, parameter_vector, require_problem
from hoppercas.model.stages import (order_stage_name, sizing_order_stage_name, sizing_upto_stage_name, stage,
                                    stage_key, stages_for)
from hoppercas.ladder import EXPANSION_TRANSCRIPTION
from hoppercas.methods.transcription import MultipleShooting
from hoppercas.results import FieldSolution, OrderSizing, velocity_singularity
from hoppercas.status import Status, StatusResult
from hoppercas.tasks.characteristics import ADMISSIBLE_MARGIN, describe_breakdown, velocity_characteristics_undefined
from hoppercas.model.equations import A_SCALE, THETA_W

__all__ = ["ExpansionSizing", "size_by_order", "fields_by_order", "solve_fields", "METHODS", "VERDICTS",
           "DEFAULT_ORDER"]

METHODS = ("shooting", "nlp")
VERDICTS = ("converging", "not converging", "undefined")
DEFAULT_ORDER = 3
#: The NLP's transcription: CVODES on 10 intervals. The project's default (RK4, N = 30, expanded to
#: SX) builds the stage chain's NLPs far more slowly at K ≥ 2 than it solves them faster
#: (docs/performance.md, "The expansion's NLP").
#: Declared with the ladders (:data:`hoppercas.ladder.EXPANSION_LADDERS`).
NLP_TRANSCRIPTION = EXPANSION_TRANSCRIPTION
#: Newton iterations on (ln r_down, ln r_up)(θ1), r*_k per order (it converges in 3–6 where a solution exists).
NEWTON_MAX_ITER = 15
#: (reltol, abstol) of the loose CVODES tracer that finds where a downstream curve breaks down: loose on
#: purpose, since it only locates the breakdown (the answer's curves are the reference's, at
#: ``TOLERANCES["cvodes_rtol"]``).
TRACER_TOLERANCES = (1e-8, 1e-9)
#: Largest θ grid :func:`fields_by_order` accepts.
MAX_POINTS = 100001


def _status(name: str) -> Status:
    """The :class:`~hoppercas.status.Status` of a named outcome ("singular": an integration failure)."""
    return {"ok": Status.OK, "not_converged": Status.NOT_CONVERGED, "no_solution": Status.NO_SOLUTION,
            "singular": Status.NOT_CONVERGED, "breakdown": Status.BREAKDOWN,
            "recheck_failed": Status.RECHECK_FAILED}[name]


# ---------------------------------------------------------------------------
# Result
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ExpansionSizing(StatusResult):
    """Insert size by the stress truncated at each order k = 0 … K, and how the series behaves.

    Attributes
    ----------
    method : {"shooting", "nlp", "fast"}
    characteristics : {"stress", "velocity"}
    order : int
        K, the highest order asked for.
    status : Status
        OK every order 0 … K has a W/R; BREAKDOWN some order is undefined (``orders[k].status`` and
        ``reason`` say why; for the fast path, the first undefined order's status); otherwise the
        stress solve's status (NOT_CONVERGED, NO_SOLUTION).
    message : str
    material, hopper : Material, Hopper
    orders : tuple of OrderSizing, index = order
        r* (bottom edge of the insert on θ1), R, W, W/R = 2 r* sin θW / (a − r* sin θW), r_w (where
        the downstream curve from the top meets the hopper wall), the order's status and why it is
        undefined (:class:`~hoppercas.results.OrderSizing`).
    stress_term_ratio_by_order : tuple of (float or None)
        max over the gap of r_top^k |T^k| / |T^0| (|·| the Frobenius norm of the stress tensor,
        r_top = a / sin θW): the size of the order-k stress term relative to order 0 at the
        insert's top radius, where the downstream characteristic starts. Index 0 is 1.
    expansion_error_W_over_R : float or None
        The last correction |W/R_m − W/R_(m−1)|, m the highest order such that orders 0 … m are
        all defined (None if m < 1): the error bar of W/R_(m−1) (with K = 2, of the order-1
        value size_insert reports).
    correction_ratios : tuple of (float or None)
        ρ_k = |W/R_(k+1) − W/R_k| / |W/R_k − W/R_(k−1)| for k = 1 … K−1.
    verdict : {"converging", "not converging", "undefined"}
        "undefined": fewer than three consecutive orders 0, 1, 2 have a W/R. "converging": every
        order 0 … K has a W/R and every ratio ρ_k < 1 (each correction smaller than the one
        before). "not converging": otherwise — some ρ_k ≥ 1, or an order above 2 is undefined
        (the truncated construction broke down while the lower orders did not).
    diagnostics : dict

    Aliases (properties, the names and JSON keys before ``orders``): ``r_star_by_order``,
    ``r_wall_by_order``, ``W_over_R_by_order``, ``R_by_order``, ``W_by_order``, ``reasons_by_order``,
    ``statuses_by_order``: the tuple of that entry of every ``orders[k]``.
    """

    method: str
    characteristics: str
    order: int
    status: Status
    message: str
    material: Material
    hopper: Hopper
    orders: tuple
    stress_term_ratio_by_order: tuple
    expansion_error_W_over_R: float | None
    correction_ratios: tuple
    verdict: str
    diagnostics: dict = field(default_factory=dict, repr=False)
    answered_by: str = ""
    attempts: tuple = ()

    r_star_by_order = property(lambda self: tuple(o.r_star for o in self.orders), doc="r* per order")
    r_wall_by_order = property(lambda self: tuple(o.r_wall for o in self.orders), doc="r_w per order")
    W_over_R_by_order = property(lambda self: tuple(o.W_over_R for o in self.orders), doc="W/R per order")
    R_by_order = property(lambda self: tuple(o.R for o in self.orders),
                          doc="Insert base radius R = a − r* sin θW per order")
    W_by_order = property(lambda self: tuple(o.W for o in self.orders), doc="Horizontal gap W = 2 r* sin θW per order")
    reasons_by_order = property(lambda self: tuple(o.reason for o in self.orders),
                                doc="Why an order is undefined (None where it is defined)")
    statuses_by_order = property(lambda self: tuple(o.status for o in self.orders), doc="Each order's Status")

    @property
    def defined_order(self) -> int:
        """m: the highest order such that orders 0 … m all have a W/R (−1 if order 0 has none)."""
        return _defined_prefix(self.W_over_R_by_order)

    def as_dict(self) -> dict:
        """The JSON keys (``hoppercas size --order K --json``): ``orders`` (a list of
        :meth:`OrderSizing.as_dict`), and lists indexed by order, None = undefined."""
        return {
            "order": self.order, "method": self.method, "characteristics": self.characteristics,
            "status": int(self.status), "success": self.success, "message": self.message,
            "orders": [o.as_dict() for o in self.orders],
            "W_over_R_by_order": list(self.W_over_R_by_order), "r_star_by_order": list(self.r_star_by_order),
            "R_by_order": list(self.R_by_order), "W_by_order": list(self.W_by_order),
            "r_wall_by_order": list(self.r_wall_by_order), "reasons_by_order": list(self.reasons_by_order),
            "stress_term_ratio_by_order": list(self.stress_term_ratio_by_order),
            "expansion_error_W_over_R": self.expansion_error_W_over_R,
            "correction_ratios": list(self.correction_ratios), "expansion_verdict": self.verdict,
            "solve_time_s": self.diagnostics.get("solve_time_s"),
        }


def _defined_prefix(values) -> int:
    m = -1
    for v in values:
        if v is None:
            break
        m += 1
    return m


def judge_series(W_over_R, K):
    """(error bar, correction ratios, verdict) from W/R by order (the rule of :class:`ExpansionSizing`)."""
    m = _defined_prefix(W_over_R)
    error = abs(W_over_R[m] - W_over_R[m - 1]) if m >= 1 else None
    corrections = [abs(W_over_R[k] - W_over_R[k - 1]) if W_over_R[k] is not None and W_over_R[k - 1] is not None
                   else None for k in range(1, K + 1)]
    ratios = tuple(c1 / c0 if c0 is not None and c1 is not None and c0 > 0 else None
                   for c0, c1 in zip(corrections[:-1], corrections[1:]))
    if m < 2:
        verdict = "undefined"
    elif m == K and all(r is not None and r < 1 for r in ratios):
        verdict = "converging"
    else:
        verdict = "not converging"
    return error, ratios, verdict


# ---------------------------------------------------------------------------
# Fields of every order: the stage chain, by shooting or by the NLP
# ---------------------------------------------------------------------------

def _validate(material, hopper, order, method):
    require_problem(material, hopper)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 0 <= order <= expansion.MAX_ORDER:
        raise ValueError(f"order must be an integer in [0, {expansion.MAX_ORDER}], got {order!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return int(order)


def _shoot_chain(material, hopper, target, rtol=None, nodes=None):
    """The stages up to ``target`` by shooting: the existing order-0/1 search, then Newton per stage."""
    from hoppercas.methods import shooting

    rtol = shooting.DEFAULT_RTOL if rtol is None else rtol
    nodes = shooting.DEFAULT_NODES if nodes is None else nodes
    chain = stages_for(target)
    first = "order1" if "order1" in chain else "order0"
    t0 = time.perf_counter()
    base = shooting.solve_shooting(material, hopper, first, rtol=rtol, nodes=nodes)
    diag = {"rtol": base.diagnostics.get("rtol", rtol), "nodes": nodes,
            "iterations": dict(base.diagnostics.get("iterations", {}))}
    if not base.success or len(chain) == len(base.stages):
        base.diagnostics["solve_time_s"] = time.perf_counter() - t0
        return base
    p = parameter_vector(material, hopper)
    states, solved, failure = base.states, list(base.stages), None
    for name in chain[len(solved):]:
        if stage_key(name).kind == "velocity":
            failure = velocity_singularity(states[1], np.degrees(base.theta))
            if failure is not None:
                break
        try:
            new, _, its, failure = shooting.newton_stage(name, states[:, 0], p, diag["rtol"], nodes)
        except shooting.IntegrationFailure as exc:
            failure = (_status("singular"), f"{name}: the initial-value problem failed: {exc}")
            break
        diag["iterations"][name] = its
        if failure is not None:
            break
        states = new
        solved.append(name)
    diag["solve_time_s"] = time.perf_counter() - t0
    return shooting.assemble_fields(material, hopper, solved, states, p, failure, diag)


_NLP_SOLVERS: dict = {}


def _nlp_solver(task, transcription=None):
    """A cached :class:`~hoppercas.methods.ipopt.FieldSolver` for one stage chain."""
    from hoppercas.methods.ipopt import FieldSolver, IpoptNLP

    transcription = NLP_TRANSCRIPTION if transcription is None else transcription
    key = (task, transcription)
    if key not in _NLP_SOLVERS:
        _NLP_SOLVERS[key] = FieldSolver(task, IpoptNLP(transcription))
    return _NLP_SOLVERS[key]


def solve_fields(material: Material, hopper: Hopper, order: int = DEFAULT_ORDER, *, velocities: bool = True,
                 method: str = "shooting", transcription: MultipleShooting | None = None) -> FieldSolution:
    """The fields of orders 0 … ``order`` (stress; velocities too if ``velocities``).

    The stage chain is order0 → order1 → velocity1 → order2 → … → order{K} (→ velocity{K}).
    Where a stage fails (e.g. the velocities are singular) the stages before it are returned
    and ``status``/``message`` say why.  ``transcription``: for ``method="nlp"`` (default
    :data:`NLP_TRANSCRIPTION`).

    Returns
    -------
    FieldSolution
        ``stages`` lists the stages solved; the states of the last one (``state_names``).
    """
    order = _validate(material, hopper, order, method)
    target = order_stage_name("velocity" if velocities else "stress", order)
    if method == "shooting":
        return _shoot_chain(material, hopper, target)
    return _nlp_solver(target, transcription).solve(material, hopper)


def _blocks_available(fields: FieldSolution, order: int):
    """(stress orders, velocity orders) whose states the solution holds."""
    stress = [k for k in range(order + 1) if all(fields.has(n) for n in expansion.stress_state_names(k))
              and all(fields.has(n) for b in expansion.dependencies("stress", k)
                      for n in _block_states(b))]
    vel = [k for k in range(order + 1) if all(fields.has(n) for b in expansion.dependencies("velocity", k)
                                               for n in _block_states(b))]
    return stress, vel


def _block_states(block):
    kind, k = block
    return expansion.stress_state_names(k) if kind == "stress" else expansion.velocity_state_names(k)


def _stress_coefficients(fields: FieldSolution, k: int, theta_deg):
    """T^k (4, m) on θ (degrees) from the solution's states (Hermite-interpolated)."""
    theta_deg = np.atleast_1d(np.asarray(theta_deg, dtype=float))
    blocks = expansion.dependencies("stress", k)
    x = [fields.state(theta_deg, _block_states(b)) for b in blocks]
    fn = equations.mapped(expansion.functions("stress", k)["closure"], theta_deg.size)
    p = parameter_vector(fields.material, fields.hopper)
    return fn(np.radians(theta_deg)[None, :], *x, p)[0].full()


def _velocity_coefficients(fields: FieldSolution, k: int, theta_deg):
    """v^k = (v_r^k, v_θ^k) (2, m) on θ (degrees); v_θ⁰ ≡ 0."""
    theta_deg = np.atleast_1d(np.asarray(theta_deg, dtype=float))
    if k == 0:
        return np.vstack([fields.state(theta_deg, ("v_r0",)), np.zeros((1, theta_deg.size))])
    return fields.state(theta_deg, expansion.velocity_state_names(k))


def fields_by_order(material: Material, hopper: Hopper, order: int = DEFAULT_ORDER, points: int = 41, *,
                    method: str = "shooting", transcription: MultipleShooting | None = None) -> dict:
    """The coefficients of every order on ``points`` equally spaced θ from θ1 to θ2.

    T(r, θ) = Σ_k r^(k+1) T^k(θ), v(r, θ) = Σ_k r^(k−1) v^k(θ) (ρ = g = 1; ∫ v_r⁰ dθ = −1).
    One solve; the grid values are interpolated (cubic Hermite on the solver's nodes, with the
    ODE rates), so large grids cost no extra solve.

    Returns
    -------
    dict
        ``theta_deg``; ``T_rr``, ``T_rtheta``, ``T_thetatheta``, ``T_phiphi``, ``v_r``, ``v_theta``:
        each a list over k = 0 … order of lists over the grid (None where that order is
        undefined); ``reasons`` (list over k: None or why undefined), ``status``, ``message``,
        ``method``, ``order``.
    """
    order = _validate(material, hopper, order, method)
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or not 2 <= points <= MAX_POINTS:
        raise ValueError(f"points must be an integer in [2, {MAX_POINTS}], got {points!r}")
    fields = solve_fields(material, hopper, order, method=method, transcription=transcription)
    theta_deg = np.linspace(-hopper.half_angle, hopper.half_angle, int(points))
    keys = ("T_rr", "T_rtheta", "T_thetatheta", "T_phiphi", "v_r", "v_theta")
    out = {key: [None] * (order + 1) for key in keys}
    reasons = [None] * (order + 1)
    stress, vel = _blocks_available(fields, order) if fields.stages else ([], [])
    for k in range(order + 1):
        if k in stress:
            T = _stress_coefficients(fields, k, theta_deg)
            for i, key in enumerate(keys[:4]):
                out[key][k] = T[i].tolist()
        if k in vel:
            v = _velocity_coefficients(fields, k, theta_deg)
            out["v_r"][k], out["v_theta"][k] = v[0].tolist(), v[1].tolist()
        if k not in stress or k not in vel:
            reasons[k] = fields.message
    out.update(theta_deg=theta_deg.tolist(), reasons=reasons, status=fields.status, message=fields.message,
               method=method, order=order)
    return out


# ---------------------------------------------------------------------------
# Sizing at every order
# ---------------------------------------------------------------------------

def _check_order(st, states, theta, p, kind, k, r_star, hopper):
    """(r_wall, None) if the order-k curves are admissible and the insert exists, else (None, why)."""
    names = (f"ln_r_down{k}", f"ln_r_up{k}")
    rows = [st.states.index(n) for n in names]
    ln_r = states[rows]
    if not np.all(np.isfinite(ln_r)):
        return None, f"the order-{k} characteristics are not finite"
    s = geometry.s_of_theta(np.asarray(theta), p[THETA_W])
    margins = equations.mapped(st.margins, s.size)(s[None, :], states, p).full()
    margins = margins[[st.margin_states.index(n) for n in names]]
    for i, family in enumerate(("downstream", "upstream")):
        bad = ~(margins[i] > ADMISSIBLE_MARGIN)
        if np.any(bad):
            j = int(np.argmax(bad))
            return None, describe_breakdown(kind, family, k, math.degrees(theta[j]), math.exp(ln_r[i, j]))
    R = geometry.base_radius(r_star, hopper.theta_w_rad, hopper.a)
    if not (r_star > 0 and R > 0):
        return None, f"no admissible insert at order {k}: r* = {r_star:.6g}, R = a - r* sin thetaW = {R:.6g}"
    return float(math.exp(ln_r[0, -1])), None


@functools.lru_cache(maxsize=None)
def _tracer(stage_name: str, frozen: str):
    """CVODES on one chunk s0 → s0 + ds of a stage with the state ``frozen`` held fixed; loose and
    with few steps: only to find quickly where a curve breaks down (its slope grows without bound
    there, which CVODES at the reference tolerance would spend its whole step budget approaching)."""
    st = stage(stage_name)
    tau, x = ca.SX.sym("tau"), ca.SX.sym("x", st.n_states)
    p = ca.SX.sym("p", len(equations.PARAMETER_NAMES))
    s0, ds = ca.SX.sym("s0"), ca.SX.sym("ds")
    mask = np.ones(st.n_states)
    mask[st.states.index(frozen)] = 0.0
    dae = {"t": tau, "x": x, "p": ca.vertcat(p, s0, ds), "ode": ds * mask * st.rhs(s0 + tau * ds, x, p)}
    opts = {"abstol": TRACER_TOLERANCES[1], "reltol": TRACER_TOLERANCES[0], "max_num_steps": 2000,
            "linear_multistep_method": "adams",
            "disable_internal_warnings": True, "show_eval_warnings": False}
    return ca.integrator(f"{stage_name}_tracer", "cvodes", dae, 0.0, 1.0, opts)


def _trace_downstream(name, known, p, kind, k, pieces=64):
    """Trace the order-k downstream curve from the insert top (it does not depend on r*).

    Returns ``(verdict, message)``: ("breakdown", why) where its margin was measured at or below
    :data:`ADMISSIBLE_MARGIN` (the order is undefined: no Newton on r* can help); ("stuck", where)
    where the loose tracer could not continue (inconclusive: the reference decides); (None, None)
    where it reached the hopper wall admissibly.
    """
    from hoppercas._quiet import quiet_stderr

    st = stage(name)
    row = st.states.index(f"ln_r_down{k}")
    margin_row = st.margin_states.index(f"ln_r_down{k}")
    ln_top = math.log(geometry.r_top(float(p[THETA_W]), float(p[A_SCALE])))
    x = np.concatenate([known, [ln_top, ln_top]])
    F = _tracer(name, f"ln_r_up{k}")
    theta_w = float(p[THETA_W])
    for j in range(pieces + 1):
        s = j / pieces
        theta_deg = math.degrees(geometry.theta_of_s(s, theta_w))
        margin = float(st.margins(s, x, p)[margin_row])
        if not margin > ADMISSIBLE_MARGIN:
            return "breakdown", describe_breakdown(kind, "downstream", k, theta_deg, math.exp(x[row]))
        if j == pieces:
            return None, None
        try:
            with quiet_stderr():
                x_new = F(x0=x, p=np.concatenate([p, [s, 1.0 / pieces]]))["xf"].full().ravel()
        except RuntimeError:
            x_new = np.full_like(x, np.nan)
        if not np.all(np.isfinite(x_new)):
            return "stuck", (f"the order-{k} downstream {kind} characteristic from the insert top cannot be "
                             f"integrated beyond theta = {theta_deg:.4g} deg (r = {math.exp(x[row]):.4g}, margin "
                             f"{margin:.3g}): its slope grows without bound, the curve turns radial; the criterion "
                             f"is undefined there")
        x = x_new
    return None, None


def _stress_term_ratios(fields, hopper, orders, K):
    """max_θ r_top^k |T^k| / |T^0| per order (None where the order's stress is unavailable)."""
    theta_deg = np.degrees(fields.theta)
    r_top = hopper.r_top

    def norm(T):
        return np.sqrt(T[0] ** 2 + 2 * T[1] ** 2 + T[2] ** 2 + T[3] ** 2)

    T0 = norm(_stress_coefficients(fields, 0, theta_deg))
    return tuple(float(np.max(r_top**k * norm(_stress_coefficients(fields, k, theta_deg)) / T0))
                 if k in orders else None for k in range(K + 1))


def _size_shooting(material, hopper, K, kind, rtol=None):
    from hoppercas.methods import shooting

    rtol = shooting.DEFAULT_RTOL if rtol is None else rtol
    t0 = time.perf_counter()
    fields = _shoot_chain(material, hopper, order_stage_name("stress", max(K, 1)), rtol)
    diag = {"field_solution": fields}
    if not fields.stages:
        return None, fields, diag
    if kind == "velocity":
        undefined = velocity_characteristics_undefined(fields)
        if undefined:
            return [(None, None, None, undefined, Status.VELOCITY_SINGULAR)] * (K + 1), fields, diag
    stress_orders, _ = _blocks_available(fields, K)
    p = parameter_vector(material, hopper)
    ln_top = math.log(hopper.r_top)
    guess_r = math.exp(ln_top - 1.0)
    per_order = []
    for k in range(K + 1):
        if k not in stress_orders:
            per_order.append((None, None, None, f"the order-{k} stress is undefined: {fields.message}",
                              fields.status if not fields.success else _status("not_converged")))
            continue
        name = sizing_order_stage_name(kind, k)
        st = stage(name)
        known = fields.states[:st.unknown.start, 0]
        verdict, why = _trace_downstream(name, known, p, kind, k)
        if verdict == "breakdown":
            per_order.append((None, None, None, why, _status("breakdown")))
            continue
        try:
            states, free, its, failure = shooting.newton_stage(name, known, p, fields.diagnostics.get("rtol", rtol),
                                                               guess=[ln_top, math.log(guess_r), guess_r],
                                                               max_iter=NEWTON_MAX_ITER)
        except shooting.IntegrationFailure as exc:
            # (where the tracer got stuck, its reason says the curve turns radial: a breakdown)
            per_order.append((None, None, None, why or f"order-{k} characteristics: the initial-value problem "
                                                       f"failed: {exc}",
                              _status("breakdown") if why else _status("not_converged")))
            continue
        diag.setdefault("iterations", {})[name] = its
        if failure is not None:
            per_order.append((None, None, None, why or f"order-{k} characteristics: {failure[1]}",
                              _status("breakdown") if why else failure[0]))
            continue
        r_star = float(free[0])
        theta = np.linspace(-hopper.theta_w_rad, hopper.theta_w_rad, states.shape[1])
        r_wall, why = _check_order(st, states, theta, p, kind, k, r_star, hopper)
        if why is None:
            guess_r = r_star
            per_order.append((r_star, r_wall, states, None, _status("ok")))
        else:
            per_order.append((None, None, None, why, _status("breakdown")))
    diag["solve_time_s"] = time.perf_counter() - t0
    return per_order, fields, diag


def _size_nlp(material, hopper, K, kind, transcription):
    """Fields by the NLP stage chain, then one NLP for the characteristics of all orders (r*_k free)."""
    t0 = time.perf_counter()
    diag = {"nlp": {}}
    top, why_capped = K, None
    if K >= 2 or kind == "velocity":
        # Orders ≥ 2 need the velocities: a cheap order-0 stress solve says whether they are singular.
        stress0 = _nlp_solver("order0", transcription).solve(material, hopper)
        if not stress0.success:
            diag["field_solution"] = stress0
            return None, stress0, diag
        singular = velocity_singularity(stress0.states[1], np.degrees(stress0.theta))
        if kind == "velocity" and singular:
            return ([(None, None, None, velocity_characteristics_undefined(stress0), Status.VELOCITY_SINGULAR)]
                    * (K + 1), stress0, diag)
        if singular and K >= 2:
            top, why_capped = 1, singular[1]
    p = parameter_vector(material, hopper)
    failures = {}
    for Kt in range(top, -1, -1):
        name = sizing_upto_stage_name(kind, Kt)
        sol = _nlp_solver(name, transcription).solve(material, hopper)
        diag["nlp"][name] = sol.diagnostics
        if sol.success:
            break
        failures[Kt] = sol.message
        if not sol.stages:  # not even the order-0 stress
            diag["field_solution"] = sol
            return None, sol, diag
    else:
        diag["field_solution"] = sol
        return ([(None, None, None, f"the characteristics NLP failed: {failures[0]}",
                  sol.status if not sol.success else _status("not_converged"))] * (K + 1), sol, diag)
    diag["field_solution"] = sol
    st = stage(name)
    free = sol.free[name]
    per_order = []
    for k in range(K + 1):
        if k > Kt:
            capped = why_capped is not None and k > top
            why = (f"the order-{k} stress is undefined: {why_capped}" if capped else
                   f"the NLP for the characteristics of orders 0..{k} failed: {failures.get(k, failures.get(top))}")
            per_order.append((None, None, None, why, Status.VELOCITY_SINGULAR if capped else _status("not_converged")))
            continue
        r_star = float(free[k])
        r_wall, why = _check_order(st, sol.states, sol.theta, p, kind, k, r_star, hopper)
        per_order.append((r_star, r_wall, sol.states, None, _status("ok")) if why is None else
                         (None, None, None, why, _status("breakdown")))
    diag["solve_time_s"] = time.perf_counter() - t0
    return per_order, sol, diag


def size_by_order(material: Material, hopper: Hopper, order: int = DEFAULT_ORDER, characteristics: str = "stress",
                  method: str = "shooting", *, transcription: MultipleShooting | None = None,
                  rtol: float | None = None) -> ExpansionSizing:
    """Size the insert with the stress truncated at every order k = 0 … ``order``.

    Parameters
    ----------
    material, hopper : Material, Hopper
    order : int
        K, 0 … :data:`hoppercas.model.expansion.MAX_ORDER` (default 3).
    characteristics : {"stress", "velocity"}
    method : {"shooting", "nlp"}
        ``"shooting"``: the reference (stage chain by shooting, one Newton per order on r*_k);
        ``"nlp"``: the fields by the stage chain of NLPs, then one NLP with the characteristics of
        all orders and r*_0 … r*_K free (IPOPT).
    transcription : MultipleShooting, optional
        For ``method="nlp"``; default :data:`NLP_TRANSCRIPTION`.
    rtol : float, optional
        For ``method="shooting"``: CVODES' relative tolerance (default that of the reference,
        ``TOLERANCES["cvodes_rtol"]``).

    Returns
    -------
    ExpansionSizing
        Orders 0 and 1 are those of :func:`hoppercas.tasks.sizing.size_insert`.
    """
    K = _validate(material, hopper, order, method)
    if characteristics not in equations.CHARACTERISTIC_KINDS:
        raise ValueError(f"characteristics must be one of {equations.CHARACTERISTIC_KINDS}, got {characteristics!r}")
    t0 = time.perf_counter()
    if method == "shooting":
        per_order, fields, diag = _size_shooting(material, hopper, K, characteristics, rtol=rtol)
    else:
        per_order, fields, diag = _size_nlp(material, hopper, K, characteristics, transcription)
    none = (None,) * (K + 1)
    diag["solve_time_s"] = time.perf_counter() - t0
    common = dict(method=method, characteristics=characteristics, order=K, material=material, hopper=hopper,
                  diagnostics=diag)
    if per_order is None:  # no stress field at all
        status = fields.status if fields.status else _status("not_converged")
        orders = tuple(OrderSizing.of(k, None, None, hopper, status, fields.message) for k in range(K + 1))
        return ExpansionSizing(status=status, message=fields.message, orders=orders,
                               stress_term_ratio_by_order=none, expansion_error_W_over_R=None,
                               correction_ratios=(None,) * max(K - 1, 0), verdict="undefined", **common)
    orders = tuple(OrderSizing.of(k, r_star, r_wall, hopper, status, why)
                   for k, (r_star, r_wall, _, why, status) in enumerate(per_order))
    W_over_R = tuple(o.W_over_R for o in orders)
    reasons = tuple(o.reason for o in orders)
    error, ratios, verdict = judge_series(W_over_R, K)
    stress_orders, _ = _blocks_available(fields, K)
    term_ratios = _stress_term_ratios(fields, hopper, stress_orders, K)
    undefined = [k for k in range(K + 1) if W_over_R[k] is None]
    if not undefined:
        status, message = _status("ok"), f"W/R defined at every order 0..{K}; the series is judged {verdict!r}"
    else:
        status = _status("breakdown")
        message = "; ".join(f"order {k}: {reasons[k]}" for k in undefined)
    return ExpansionSizing(status=status, message=message, orders=orders, stress_term_ratio_by_order=term_ratios,
                           expansion_error_W_over_R=error, correction_ratios=ratios, verdict=verdict, **common)
