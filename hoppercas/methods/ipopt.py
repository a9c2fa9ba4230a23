"""IPOPT on the multiple-shooting NLP of a chain of stages: build once, solve many times, re-check.

:class:`FieldSolver` builds the NLPs of only the stages a task needs (a stress-only task never
builds the velocity NLP) and reuses them for any material and geometry, since those are NLP
parameters.  ``success`` is never copied from IPOPT: the returned states are re-evaluated
(continuity and boundary conditions within :data:`~hoppercas.tolerances.TOLERANCES` ``"nlp_residual"``,
no NaN), then every shooting interval is re-integrated by CVODES from its node and must land on the
next node (``"recheck"``).  This module knows no other method: what happens when IPOPT fails
(another grid, a continuation, the shooting reference) is the ladder's decision
(:mod:`hoppercas.ladder`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hoppercas._quiet import quiet_stderr
from hoppercas.methods import deadline
from hoppercas.methods.integrate import IntegrationFailure, interval_defects
from hoppercas.methods.transcription import MultipleShooting, Transcription
from hoppercas.model import equations, geometry
from hoppercas.model.parameters import Hopper, Material, parameter_vector, require_problem
from hoppercas.model.stages import STAGE_NAMES, initial_guess as stage_initial_guess, stage, stage_key, stages_for
from hoppercas.results import FieldSolution, velocity_singularity
from hoppercas.status import Status
from hoppercas.tolerances import TOLERANCES
from hoppercas.model.equations import THETA_W

__all__ = ["IpoptNLP", "FieldSolver", "NLPWarmStart", "DEFAULT_TRANSCRIPTION", "CVODES_TRANSCRIPTION",
           "GRADED_TRANSCRIPTION", "GRADED_CVODES_TRANSCRIPTION", "TASKS", "near_singular_wall"]

TASKS = ("order0", "order1", "velocity")
#: Chosen by measurement (docs/nlp.md): 240 RK4 steps meet 1e-8 against shooting on every
#: scenario of problems/ (worst 4.5e-9); N = 30 was the fastest split of those steps.
DEFAULT_TRANSCRIPTION = MultipleShooting(N=30, integrator="rk4", substeps=8)
#: Adaptive CVODES intervals: slow but accurate where steep fields defeat fixed steps.
CVODES_TRANSCRIPTION = MultipleShooting(N=20, integrator="cvodes", substeps=16)
#: The ladder's rungs: the same, with nodes graded towards a wall where the order-0 equations near
#: their singularity (Φ → δ, docs/nlp.md); the same nodes as above wherever the walls are regular.
#: The graded grid is coarser mid-gap, and a re-check that integrates towards a singular wall from an
#: interpolated state amplifies the interpolation error: 64 dense points per CVODES interval keep both
#: within 1e-8 (16 gave 9e-8 field error at Φ = δ − 0.01°, 32 a 4.5e-8 re-check defect at Φ = δ − 0.05°).
GRADED_TRANSCRIPTION = MultipleShooting(N=30, integrator="rk4", substeps=8, grading=True)
GRADED_CVODES_TRANSCRIPTION = MultipleShooting(N=20, integrator="cvodes", substeps=64, grading=True)
# The field NLPs are square (as many equations as unknowns, no objective): IPOPT's step is then
# fixed by the constraint Jacobian alone, so a quasi-Newton Hessian loses nothing and builds faster.
_IPOPT_DEFAULTS = {"tol": TOLERANCES["ipopt_tol"], "constr_viol_tol": TOLERANCES["ipopt_tol"], "print_level": 0,
                   "sb": "yes", "mu_strategy": "adaptive", "hessian_approximation": "limited-memory"}
# CVODES intervals carry the integrator's noise (about 1e-12 relative): IPOPT seldom meets tol 1e-12 there
# and by default iterates 15 more times at the noise floor before it stops "acceptable".  Two acceptable
# iterates in a row end the solve instead; the answer is still held to TOLERANCES["nlp_residual"] (1e-9)
# and the CVODES re-check.  On the Φ → δ designs this about halves the rung's iterations and CPU time
# (docs/performance.md, "IPOPT on CVODES intervals").
_CVODES_IPOPT = {"acceptable_iter": 2, "acceptable_tol": 1e-10, "acceptable_constr_viol_tol": 1e-10}


def near_singular_wall(material) -> bool:
    """True where a wall value ψ_w is near the stress singularity (3.20): D_w <
    :data:`~hoppercas.model.equations.NEAR_SINGULAR_D` (the Φ → δ ends), from the parameters alone."""
    return float(equations.wall_determinant(material.delta_rad, material.insert_mu, material.mu)) < equations.NEAR_SINGULAR_D


@dataclass(frozen=True)
class IpoptNLP:
    """Options of the ``"nlp"`` method: IPOPT on a multiple-shooting transcription.

    Parameters
    ----------
    transcription : MultipleShooting
    max_iter : int
        IPOPT's iteration limit (>= 1).
    max_wall_time_s : float or None
        A wall-time limit per stage, seconds (> 0); None (default): none, the iterations alone bound
        a solve.  Either way IPOPT stops at the deadline of a ladder's budget
        (:mod:`hoppercas.methods.deadline`); in a climb without a budget this limit does not apply
        either (no wall-clock limit at all: the outcome does not depend on the machine's load).
    recheck : bool
        Re-integrate every interval by CVODES (``TOLERANCES["recheck"]``); False only for the bench's
        bare-discretisation rows.
    """

    transcription: MultipleShooting = DEFAULT_TRANSCRIPTION
    max_iter: int = 100
    max_wall_time_s: float | None = None
    recheck: bool = True

    def __post_init__(self):
        if not isinstance(self.transcription, MultipleShooting):
            raise ValueError(f"transcription must be a MultipleShooting, got {type(self.transcription).__name__}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        wall = self.max_wall_time_s
        if wall is not None and not (isinstance(wall, (int, float)) and not isinstance(wall, bool)
                                     and math.isfinite(wall) and wall > 0):
            raise ValueError(f"max_wall_time_s must be None or a finite number > 0, got {wall!r}")
        if not isinstance(self.recheck, bool):
            raise ValueError(f"recheck must be True or False, got {self.recheck!r}")

    def describe(self) -> str:
        tr = self.transcription
        graded = ", nodes graded to singular walls" if tr.grading else ""
        limits = "" if self.max_iter == IpoptNLP.max_iter else f", at most {self.max_iter} iterations per stage"
        if self.max_wall_time_s is not None:
            limits += f", at most {self.max_wall_time_s:g} s per stage"
        return f"IPOPT on {tr.integrator} multiple shooting, N = {tr.N}, substeps = {tr.substeps}{graded}{limits}"


@dataclass(frozen=True)
class NLPWarmStart:
    """What an NLP solve leaves for the next one on the same grid (``FieldSolution.warm_start``).

    Attributes
    ----------
    transcription : MultipleShooting
    unknown_nodes : dict
        Stage name → unknown states at the nodes, (n_unknown, N + 1).
    multipliers : dict
        Stage name → {"lam_g", "lam_x"} of IPOPT.
    """

    transcription: MultipleShooting
    unknown_nodes: dict = field(default_factory=dict)
    multipliers: dict = field(default_factory=dict)


@dataclass(frozen=True)
class _StageOutcome:
    states: np.ndarray
    unknown_nodes: np.ndarray
    free: np.ndarray
    multipliers: dict
    violation: float
    finite: bool
    ipopt_status: str
    iterations: int
    time_s: float


class _StopAt(ca.Callback):
    """IPOPT's iteration callback: stops the solve after the time given to :meth:`arm` (IPOPT's own
    ``max_wall_time`` is fixed when the solver is built; a deadline is not)."""

    def __init__(self, nlp):
        ca.Callback.__init__(self)
        self._sizes = {"x": nlp["x"].numel(), "lam_x": nlp["x"].numel(), "g": nlp["g"].numel(),
                       "lam_g": nlp["g"].numel(), "lam_p": nlp["p"].numel(), "f": 1}
        self.until, self.why = math.inf, ""
        self.construct("stop_at", {})

    def arm(self, seconds, why):
        """Stop the next solve after ``seconds`` (inf: never), saying ``why``."""
        self.until = time.perf_counter() + seconds if seconds < math.inf else math.inf
        self.why = why

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        n = self._sizes.get(ca.nlpsol_out(i), 0)
        return ca.Sparsity.dense(n, 1) if n else ca.Sparsity(0, 0)

    def eval(self, arg):
        return [1 if time.perf_counter() > self.until else 0]


class FieldSolver:
    """IPOPT solver for the fields of one task, built once.

    Parameters
    ----------
    task : str
        The last stage needed: ``"order0"``, ``"order1"`` (stresses only), ``"velocity"``, or a
        sizing stage (``"sizing_stress_monolithic"``: one NLP with r* free).
    options : IpoptNLP, optional
    monolithic : bool
        One NLP with all seven fields (task must be ``"velocity"``) instead of the staged sequence.

    Examples
    --------
    >>> solver = FieldSolver("order1")                      # doctest: +SKIP
    >>> sol = solver.solve(Material(40, wall_friction=23), Hopper(35))
    >>> sol2 = solver.solve(Material(40, wall_friction=24), Hopper(35), initial_guess=sol)
    """

    def __init__(self, task: str = "velocity", options: IpoptNLP | None = None, *, monolithic: bool = False):
        # also the expansion's stages of any order ("order{k}", "velocity{k}", hoppercas.model.expansion)
        if task not in TASKS and not (task in STAGE_NAMES and task.startswith(("sizing", "order", "velocity"))):
            raise ValueError(f"task must be one of {TASKS} or a stage name, got {task!r}")
        if monolithic and task != "velocity":
            raise ValueError("monolithic=True solves all seven fields: task must be 'velocity'")
        options = IpoptNLP() if options is None else options
        if not isinstance(options, IpoptNLP):
            raise ValueError(f"options must be an IpoptNLP, got {type(options).__name__}")
        self.task, self.options, self.monolithic = task, options, monolithic
        self.transcription = options.transcription
        self.chain = ("monolithic",) if monolithic else stages_for(task)
        t0 = time.perf_counter()
        with deadline.building():
            self._built = {name: self._build(name) for name in self.chain}
        self.build_time_s = time.perf_counter() - t0

    def _build(self, name: str):
        tr = self.transcription.transcribe(stage(name))
        ipopt = {**_IPOPT_DEFAULTS, "max_iter": self.options.max_iter}
        if self.transcription.integrator == "cvodes":
            ipopt.update(_CVODES_IPOPT)
        stop = _StopAt(tr.nlp)
        opts = {"ipopt": ipopt, "print_time": False, "error_on_fail": False, "iteration_callback": stop}
        if self.transcription.expandable:
            opts["expand"] = True
        return tr, (ca.nlpsol(f"{name}_nlp", "ipopt", tr.nlp, opts), stop)

    def _guess(self, tr: Transcription, p, initial_guess: FieldSolution | None):
        """Unknown states at the nodes (n_unknown, N + 1), free scalars and IPOPT multipliers (or None)."""
        st = tr.stage
        s = np.linspace(0.0, 1.0, tr.n_nodes)
        names = st.states[st.unknown]
        if initial_guess is not None and all(initial_guess.has(n) for n in names) and initial_guess.stages:
            warm = initial_guess.warm_start
            same_grid = isinstance(warm, NLPWarmStart) and warm.transcription == self.transcription
            values = warm.unknown_nodes.get(st.name) if same_grid else None
            if values is None:  # another grid or method: resample the neighbour's fields at our nodes
                half = initial_guess.hopper.half_angle
                values = initial_guess.state(-half + 2 * half * self.transcription.s_of_nodes(s, p), names)
            free = initial_guess.free.get(st.name)
            if free is None or np.size(free) != st.n_free:
                free = stage_initial_guess(st, s, p)[1]
            lam = warm.multipliers.get(st.name) if same_grid else None
            return values, free, lam
        values, free = stage_initial_guess(st, s, p)
        return values, free, None

    def _run(self, name, p, known, guess, free, lam) -> _StageOutcome:
        tr, (solver, stop) = self._built[name]
        args = {"x0": tr.pack_unknowns(guess, free), "p": tr.pack_parameters(p, known), "lbg": 0.0, "ubg": 0.0}
        if lam is not None:
            args.update(lam_g0=lam["lam_g"], lam_x0=lam["lam_x"])
        t0 = time.perf_counter()
        wall, left = self.options.max_wall_time_s, deadline.time_left()
        if wall is not None and wall < left and not deadline.untimed():
            stop.arm(wall, f"stopped: the wall-time limit of {wall:g} s per stage")
        else:
            stop.arm(left, "stopped: out of time (the time budget's deadline)")
        try:
            with quiet_stderr():
                out = solver(**args)
        except RuntimeError as exc:  # an integrator inside the NLP failed where IPOPT could not recover
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else "evaluation failed"
            nan = np.full((tr.stage.n_states, tr.s_dense.size), np.nan)
            return _StageOutcome(nan, guess, np.asarray(free, dtype=float), {}, math.inf, False,
                                 f"evaluation failed: {last}", 0, time.perf_counter() - t0)
        elapsed = time.perf_counter() - t0
        stats = solver.stats()
        if stats.get("return_status") == "User_Requested_Stop":
            stats = {**stats, "return_status": stop.why}
        states, g = (m.full() for m in tr.dense(out["x"].full().ravel(), args["p"]))
        finite = bool(np.all(np.isfinite(states)) and np.all(np.isfinite(g)))
        x_opt = out["x"].full().ravel()
        return _StageOutcome(states, x_opt[tr.unknown_index()], x_opt[tr.free_index()],
                             {"lam_g": out["lam_g"].full().ravel(), "lam_x": out["lam_x"].full().ravel()},
                             float(np.max(np.abs(g))) if finite else math.inf, finite,
                             stats.get("return_status", "unknown"), int(stats.get("iter_count", -1)), elapsed)

    def _recheck(self, tr, states, p) -> float:
        """Largest scaled CVODES interval defect (``interval_defects``), inf if CVODES fails."""
        M = self.transcription.substeps
        try:
            return float(np.max(interval_defects(tr.stage.name, states[:, ::M], p, s_nodes=tr.s_at(p)[::M])))
        except IntegrationFailure:
            return math.inf

    def solve(self, material: Material, hopper: Hopper, *, initial_guess: FieldSolution | None = None
              ) -> FieldSolution:
        """Solve for ``material`` and ``hopper``; ``initial_guess`` a neighbouring solution (any method).

        Returns
        -------
        FieldSolution
            ``method == "nlp"``; on failure, the stages that passed, and the failed stage's iterate
            as ``last_iterate`` (a warm start for another grid).
        """
        require_problem(material, hopper)
        if initial_guess is not None and not isinstance(initial_guess, FieldSolution):
            raise ValueError(f"initial_guess must be a FieldSolution or None, got {type(initial_guess).__name__}")
        p = parameter_vector(material, hopper)
        tol = TOLERANCES["nlp_residual"]
        recheck_tol = TOLERANCES["recheck"]
        diag = {"ipopt_status": {}, "iterations": {}, "solve_time_s": {}, "max_violation": {}, "recheck_defect": {}}
        warm = NLPWarmStart(self.transcription)
        free, known = {}, np.zeros((0, self.transcription.N + 1))
        failure, solved, good, last_iterate = None, [], None, None
        for name in self.chain:
            tr = self._built[name][0]
            key = stage_key(name)
            # the velocities after the stresses they need (also "velocity{k}" of the expansion to any
            # order), not the monolithic stage that solves both at once
            if key.kind == "velocity" and key.variant != "monolithic":
                failure = velocity_singularity(good[0][1], -hopper.half_angle + 2 * hopper.half_angle * tr.s_at(p))
                if failure is not None:
                    break
            guess, free_guess, lam = self._guess(tr, p, initial_guess)
            out = self._run(name, p, known, guess, free_guess, lam)
            for key, value in (("ipopt_status", out.ipopt_status), ("iterations", out.iterations),
                               ("solve_time_s", out.time_s), ("max_violation", out.violation)):
                diag[key][name] = value
            warm.unknown_nodes[name], warm.multipliers[name] = out.unknown_nodes, out.multipliers
            free[name] = out.free
            if not (out.finite and out.violation <= tol):
                failure = (Status.NOT_CONVERGED,
                           f"{name}: IPOPT returned '{out.ipopt_status}' after {out.iterations} iterations; "
                           f"re-check: max constraint violation {out.violation:.3g} (tolerance {tol:g})")
                if out.finite:
                    last_iterate = _assemble(material, hopper, [name], out.states, tr, p, free, failure,
                                             {"max_violation": out.violation}, None)
                break
            if self.options.recheck:
                defect = self._recheck(tr, out.states, p)
                diag["recheck_defect"][name] = defect
                if not defect <= recheck_tol:
                    failure = (Status.RECHECK_FAILED,
                               f"{name}: re-integrating each shooting interval with CVODES misses the next node by "
                               f"up to {defect:.3g} (relative, tolerance {recheck_tol:g}): the "
                               f"{self.options.describe()} discretisation is too coarse here")
                    last_iterate = _assemble(material, hopper, [name], out.states, tr, p, free, failure,
                                             {"max_violation": out.violation}, None)
                    break
            solved.append(name)
            good = (out.states, tr)
            known = out.states[:, ::self.transcription.substeps]
        diag["total_solve_time_s"] = sum(diag["solve_time_s"].values())
        if good is None:
            status, message = failure
            return FieldSolution(method="nlp", status=status, message=message, material=material, hopper=hopper,
                                 stages=(), theta=np.zeros(0), states=np.zeros((0, 0)), rates=np.zeros((0, 0)),
                                 diagnostics=diag, last_iterate=last_iterate)
        return _assemble(material, hopper, solved, good[0], good[1], p, free, failure, diag, warm,
                         last_iterate=last_iterate)


def _assemble(material, hopper, solved, states, tr, p, free, failure, diag, warm, last_iterate=None):
    """FieldSolution of the stages that passed (rates from the ODE, BC residuals per stage)."""
    st = tr.stage
    s = tr.s_at(p)
    theta_w = float(p[THETA_W])
    rates = equations.mapped(st.rhs, s.size)(s[None, :], states, p).full() / geometry.dtheta_ds(theta_w)
    stages_solved = ("order0", "order1", "velocity") if st.name == "monolithic" else tuple(solved)
    bc = {}
    for name in stages_solved:
        sub = stage(name)
        n = sub.n_states
        bc[name] = sub.bc(states[:n, 0], states[:n, -1], p, free.get(name, np.zeros(sub.n_free))).full().ravel()
    status, message = (Status.OK, "converged") if failure is None else failure
    return FieldSolution(method="nlp", status=status, message=message, material=material, hopper=hopper,
                         stages=stages_solved, theta=geometry.theta_of_s(s, theta_w), states=states, rates=rates,
                         state_names=st.states, bc_residuals=bc, diagnostics=diag,
                         free={k: np.asarray(v, dtype=float) for k, v in free.items()}, warm_start=warm,
                         last_iterate=last_iterate)
