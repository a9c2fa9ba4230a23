"""The fast path above order 2: orders 0 … K from one compiled call, each order against the shooting
reference (relative error, with the fast path's own estimate), and the order-generic parts."""

import math

import numpy as np
import pytest

from hoppercas import Hopper, Material, size_insert
from hoppercas import testing as problems
from hoppercas.methods import fast as F
from hoppercas.methods.fast import FastSizing
from hoppercas.methods.fast import unknowns as fast_unknowns
from hoppercas.model.parameters import parameter_vector
from hoppercas.tasks.expansion import size_by_order

K = 4
#: The sizing designs of problems/ checked at every order (the Fig. 4.7 corners, Fig. 4.8's
#: frictions, the design whose order-1 curves break down while orders 2 and 4 are defined).
NAMES = ("fig47_delta30_tw20", "fig47_delta30_tw40", "fig47_delta40_tw40", "fig48_delta40_mu0.5",
         "size_scaled_a", "size_order1_breakdown")
DESIGNS = [s for s in problems.family("sizing") if s.name in NAMES]


@pytest.fixture(scope="module")
def fast_k():
    return FastSizing("stress", order=K)


@pytest.fixture(scope="module")
def references():
    return {s.name: size_by_order(*s.build(), order=K, method="shooting") for s in DESIGNS}


def test_shooting_unknowns_are_derived_from_the_boundary_rows():
    expected = {"order0": ("sigma0",), "order1": ("w", "z"), "sizing_stress": ("ln_r_up0", "ln_r_up1"),
                "velocity1": ("v_r0", "v_r1"), "order2": ("w2", "z2"), "sizing_order2_stress": ("ln_r_up2",),
                "velocity2": ("v_r2",), "order3": ("w3", "z3"), "sizing_order3_velocity": ("ln_r_up3",)}
    for name, unknowns in expected.items():
        assert fast_unknowns.shooting_unknowns(name) == unknowns, name
    assert [fast_unknowns.is_linear(n) for n in ("order0", "order1", "velocity1", "order2", "velocity2", "sizing_stress")] == \
        [False, True, True, True, True, False]


def test_every_order_against_the_reference(fast_k, references):
    """Where the reference defines W/R_k and the fast path answers it: within 1e-8 relative and within the
    fast path's own estimate (plus a floor for the reference's own error); where the reference finds
    order k undefined, the fast path does not answer it; where the fast path declines an order the
    reference defines, it says so (an estimate or Newton), never a physical verdict."""
    answered = defined = 0
    for scenario in DESIGNS:
        ref = references[scenario.name]
        out = fast_k.solve(parameter_vector(*scenario.build()))
        assert len(out.status_by_order) == K + 1 and [part.order for part in out.higher] == list(range(2, K + 1))
        for k in range(K + 1):
            exact, code = ref.W_over_R_by_order[k], out.status_by_order[k]
            if exact is None:
                assert code != F.OK and math.isnan(out.W_over_R[k]), (scenario.name, k)
                continue
            defined += 1
            if code != F.OK:
                # orders 0 and 1 share one status: a breakdown of order 1's curves leaves order 0 to the ladder
                shared = k == 0 and code == F.BREAKDOWN and ref.W_over_R_by_order[1] is None
                assert shared or code in (F.ESTIMATE, F.NOT_CONVERGED), (scenario.name, k, F.status_name(code))
                defined -= shared
                continue
            answered += 1
            error = abs(out.W_over_R[k] - exact)
            assert error <= 1e-8 * abs(exact), (scenario.name, k, error / abs(exact))
            assert error <= max(out.estimates[k], 1e-10 * abs(exact)), (scenario.name, k, error, out.estimates[k])
    assert answered == defined  # measured: every order the reference defines (order 0 aside, above)


