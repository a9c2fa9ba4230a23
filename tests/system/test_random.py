"""Seeded random designs over the whole valid range: every method against the shooting reference.

Each design must give, from every method of the ladder, an answer equal to shooting's within the
relative tolerance, or the same physical status (a property of the equations); ``auto`` may never
report "not converged" where the reference answers.  Where the reference itself gives up (Newton
stalled), an answer stands only if it passes the independent re-check.  Every disagreement is printed with its
parameters.  ``HOPPERCAS_RANDOM_DESIGNS`` sets the count (default 60: the quick subset runs the first 6,
the full suite the rest too, marked slow).
"""

import functools
import math
import os
import sys

import numpy as np
import pytest

from hoppercas import Hopper, Material, Status, size_insert
from hoppercas.testing import rel_error
from hoppercas.verification import recheck_sizing

N_DESIGNS = int(os.environ.get("HOPPERCAS_RANDOM_DESIGNS", "60"))
RNG = np.random.default_rng(20261215)
DESIGNS = [(float(d), float(f * d), float(t)) for d, f, t in
           zip(RNG.uniform(10, 60, N_DESIGNS), RNG.uniform(0, 1, N_DESIGNS), RNG.uniform(5, 60, N_DESIGNS))]
RTOL = 1e-8


@functools.lru_cache(maxsize=None)
def _reference(design):
    delta, phi, theta_w = design
    return size_insert(Material(delta, wall_friction=phi), Hopper(theta_w), method="shooting")


def _compare(design, method):
    """Disagreements of ``method`` with shooting on one design, as strings (empty: agree)."""
    delta, phi, theta_w = design
    m, h = Material(delta, wall_friction=phi), Hopper(theta_w)
    ref = _reference(design)
    res = size_insert(m, h, method=method)
    where = f"delta={delta:.4f}, wall_friction={phi:.4f}, half_angle={theta_w:.4f}, method={method}"
    problems = []
    # Where the reference gives up (NOT_CONVERGED: Newton stalled, not a property of the equations), an
    # answer of the ladder's other rungs stands if it passes the independent re-check: whether a rung
    # before the reference is reached within auto's budget may depend on the machine's speed.
    reference_gave_up = ref.status is Status.NOT_CONVERGED and res.status is Status.OK
    if reference_gave_up:
        ok, worst, why = recheck_sizing(res)
        if not ok:
            problems.append(f"{where}: OK where shooting gave up ({ref.message[:120]}), and the re-check fails: {why}")
    elif res.status is not ref.status:  # every method ends with the reference: no give-up allowed
        problems.append(f"{where}: status {res.status.name} ({res.message[:120]}) vs shooting "
                        f"{ref.status.name} ({ref.message[:120]})")
    for key in ("W_over_R_order0", "W_over_R_order1"):
        a, b = getattr(res, key), getattr(ref, key)
        if a is not None and b is not None and not rel_error(a, b) <= RTOL:
            problems.append(f"{where}: {key} {a!r} vs shooting {b!r} (relative {rel_error(a, b):.2g})")
        if a is not None and b is None and not reference_gave_up:
            problems.append(f"{where}: {key} = {a!r} where shooting has none ({ref.message[:120]})")
    return problems


def _check(designs):
    problems = [p for d in designs for method in ("auto", "fast") for p in _compare(d, method)]
    for p in problems:
        print(p)
    assert not problems, "\n".join(problems)


#: The quick subset's designs: the first QUICK (the full suite runs the rest in the chunks below).
QUICK = 6
#: The other designs in chunks of this many, one test each (so that parallel workers share them).
CHUNK = 10


@pytest.mark.slow
@pytest.mark.parametrize("start", range(QUICK, N_DESIGNS, CHUNK))
def test_random_designs_agree_with_shooting(start):
    """The designs after the quick subset's (60 in all by default, in chunks), every method: the full
    suite's randomised check."""
    _check(DESIGNS[start:start + CHUNK])


def test_a_handful_of_random_designs_agree_with_shooting():
    """The quick subset's share of the randomised check."""
    _check(DESIGNS[:QUICK])


def test_the_comparison_catches_a_wrong_answer(monkeypatch):
    """A solver that is off by 1e-6 relative (or gives up everywhere) makes the comparison fail."""
    import dataclasses

    import hoppercas.tasks.sizing as sizing

    real = sizing.SizingSolver.solve

    def off(self, material, hopper, **kw):
        res = real(self, material, hopper, **kw)
        if self.ladder.rungs[0].method == "shooting" or res.r_star_order1 is None:
            return res
        return dataclasses.replace(res, r_star_order1=res.r_star_order1 * (1 + 1e-6))

    monkeypatch.setattr(sizing.SizingSolver, "solve", off)
    assert _compare((40.0, 23.0, 35.0), "auto")

    def gives_up(self, material, hopper, **kw):
        res = real(self, material, hopper, **kw)
        if self.ladder.rungs[0].method == "shooting":
            return res
        return dataclasses.replace(res, status=Status.NOT_CONVERGED, r_star_order1=None)

    monkeypatch.setattr(sizing.SizingSolver, "solve", gives_up)
    assert _compare((40.0, 23.0, 35.0), "auto")

    # where the reference gives up, a wrong answer still fails (the re-check), a right one passes
    design = (40.0, 23.0, 35.0)
    gave_up = dataclasses.replace(_reference(design), status=Status.NOT_CONVERGED, r_star_order1=None)
    monkeypatch.setattr(sys.modules[__name__], "_reference", lambda d: gave_up)
    monkeypatch.setattr(sizing.SizingSolver, "solve", real)
    assert not _compare(design, "auto")
    monkeypatch.setattr(sizing.SizingSolver, "solve", off)
    assert _compare(design, "auto")


INVALID = [
    ("delta", lambda v: Material(v, wall_friction=0.0), [-5.0, 0.0, 90.0, 91.0, math.nan, math.inf]),
    ("wall_friction", lambda v: Material(30.0, wall_friction=v), [-0.1, 30.01, 45.0, math.nan]),
    ("mu", lambda v: Material(30.0, mu=v), [-1.0, 0.58, 2.0, math.inf]),
    ("insert_mu", lambda v: Material(30.0, mu=0.1, insert_mu=v), [-0.5, 0.6]),
    ("half_angle", lambda v: Hopper(v), [0.0, -10.0, 90.0, 120.0, math.nan]),
    ("a", lambda v: Hopper(30.0, a=v), [0.0, -1.0, math.inf]),
]


@pytest.mark.parametrize("name,make,values", INVALID, ids=[c[0] for c in INVALID])
def test_invalid_inputs_name_the_parameter(name, make, values):
    extra = list(RNG.uniform(-1e3, -1e-3, 2)) if name in ("a", "mu") else []
    for v in values + extra:
        with pytest.raises(ValueError, match=rf"^{name} "):
            make(v)


@pytest.mark.parametrize("bad", [True, 1 + 2j, None, "30", [30.0]])
def test_wrong_types_are_refused(bad):
    with pytest.raises(ValueError, match="^delta "):
        Material(bad, wall_friction=0.0)
    with pytest.raises(ValueError, match="^half_angle "):
        Hopper(bad)
