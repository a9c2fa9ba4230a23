"""What a stage is: its states, boundary conditions and the stage it needs.

The expansion gives a block-triangular ODE system (3.19): order-0 stress
(σ⁰, ψ⁰), then order-1 stress (w, z), then velocities (v_r⁰, v_r¹, v_θ¹ and
the flux quadrature).  A stage integrates its own block together with the
blocks it depends on (so a transcription or a shooting solver can integrate
the previous blocks alongside), but only its own block is unknown.

All stages use the normalised angle ``s ∈ [0, 1]``, θ = θ1 + s (θ2 − θ1) with
θ1 = −θW, θ2 = θW, so that θW may be a parameter or even a decision variable.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from hoppercas import equations

__all__ = ["Stage", "stage", "STAGE_NAMES", "stages_for"]

_BLOCKS = {
    "order0": equations.ORDER0_STATES,
    "order1": equations.ORDER1_STATES,
    "velocity": equations.VELOCITY_STATES,
}
STAGE_NAMES = ("order0", "order1", "velocity", "monolithic")


@dataclass(frozen=True)
class Stage:
    """One staged sub-problem.

    Attributes
    ----------
    name : str
        ``order0``, ``order1``, ``velocity`` or ``monolithic`` (all blocks at once).
    states : tuple of str
        All states integrated, shape (n,): the known blocks first, then the new one.
    unknown : slice
        Which entries of the state are this stage's unknowns.
    requires : str or None
        The stage whose solution supplies the known blocks.
    rhs : casadi.Function
        (s, x[n], p[5]) → dx/ds[n].
    bc : casadi.Function
        (xa[n], xb[n], p[5]) → residual[len(unknown)] at θ1 (xa) and θ2 (xb).
    """

    name: str
    states: tuple
    unknown: slice
    requires: str | None
    rhs: ca.Function
    bc: ca.Function

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_unknown(self) -> int:
        return self.unknown.stop - self.unknown.start


def _theta_of_s(s, p):
    theta_w = p[3]
    return -theta_w + 2 * theta_w * s


def _build(name: str) -> Stage:
    blocks = {"order0": ["order0"], "order1": ["order0", "order1"],
              "velocity": ["order0", "order1", "velocity"],
              "monolithic": ["order0", "order1", "velocity"]}[name]
    states = tuple(n for b in blocks for n in _BLOCKS[b])
    n = len(states)
    s = ca.SX.sym("s")
    p = ca.SX.sym("p", len(equations.PARAMETER_NAMES))
    x, xa, xb = ca.SX.sym("x", n), ca.SX.sym("xa", n), ca.SX.sym("xb", n)
    theta = _theta_of_s(s, p)
    x0, x1, xv = x[0:2], x[2:4] if n > 2 else None, x[4:8] if n > 4 else None
    # The equation Functions are called (not the expression builders): their
    # arguments here are expressions (θ(s), slices of x), not pure symbols.
    fn = equations.functions()
    dtheta = [fn["order0_rhs"](theta, x0, p)]
    bcs = [fn["order0_bc"](xa[0:2], xb[0:2], p)]
    if x1 is not None:
        dtheta.append(fn["order1_rhs"](theta, x0, x1, p))
        bcs.append(fn["order1_bc"](xa[0:2], xa[2:4], xb[0:2], xb[2:4], p))
    if xv is not None:
        dtheta.append(fn["velocity_rhs"](theta, x0, x1, xv, p))
        bcs.append(fn["velocity_bc"](xa[4:8], xb[4:8]))
    dx_ds = 2 * p[3] * ca.vertcat(*dtheta)
    if name == "monolithic":
        unknown, requires, bc = slice(0, n), None, ca.vertcat(*bcs)
    else:
        k = len(_BLOCKS[blocks[-1]])
        unknown, requires, bc = slice(n - k, n), (blocks[-2] if len(blocks) > 1 else None), bcs[-1]
    return Stage(
        name=name,
        states=states,
        unknown=unknown,
        requires=requires,
        rhs=ca.Function(f"{name}_rhs", [s, x, p], [dx_ds], ["s", "x", "p"], ["dx_ds"]),
        bc=ca.Function(f"{name}_bc", [xa, xb, p], [bc], ["xa", "xb", "p"], ["residual"]),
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
