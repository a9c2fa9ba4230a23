"""The full stress field in the gap by a characteristic net, and Johanson's criterion on it.

:func:`solve_full` marches a characteristic net (:mod:`hoppercas.methods.net`) downwards from data on
a top curve; :func:`size_full` applies Johanson's criterion to that field under several top data and
reports their spread and a verdict.  docs/fullfield.md derives and measures everything.

* :mod:`~hoppercas.tasks.fullfield.data` — the top data (:class:`TopDatum`) and their fields;
* :mod:`~hoppercas.tasks.fullfield.field` — the top curve, the net, :class:`FullField`, :func:`solve_full`;
* :mod:`~hoppercas.tasks.fullfield.johanson` — Johanson's curves through a field (both definitions);
* :mod:`~hoppercas.tasks.fullfield.modes` — the march linearised about a net: the homogeneous modes'
  exponents (:class:`ModeExponents`, :class:`ModeExponentEstimate`);
* :mod:`~hoppercas.tasks.fullfield.sizing` — :func:`size_full`, :class:`FullSizing`: N and 2N, the spread
  over the top data, the growth exponents, the verdict.
"""

from hoppercas.tasks.fullfield.data import CLOSURES, DEFAULT_TOPS, TopDatum
from hoppercas.tasks.fullfield.field import DEFAULT_N, DEFAULT_RC, FullField, solve_full
from hoppercas.tasks.fullfield.johanson import series_W_over_R
from hoppercas.tasks.fullfield.modes import ModeExponentEstimate, ModeExponents, estimate_modes, measure_modes
from hoppercas.tasks.fullfield.sizing import (RC_LADDER, VERDICT_PERCENT, FullSizing, FullSizingByDatum,
                                              mode_exponent, size_full)

__all__ = ["TopDatum", "CLOSURES", "FullField", "FullSizing", "FullSizingByDatum", "solve_full", "size_full",
           "series_W_over_R", "DEFAULT_TOPS", "DEFAULT_N", "DEFAULT_RC", "RC_LADDER", "VERDICT_PERCENT",
           "mode_exponent", "ModeExponents", "ModeExponentEstimate", "measure_modes", "estimate_modes"]
