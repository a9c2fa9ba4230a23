"""The characteristic net for the full stress equations (2.6)–(2.8) with a hoop-stress closure.

* :mod:`~hoppercas.methods.net.local` — the equations at a point (from the project's one statement,
  :func:`hoppercas.model.expansion.equation_terms`), characteristics, compatibility relations and the
  local step (interior and wall nodes), as CasADi Functions;
* :mod:`~hoppercas.methods.net.march` — marching rows of the net downwards from a top curve, each row
  regridded, a few rows per call of one compiled Function;
* :mod:`~hoppercas.methods.net.top` — the top curve's steps with a series datum, compiled;
* :mod:`~hoppercas.methods.net.series` — the expansion in r/a under the same closure, to any order;
* :mod:`~hoppercas.methods.net.jenike` — Jenike's radial field of the bare hopper, as a top datum;
* :mod:`~hoppercas.methods.net.fastcall` — low-overhead calls and compilation of the hot Functions.

The task is :mod:`hoppercas.tasks.fullfield` (docs/fullfield.md).
"""