def test_orders_0_to_k_minus_1_are_the_same_numbers_at_every_order():
    # on one first grid (the default steps grow with the order: the next test)
    p = parameter_vector(Material(40, mu=0.2), Hopper(30))
    settings = F.FixedStepShooting(steps=F.DEFAULT_STEPS)
    outs = {k: FastSizing("stress", settings, order=k).solve(p) for k in (1, 2, 3, K)}
    for k, out in outs.items():
        assert out.status_by_order == (F.OK,) * (k + 1), (k, out.reason_by_order)
        below = outs[1] if k == 1 else outs[k - 1] if k - 1 in outs else outs[2]
        n = min(below.order, k) + 1
        assert np.array_equal(out.W_over_R[:n], below.W_over_R[:n]), k
        assert np.array_equal(out.nodes, outs[1].nodes) and np.array_equal(out.grid, outs[1].grid)


def test_the_default_first_grid_grows_with_the_order_and_the_orders_below_agree_within_their_estimates():
    p = parameter_vector(Material(40, mu=0.2), Hopper(30))
    one = FastSizing("stress").solve(p)
    for k in (2, 3, K):
        fast = FastSizing("stress", order=k)
        assert fast.steps == F.default_steps(k) == F.STEPS_BY_ORDER[k] and fast.settings.steps is None
        out = fast.solve(p)
        assert out.status_by_order == (F.OK,) * (k + 1) and out.steps == fast.steps, (k, out.reason_by_order)
        gap = np.abs(out.W_over_R[:2] - one.W_over_R[:2])
        assert np.all(gap <= out.estimates[:2] + one.estimates[:2]) and np.all(gap <= 1e-8 * np.abs(one.W_over_R[:2])), k
    assert [F.default_steps(k) for k in F.ORDERS] == sorted(F.default_steps(k) for k in F.ORDERS)
    assert F.default_steps(1) == F.default_steps(2) == F.DEFAULT_STEPS


def test_velocity_singular_at_order_2_is_singular_above():
    # psi0 reaches 45 deg in the gap (a stagnant zone): the velocities, hence every order >= 2, are undefined
    out = FastSizing("stress", order=K).solve(parameter_vector(Material(40, wall_friction=36), Hopper(30)))
    assert out.success
    assert all(part.status == F.VELOCITY_SINGULAR for part in out.higher), out.reason_by_order
    assert all(math.isnan(x) for x in out.W_over_R[2:])


def test_warm_start_carries_every_order(fast_k):
    p = parameter_vector(Material(40, mu=0.2), Hopper(30))
    near = fast_k.solve(parameter_vector(Material(40, mu=0.205), Hopper(30)))
    cold, warm = fast_k.solve(p), fast_k.solve(p, near)
    assert cold.status_by_order == warm.status_by_order == (F.OK,) * (K + 1)
    assert np.all(np.abs(warm.W_over_R - cold.W_over_R) <= np.maximum(warm.estimates, cold.estimates) * 2)
    assert warm.higher[0].reused_stress
    u = fast_k.function.default_guess(p)
    assert u.size == 5 + K - 1 and np.isnan(u[5:]).all()


def test_size_insert_fast_only_answers_order_3_by_the_fast_path_alone():
    material, hopper = Material(40, mu=0.2), Hopper(30)
    res = size_insert(material, hopper, order=3, method="fast-only")
    assert res.answered_by == "fast" and [a.method for a in res.attempts] == ["fast"]
    assert res.expansion.method == "fast" and res.expansion.success
    ref = size_by_order(material, hopper, order=3, method="shooting")
    for k in range(4):
        assert abs(res.expansion.W_over_R_by_order[k] - ref.W_over_R_by_order[k]) <= 1e-8 * ref.W_over_R_by_order[k]


def test_size_insert_fast_only_reports_an_order_it_does_not_answer():
    # delta 30, mu 0.2, theta_W 40: order 2's downstream curve breaks down (the reference agrees)
    res = size_insert(Material(30, mu=0.2), Hopper(40), order=3, method="fast-only")
    assert res.success and res.answered_by == "fast"
    e = res.expansion
    assert e.method == "fast" and e.status.name == "BREAKDOWN" and e.W_over_R_by_order[2] is None
    assert e.reasons_by_order[2] and "admissible" in e.reasons_by_order[2]
