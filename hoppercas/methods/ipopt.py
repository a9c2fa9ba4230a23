"""IPOPT solves of the transcribed stages: build once, solve many times, re-check.

:class:`FieldSolver` builds the NLPs of only the stages a task needs (a
stress-only task never builds the velocity NLP) and reuses them for any
material and geometry, since those are NLP parameters.  ``success`` is never
copied from IPOPT: the returned states are re-evaluated, and continuity and
boundary conditions must hold within ``tolerance`` with no NaN.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hoppercas.model import equations
from hoppercas._quiet import quiet_stderr
from hoppercas.errors import SolverError
from hoppercas.methods.newton import COMPILE_MODES, CondensedNewton, doubling_defects_function
from hoppercas.model.parameters import Hopper, Material, parameter_vector
from hoppercas.results import FieldSolution, velocity_singularity
from hoppercas.model.stages import STAGE_NAMES, stage, stages_for
from hoppercas.methods.transcription import MultipleShooting, Transcription

__all__ = ["FieldSolver", "solve_nlp", "DEFAULT_TRANSCRIPTION", "TASKS"]

TASKS = ("order0", "order1", "velocity")
NONLINEAR_SOLVERS = ("ipopt", "newton", "condensed")
RECHECK_METHODS = ("cvodes", "doubling", "estimate")
_RECHECK_WHAT = {"cvodes": "re-integrating each shooting interval with CVODES misses the next node by up to",
                 "doubling": "re-integrating each shooting interval with twice the RK4 substeps misses the next "
                             "node by up to",
                 "estimate": "the estimated global discretisation error (defect correction against twice the RK4 "
                             "substeps) reaches"}
#: Chosen by measurement (docs/nlp.md): 240 RK4 steps meet 1e-8 against shooting on every
#: scenario of problems/ (worst 4.5e-9); N = 30 was the fastest split of those steps.
DEFAULT_TRANSCRIPTION = MultipleShooting(N=30, integrator="rk4", substeps=8)
DEFAULT_TOLERANCE = 1e-9
#: Used when the re-check rejects the default (steep fields near existence limits).
DEFAULT_FALLBACK = MultipleShooting(N=20, integrator="cvodes", substeps=16)
#: Independent re-check: CVODES from every node to the next must land within this of the NLP's
#: next node (the NLP's own discretisation error per interval).
DEFAULT_RECHECK_TOLERANCE = 1e-8
# The field NLPs are square (as many equations as unknowns, no objective): IPOPT's step is then
# fixed by the constraint Jacobian alone, so a quasi-Newton Hessian loses nothing and builds faster.
_IPOPT_DEFAULTS = {"tol": 1e-12, "constr_viol_tol": 1e-12, "max_iter": 100, "print_level": 0,
                   "sb": "yes", "mu_strategy": "adaptive", "hessian_approximation": "limited-memory"}


@dataclass(frozen=True)
class _Attempt:
    states: np.ndarray
    unknown_nodes: np.ndarray
    free: np.ndarray
    violation: float
    finite: bool
    passed: bool
    status: str
    iterations: int
    time_s: float
    multipliers: dict
    rates_ds: np.ndarray | None = None  # dx/ds at the dense points, when the solver computed it
    margins: np.ndarray | None = None  # the curves' admissibility margins (Stage.margins), likewise
    newton_report: object = None  # hoppercas.methods.newton.NewtonReport of a condensed-Newton solve


@dataclass(frozen=True)
class _BuiltStage:
    transcription: Transcription
    solver: ca.Function
    build_time_s: float


class FieldSolver:
    """Reusable NLP solver for the fields of one task.

    Parameters
    ----------
    task : {"order0", "order1", "velocity"}
        The last stage needed; ``"order1"`` = stresses only.
    transcription : MultipleShooting, optional
        Default :data:`DEFAULT_TRANSCRIPTION`.
    monolithic : bool
        Solve one NLP with all states (task must be ``"velocity"``) instead of
        the staged sequence.
    ipopt_options : dict, optional
        Overrides of the IPOPT options (``ipopt.*`` without the prefix).
    tolerance : float
        Re-check tolerance on continuity and boundary residuals.
    nonlinear_solver : {"ipopt", "newton", "condensed"}
        IPOPT (default; a damped Newton method for these square systems), CasADi's
        ``rootfinder("newton")`` on the very same residual (less overhead per solve, no
        globalisation: a failure from a poor guess falls back to continuation like IPOPT's), or
        :class:`~hoppercas.methods.newton.CondensedNewton`: Newton's method on the same residual with the
        multiple-shooting structure condensed and chord steps, compiled to C when possible (rk4 only).
    compiled : {"auto", True, False}
        For ``"condensed"``: compile its functions to C (cached on disk); ``"auto"`` does so when a
        C compiler is found.
    fallback : MultipleShooting or None
        Transcription used when the re-check rejects the first one (default: CVODES on 20
        intervals — slow but accurate; built only when first needed).
    refine : MultipleShooting or None
        A finer grid tried first, with the same nonlinear solver and re-check, when the re-check
        rejects the first grid (warm-started from the rejected iterate; built when first needed);
        ``fallback`` answers only if it is rejected too.
    recheck_method : {"cvodes", "doubling", "estimate"}
        How the independent re-check judges the discretisation: ``"cvodes"`` (default) re-integrates
        every interval by CVODES at rtol 1e-12 from the node; ``"doubling"`` by RK4 with twice the
        substeps (a cheap estimate of RK4's local error); ``"estimate"`` (condensed Newton only)
        estimates the *global* error of every unknown, free scalars included, by defect correction
        against RK4 with twice the substeps (:meth:`~hoppercas.methods.newton.CondensedNewton.error_estimate`).
    recheck_tolerance : float or None
        Tolerance of the independent re-check, in its scaled units (``recheck_method``); None
        skips it (sweeps that trade this safety for speed).

    Examples
    --------
    >>> solver = FieldSolver("order1")                      # doctest: +SKIP
    >>> sol = solver.solve(Material(40, wall_friction=23), Hopper(35))
    >>> sol2 = solver.solve(Material(40, wall_friction=24), Hopper(35), initial_guess=sol)
    """

    def __init__(self, task: str = "velocity", transcription: MultipleShooting | None = None, *,
                 monolithic: bool = False, ipopt_options: dict | None = None,
                 tolerance: float = DEFAULT_TOLERANCE, recheck_tolerance: float | None = DEFAULT_RECHECK_TOLERANCE,
                 fallback: MultipleShooting | None = DEFAULT_FALLBACK, nonlinear_solver: str = "ipopt",
                 recheck_method: str = "cvodes", compiled="auto", refine: MultipleShooting | None = None):
        # also the expansion's stages of any order ("order{k}", "velocity{k}", hoppercas.model.expansion)
        if task not in TASKS and not (task in STAGE_NAMES and task.startswith(("sizing", "order", "velocity"))):
            raise ValueError(f"task must be one of {TASKS}, got {task!r}")
        if monolithic and task != "velocity":
            raise ValueError("monolithic=True solves all seven fields: task must be 'velocity'")
        if transcription is None:
            transcription = DEFAULT_TRANSCRIPTION
        if not isinstance(transcription, MultipleShooting):
            raise ValueError(f"transcription must be a MultipleShooting, got {type(transcription).__name__}")
        self.task = task
        self.transcription = transcription
        self.monolithic = monolithic
        self.tolerance = float(tolerance)
        if nonlinear_solver not in NONLINEAR_SOLVERS:
            raise ValueError(f"nonlinear_solver must be one of {NONLINEAR_SOLVERS}, got {nonlinear_solver!r}")
        if nonlinear_solver == "condensed" and not transcription.expandable:
            raise ValueError(f"nonlinear_solver='condensed' needs the rk4 integrator, got {transcription.integrator!r}")
        if compiled not in COMPILE_MODES:
            raise ValueError(f"compiled must be one of {COMPILE_MODES}, got {compiled!r}")
        self.nonlinear_solver = nonlinear_solver
        self.compiled = compiled
        if recheck_method not in RECHECK_METHODS:
            raise ValueError(f"recheck_method must be one of {RECHECK_METHODS}, got {recheck_method!r}")
        if recheck_method == "doubling" and not transcription.expandable:
            raise ValueError("recheck_method='doubling' needs the rk4 integrator")
        if recheck_method == "estimate" and nonlinear_solver != "condensed":
            raise ValueError("recheck_method='estimate' needs nonlinear_solver='condensed' (it uses its linearisation)")
        self.recheck_method = recheck_method
        self._doubling = {}
        self.recheck_tolerance = recheck_tolerance
        self.fallback = fallback if fallback != transcription else None
        self._fallback_solver = None
        if refine is not None and not isinstance(refine, MultipleShooting):
            raise ValueError(f"refine must be a MultipleShooting or None, got {type(refine).__name__}")
        if refine is not None and nonlinear_solver == "condensed" and not refine.expandable:
            raise ValueError(f"refine must use the rk4 integrator with nonlinear_solver='condensed', got "
                             f"{refine.integrator!r}")
        self.refine = refine if refine != transcription else None
        self._refine_solver = None
        self._user_ipopt_options = ipopt_options
        self.ipopt_options = {**_IPOPT_DEFAULTS, **(ipopt_options or {})}
        self.chain = ("monolithic",) if monolithic else stages_for(task)
        self._built = {name: self._build(name) for name in self.chain}

    @property
    def build_time_s(self) -> float:
        return sum(b.build_time_s for b in self._built.values())

    def _build(self, name: str) -> _BuiltStage:
        t0 = time.perf_counter()
        if self.nonlinear_solver == "condensed":
            solver = CondensedNewton(self.transcription, stage(name), compiled=self.compiled)
            return _BuiltStage(solver.transcription, solver, time.perf_counter() - t0)
        tr = self.transcription.transcribe(stage(name))
        if self.nonlinear_solver == "newton":
            # The NLP is square: Newton's method on the very same residual, no IPOPT overhead.
            residual = ca.Function(f"{name}_residual", [tr.nlp["x"], tr.nlp["p"]], [tr.nlp["g"]])
            solver = ca.rootfinder(f"{name}_newton", "newton", residual,
                                   {"abstol": 1e-12, "abstolStep": 1e-14, "max_iter": 30, "error_on_fail": False})
        else:
            opts = {"ipopt": dict(self.ipopt_options), "print_time": False, "error_on_fail": False}
            if self.transcription.expandable:
                opts["expand"] = True
            solver = ca.nlpsol(f"{name}_nlp", "ipopt", tr.nlp, opts)
        return _BuiltStage(tr, solver, time.perf_counter() - t0)

    # -- initial guesses ----------------------------------------------------

    def _guess(self, tr: Transcription, p, known, initial_guess):
        """Guesses for one stage: unknown states at the nodes (n_unknown, N + 1), free scalars, multipliers."""
        st = tr.stage
        s = np.linspace(0.0, 1.0, tr.n_nodes)
        names = st.states[st.unknown]
        if initial_guess is not None and not isinstance(initial_guess, FieldSolution):
            raise ValueError(f"initial_guess must be a FieldSolution or None, got {type(initial_guess).__name__}")
        if initial_guess is not None and all(initial_guess.has(n) for n in names):
            # A neighbouring solution (another parameter, a coarse solve): resample in s.
            same_grid = initial_guess.diagnostics.get("transcription") == self.transcription
            values = initial_guess.diagnostics.get("unknown_nodes", {}).get(st.name) if same_grid else None
            if values is None:
                theta_deg = -initial_guess.hopper.half_angle + 2 * initial_guess.hopper.half_angle * s
                values = initial_guess.state(theta_deg, names)
            free = initial_guess.diagnostics.get("free", {}).get(st.name)
            lam = initial_guess.diagnostics.get("multipliers", {}).get(st.name)
            same = lam is not None and lam["lam_g"].size == tr.nlp["g"].numel() and same_grid
            return values, (free if free is not None else _default_free(st, p)), (lam if same else None)
        # No guess given: one built from the boundary values only (never from a solution).
        values = np.zeros((len(names), tr.n_nodes))
        ln_r_top = math.log(p[4] / math.sin(p[3]))
        for i, n in enumerate(names):
            if n == "sigma0":
                values[i] = 1.0
            elif n == "psi0":
                psi1, psi2 = equations.psi_wall(p[0], p[1]), equations.psi_wall(p[0], p[2])
                values[i] = -psi1 + (psi1 + psi2) * s
            elif n == "v_r0":
                values[i] = -1.0 / (2 * p[3])
            elif n == "flux0":
                values[i] = -s
            elif n.startswith("ln_r_"):
                values[i] = ln_r_top
        return values, _default_free(st, p), None

    def _run(self, built: _BuiltStage, p, known, guess, free, lam) -> "_Attempt":
        """One IPOPT solve of a built stage, re-checked on the dense output."""
        tr = built.transcription
        args = {"x0": tr.pack_unknowns(guess, free), "p": tr.pack_parameters(p, known), "lbg": 0.0, "ubg": 0.0}
        if lam is not None and self.nonlinear_solver == "ipopt":
            args.update(lam_g0=lam["lam_g"], lam_x0=lam["lam_x"])
        t0 = time.perf_counter()
        if self.nonlinear_solver == "condensed":
            return self._run_condensed(built, args, lam, t0)
        try:
            with quiet_stderr():
                if self.nonlinear_solver == "newton":
                    x = built.solver(args["x0"], args["p"])
                    out = {"x": x, "lam_g": ca.DM.zeros(tr.nlp["g"].numel()), "lam_x": ca.DM.zeros(tr.n_x)}
                else:
                    out = built.solver(**args)
        except RuntimeError as exc:  # an integrator inside the NLP failed where IPOPT could not recover
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else "evaluation failed"
            nan = np.full((tr.stage.n_states, tr.s_dense.size), np.nan)
            return _Attempt(states=nan, unknown_nodes=guess, free=np.asarray(free, dtype=float), violation=math.inf,
                            finite=False, passed=False, status=f"evaluation failed: {last}", iterations=0,
                            time_s=time.perf_counter() - t0, multipliers=lam or {})
        elapsed = time.perf_counter() - t0
        stats = built.solver.stats()
        if self.nonlinear_solver == "newton":
            stats = {"return_status": stats.get("return_status", "success" if stats.get("success") else "failed"),
                     "iter_count": stats.get("iter_count", stats.get("n_iter", -1))}
        states, g = (m.full() for m in tr.dense(out["x"].full().ravel(), args["p"]))
        finite = bool(np.all(np.isfinite(states)) and np.all(np.isfinite(g)))
        violation = float(np.max(np.abs(g))) if finite else math.inf
        x_opt = out["x"].full().ravel()
        return _Attempt(states=states, unknown_nodes=x_opt[tr.unknown_index()], free=x_opt[tr.free_index()],
                        violation=violation, finite=finite, passed=finite and violation <= self.tolerance,
                        status=stats.get("return_status", "unknown"), iterations=int(stats.get("iter_count", -1)),
                        time_s=elapsed,
                        multipliers={"lam_g": out["lam_g"].full().ravel(), "lam_x": out["lam_x"].full().ravel()})

    def _run_condensed(self, built: _BuiltStage, args, lam, t0) -> "_Attempt":
        """One condensed-Newton solve (compiled dense output and rates included)."""
        tr, newton = built.transcription, built.solver
        x_opt, report = newton.solve(args["x0"], args["p"])
        elapsed = time.perf_counter() - t0
        states, g, ds, margins = (m.full() for m in newton.dense(x_opt, args["p"]))
        finite = bool(np.all(np.isfinite(states)) and np.all(np.isfinite(g)))
        violation = float(np.max(np.abs(g))) if finite else math.inf
        zeros = {"lam_g": np.zeros(tr.nlp["g"].numel()), "lam_x": np.zeros(tr.n_x)}
        return _Attempt(states=states, unknown_nodes=x_opt[tr.unknown_index()], free=x_opt[tr.free_index()],
                        violation=violation, finite=finite, passed=finite and violation <= self.tolerance,
                        status=report.status, iterations=report.iterations, time_s=elapsed,
                        multipliers=lam or zeros, rates_ds=ds, margins=margins if margins.size else None,
                        newton_report=report)

    def _independent_recheck(self, tr, states, p, diag, attempt):
        """Max scaled defect (or error estimate) if it exceeds the tolerance, else None (recorded in diag).

        ``recheck_method="cvodes"``: each interval re-integrated by CVODES from the node.
        ``"doubling"``: by RK4 with twice the substeps (cheap; estimates RK4's own local error).
        ``"estimate"``: the condensed Newton's global error estimate of every unknown.
        """
        if self.recheck_tolerance is None:
            return None
        from hoppercas.methods.shooting import IntegrationFailure, interval_defects

        nodes = states[:, ::self.transcription.substeps]
        try:
            if self.recheck_method == "estimate":
                x = tr.pack_unknowns(attempt.unknown_nodes, attempt.free)
                q = tr.pack_parameters(p, nodes[:tr.stage.unknown.start])
                defect, correction = self._built[tr.stage.name].solver.scaled_error(x, q, attempt.newton_report)
                diag.setdefault("error_estimate", {})[tr.stage.name] = correction
            elif self.recheck_method == "doubling":
                defect = self._doubling_defect(tr, nodes, p)
            else:
                defect = float(np.max(interval_defects(tr.stage.name, nodes, p)))
        except IntegrationFailure:
            defect = math.inf
        diag.setdefault("recheck_defect", {})[tr.stage.name] = defect
        return defect if not defect <= self.recheck_tolerance else None

    def _doubling_defect(self, tr, nodes, p):
        name = tr.stage.name
        if name not in self._doubling:
            built = self._built[name].solver
            self._doubling[name] = built.doubling_defects if isinstance(built, CondensedNewton) else \
                doubling_defects_function(self.transcription, tr.stage)
        scaled = self._doubling[name](nodes, p).full()
        return float(np.max(scaled)) if np.all(np.isfinite(scaled)) else math.inf

    def _friction_continuation(self, built, p, known, failed, diag, max_halvings=6):
        """Solve at zero wall friction, then step the friction up to its value, warm-starting each step."""
        tr = built.transcription
        total_time, total_iter = failed.time_s, failed.iterations
        steps = []  # friction fractions that converged

        def at(t):
            q = np.array(p, dtype=float)
            q[1:3] *= t
            return q

        start, free, _ = self._guess(tr, at(0.0), known, None)
        current = self._run(built, at(0.0), known, start, free, None)
        total_time += current.time_s
        total_iter += current.iterations
        if not current.passed:
            diag["continuation"] = {"steps": [0.0], "reached": None}
            return failed
        t, dt, halvings = 0.0, 0.25, 0
        steps.append(0.0)
        while t < 1.0:
            t_next = min(1.0, t + dt)
            trial = self._run(built, at(t_next), known, current.unknown_nodes, current.free, current.multipliers)
            total_time += trial.time_s
            total_iter += trial.iterations
            if trial.passed:
                t, current = t_next, trial
                steps.append(t)
            else:
                halvings += 1
                if halvings > max_halvings:
                    break
                dt /= 2
        diag["continuation"] = {"steps": steps, "reached": t}
        best = current if t == 1.0 else failed
        return _Attempt(**{**best.__dict__, "time_s": total_time, "iterations": total_iter})

    def solve(self, material: Material, hopper: Hopper, *, initial_guess: FieldSolution | None = None,
              check: bool = False) -> FieldSolution:
        """Solve for ``material`` and ``hopper``.

        If the independent re-check finds the discretisation too coarse (status 4) and ``refine``
        is set, the task is solved again on that grid by the same method (``diagnostics["refined"]``
        says why). If the re-check still rejects the result, or a Newton method (``"newton"``,
        ``"condensed"``) did not converge, and a ``fallback`` transcription is set, the task is solved
        again with it by IPOPT (warm-started from a rejected iterate); ``diagnostics["fallback"]``
        then says why.

        Parameters
        ----------
        initial_guess : FieldSolution, optional
            A neighbouring solution (other parameters, coarser grid, any method).
            If it came from this solver, IPOPT's multipliers are reused too.
        check : bool
            Raise :class:`SolverError` (carrying the result) on failure.

        Returns
        -------
        FieldSolution
            ``method == "nlp"``; ``diagnostics`` holds per-stage IPOPT status,
            iterations, solve time, constraint violation, and the primal and
            multipliers for warm starts.
        """
        if not isinstance(material, Material):
            raise ValueError(f"material must be a hoppercas.Material, got {type(material).__name__}")
        if not isinstance(hopper, Hopper):
            raise ValueError(f"hopper must be a hoppercas.Hopper, got {type(hopper).__name__}")
        if initial_guess is not None and not isinstance(initial_guess, FieldSolution):
            raise ValueError(f"initial_guess must be a FieldSolution or None, got {type(initial_guess).__name__}")
        result = self._solve_once(material, hopper, initial_guess)
        if result.status == 4 and self.refine is not None:
            # The grid was too coarse: the same method on the finer grid, from the rejected iterate.
            if self._refine_solver is None:
                self._refine_solver = FieldSolver(
                    self.task, self.refine, monolithic=self.monolithic, ipopt_options=self._user_ipopt_options,
                    tolerance=self.tolerance, recheck_tolerance=self.recheck_tolerance, fallback=None,
                    nonlinear_solver=self.nonlinear_solver, recheck_method=self.recheck_method,
                    compiled=self.compiled)
            refined = self._refine_solver.solve(material, hopper,
                                                initial_guess=result.diagnostics.get("last_iterate_solution"))
            refined.diagnostics["refined"] = {"from": self.transcription, "to": self.refine, "reason": result.message}
            if refined.success:
                result = dataclasses.replace(refined, message=(
                    f"converged on the refined grid ({self.refine.integrator}, N = {self.refine.N}, substeps = "
                    f"{self.refine.substeps}) after: {result.message}"))
        # Fall back when the discretisation was rejected (status 4), or when a Newton method (no
        # globalisation) did not converge: the fallback uses IPOPT.
        retry = result.status == 4 or result.diagnostics.get("newton_failed", False)
        if retry and self.fallback is not None:
            if self._fallback_solver is None:
                # the fallback re-checks with CVODES and may fall back once more, to CVODES intervals
                self._fallback_solver = FieldSolver(
                    self.task, self.fallback, monolithic=self.monolithic, ipopt_options=self._user_ipopt_options,
                    tolerance=self.tolerance, recheck_tolerance=DEFAULT_RECHECK_TOLERANCE,
                    fallback=None if self.fallback == DEFAULT_FALLBACK else DEFAULT_FALLBACK,
                    nonlinear_solver="ipopt")
            rejected = result
            result = self._fallback_solver.solve(material, hopper,
                                                 initial_guess=result.diagnostics.get("last_iterate_solution"))
            used = result.diagnostics.get("transcription", self.fallback)  # a nested fallback may have answered
            result.diagnostics["fallback"] = {"from": self.transcription, "to": used, "reason": rejected.message}
            if result.success:
                result = dataclasses.replace(result, message=(
                    f"converged with the fallback transcription ({used.integrator}, N = {used.N}) "
                    f"after: {rejected.message}"))
        if check and not result.success:
            raise SolverError(f"nlp: {result.message}", result)
        return result

    def _solve_once(self, material, hopper, initial_guess):
        p = parameter_vector(material, hopper)
        diag = {"transcription": self.transcription, "monolithic": self.monolithic,
                "nonlinear_solver": self.nonlinear_solver, "build_time_s": self.build_time_s, "ipopt_status": {},
                "iterations": {}, "solve_time_s": {}, "max_violation": {}, "multipliers": {}, "free": {},
                "unknown_nodes": {}, "margins": {}}
        if self.nonlinear_solver == "condensed":  # compiled C, or CasADi's VM and why
            diag["compiled"] = {name: b.solver.compiled or b.solver.compile_error for name, b in self._built.items()}
        known = np.zeros((0, self.transcription.N + 1))
        failure, solved, good = None, [], None  # good: (states, transcription, dx/ds or None) of the last stage that passed
        for name in self.chain:
            built = self._built[name]
            tr = built.transcription
            if name.startswith("velocity"):  # also "velocity{k}" of the expansion to any order
                failure = velocity_singularity(good[0][1], -hopper.half_angle + 2 * hopper.half_angle * tr.s_dense)
                if failure is not None:
                    break
            guess, free, lam = self._guess(tr, p, known, initial_guess)
            attempt = self._run(built, p, known, guess, free, lam)
            if not attempt.passed and initial_guess is None and tr.stage.unknown.start == 0:
                # The guess built from the boundary values was not good enough for the
                # nonlinear order-0 block: continue in wall friction from mu = 0.
                attempt = self._friction_continuation(built, p, known, attempt, diag)
            diag["solve_time_s"][name] = attempt.time_s
            diag["ipopt_status"][name] = attempt.status
            diag["iterations"][name] = attempt.iterations
            diag["multipliers"][name] = attempt.multipliers
            diag["max_violation"][name] = attempt.violation
            diag["free"][name] = attempt.free
            diag["unknown_nodes"][name] = attempt.unknown_nodes  # a warm start on the same grid reuses them
            if attempt.margins is not None:
                diag["margins"][name] = attempt.margins
            if not attempt.passed:
                # IPOPT's own flag is not trusted either way: the re-check decides.
                reached = diag.get("continuation", {}).get("reached")
                tried = "" if "continuation" not in diag else (
                    f"; continuation in wall friction from 0 reached {reached:.3g} of the friction"
                    if reached is not None else "; continuation from zero wall friction failed at its start")
                failure = (1 if attempt.finite else 3,
                           f"{name}: IPOPT returned '{attempt.status}' after {attempt.iterations} iterations; "
                           f"re-check: max constraint violation {attempt.violation:.3g} "
                           f"(tolerance {self.tolerance:g}){tried}")
                newton_failed = self.nonlinear_solver != "ipopt"
                if tr.stage.unknown.start == 0 and not (newton_failed and self.fallback is not None):
                    # (when IPOPT is about to try, the explanation waits for its verdict)
                    failure = _explain_order0_failure(material, hopper, failure)
                diag["newton_failed"] = newton_failed and failure[0] != 2
                diag["last_iterate"] = {"stage": name, "state_names": tr.stage.states, "states": attempt.states,
                                        "theta": -hopper.theta_w_rad + 2 * hopper.theta_w_rad * tr.s_dense}
                break
            states = attempt.states
            defect = self._independent_recheck(tr, states, p, diag, attempt)
            if defect is not None:
                failure = (4, f"{name}: re-check failed: {_RECHECK_WHAT[self.recheck_method]} {defect:.3g} "
                              f"(scaled; tolerance {self.recheck_tolerance:g}); the "
                              f"{self.transcription.integrator} discretisation (N = {self.transcription.N}, "
                              f"substeps = {self.transcription.substeps}) is too coarse here: refine it or use "
                              f"the shooting solver")
                diag["last_iterate"] = {"stage": name, "state_names": tr.stage.states, "states": states,
                                        "theta": -hopper.theta_w_rad + 2 * hopper.theta_w_rad * tr.s_dense}
                diag["last_iterate_solution"] = _result(material, hopper, [name], (states, tr, attempt.rates_ds), p,
                                                        failure, {"free": {name: attempt.free}})
                break
            solved.append(name)
            good = (states, tr, attempt.rates_ds)
            known = states[:, ::self.transcription.substeps]
        diag["total_solve_time_s"] = sum(diag["solve_time_s"].values())
        return _result(material, hopper, solved, good, p, failure, diag)


def _default_free(st, p):
    """Guess for a stage's free scalars (r*): a third of the insert's slant length, from geometry alone."""
    return np.full(st.n_free, p[4] / math.sin(p[3]) / 3)


def _explain_order0_failure(material, hopper, failure):
    """Ask the shooting search whether an order-0 solution exists at all, and say so."""
    from hoppercas.methods.shooting import order0_existence

    exists, info = order0_existence(material, hopper)
    if exists:
        return (failure[0], f"{failure[1]}. An order-0 solution does exist (shooting: sigma0(theta1) = "
                            f"{info:.8g}): pass initial_guess=solve_shooting(...) or a neighbouring solution")
    return (info[0], f"{info[1]} (the NLP did not converge either: {failure[1]})")


def _result(material, hopper, solved, good, p, failure, diag):
    """FieldSolution of the stages that passed the re-check (the failed stage's iterate is in diagnostics)."""
    common = dict(method="nlp", material=material, hopper=hopper, diagnostics=diag)
    if good is None:
        status, message = failure
        return FieldSolution(status=status, message=message, stages=(), theta=np.zeros(0),
                             states=np.zeros((0, 0)), rates=np.zeros((0, 0)), **common)
    states, tr, rates_ds = good
    st = tr.stage
    theta_w = float(p[3])
    s = tr.s_dense
    if rates_ds is None:
        rates_ds = equations.mapped(st.rhs, s.size)(s[None, :], states, p).full()
    rates = rates_ds / (2 * theta_w)
    stages_solved = ("order0", "order1", "velocity") if st.name == "monolithic" else tuple(solved)
    bc = {}
    for name in stages_solved:
        sub = stage(name)
        n = sub.n_states
        free = diag["free"].get(name, np.zeros(sub.n_free))
        bc[name] = sub.bc(states[:n, 0], states[:n, -1], p, free).full().ravel()
    status, message = (0, "converged") if failure is None else failure
    return FieldSolution(status=status, message=message, stages=stages_solved,
                         theta=-theta_w + 2 * theta_w * s, states=states, rates=rates,
                         state_names=st.states, bc_residuals=bc, **common)


_SOLVERS: dict = {}


def solve_nlp(material: Material, hopper: Hopper, task: str = "velocity", *,
              transcription: MultipleShooting | None = None, monolithic: bool = False,
              initial_guess: FieldSolution | None = None, check: bool = False) -> FieldSolution:
    """Solve the fields as multiple-shooting NLPs (IPOPT), reusing a cached :class:`FieldSolver`."""
    key = (task, transcription or DEFAULT_TRANSCRIPTION, monolithic)
    if key not in _SOLVERS:
        _SOLVERS[key] = FieldSolver(task, transcription, monolithic=monolithic)
    return _SOLVERS[key].solve(material, hopper, initial_guess=initial_guess, check=check)
