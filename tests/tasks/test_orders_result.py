"""Order-generic sizing results: ``result.orders[k]`` (r*, R, W, W/R, r_w, status per order) of a
SizingResult and of an ExpansionSizing, the ``*_order0`` / ``*_order1`` and ``*_by_order`` aliases,
the JSON form, and ``size_insert(order=K)`` exposing K + 1 orders whichever method answered."""

import dataclasses
import math

import pytest

from hoppercas import Hopper, Material, Status
from hoppercas.model import geometry
from hoppercas.results import ORDER_SIZE_KEYS, OrderSizing
from hoppercas.tasks.expansion import ExpansionSizing, size_by_order
from hoppercas.tasks.sizing import SIZE_KEYS, SizingResult, size_insert
from hoppercas.testing import family

TYPICAL = (Material(40, mu=0.2), Hopper(30))
ALIASES = ("r_star", "r_wall", "R", "W", "W_over_R")


def _assert_aliases(res):
    for k in (0, 1):
        for name in ALIASES:
            assert getattr(res, f"{name}_order{k}") == getattr(res.orders[k], name), (k, name)
    d = res.as_dict()
    for k in (0, 1):
        for key in SIZE_KEYS:
            assert d[f"{key}_order{k}"] == d["orders"][k][key] == getattr(res.orders[k], key)
    assert [o["order"] for o in d["orders"]] == list(range(len(res.orders)))
    assert [o["status"] for o in d["orders"]] == [int(o.status) for o in res.orders]
    assert res.sizes_by_order(len(res.orders) - 1) == tuple(o.sizes() for o in res.orders)


def _assert_geometry(res, order):
    o = res.orders[order]
    R, W, ratio = geometry.insert_geometry(o.r_star, res.hopper.theta_w_rad, res.hopper.a)
    assert (o.R, o.W) == (R, W) and o.W_over_R == pytest.approx(ratio, rel=1e-12)


@pytest.mark.parametrize("method", ["fast", "shooting"])
def test_orders_0_and_1_are_the_alias_fields(method):
    res = size_insert(*TYPICAL, method=method)
    assert res.success and len(res.orders) == 2 and res.expansion is None
    assert [o.order for o in res.orders] == [0, 1] and all(o.status is Status.OK for o in res.orders)
    assert all(o.reason is None for o in res.orders)
    _assert_aliases(res)
    for k in (0, 1):
        _assert_geometry(res, k)
    assert res.W_over_R_by_order == (res.W_over_R_order0, res.W_over_R_order1)


def _assert_expansion_orders(res, K):
    e = res.expansion
    assert isinstance(e, ExpansionSizing) and e.order == K
    assert len(res.orders) == len(e.orders) == K + 1
    assert [o.order for o in res.orders] == list(range(K + 1))
    for k in range(2, K + 1):
        assert res.orders[k] == e.orders[k]
        assert (res.orders[k].r_star, res.orders[k].W_over_R, res.orders[k].R, res.orders[k].W,
                res.orders[k].r_wall) == (e.r_star_by_order[k], e.W_over_R_by_order[k], e.R_by_order[k],
                                          e.W_by_order[k], e.r_wall_by_order[k])
        assert res.orders[k].status is e.statuses_by_order[k] and res.orders[k].reason == e.reasons_by_order[k]
    assert res.W_over_R_by_order == (res.W_over_R_order0, res.W_over_R_order1, *e.W_over_R_by_order[2:])
    d = res.as_dict()
    assert len(d["orders"]) == K + 1 and d["W_over_R_by_order"] == [o["W_over_R"] for o in d["orders"]]
    assert d["r_star_by_order"] == [o["r_star"] for o in d["orders"]]
    ed = e.as_dict()
    assert ed["orders"] == [o.as_dict() for o in e.orders]
    for key in ("r_star", "W_over_R", "R", "W", "r_wall"):
        assert ed[f"{key}_by_order"] == [o[key] for o in ed["orders"]]
    assert ed["reasons_by_order"] == [o["reason"] for o in ed["orders"]]
    _assert_aliases(res)


@pytest.mark.parametrize("method", ["fast-only", "shooting"])
def test_size_insert_order_3_exposes_four_orders(method):
    res = size_insert(*TYPICAL, method=method, order=3)
    assert res.success
    _assert_expansion_orders(res, 3)
    assert res.expansion.method == ("fast" if method == "fast-only" else "shooting")
    assert all(o.status is Status.OK and o.r_star is not None for o in res.orders)
    for k in range(4):
        _assert_geometry(res, k)
    # the orders are the expansion's own sizes: the reference's to 1e-8 whichever method answered
    ref = size_by_order(*TYPICAL, order=3, method="shooting")
    for k in range(4):
        assert res.orders[k].W_over_R == pytest.approx(ref.orders[k].W_over_R, rel=1e-8)


def test_size_insert_order_2_by_the_nlp():
    res = size_insert(*TYPICAL, method="nlp", order=2)
    assert res.success and res.expansion.method == "nlp"
    _assert_expansion_orders(res, 2)


def test_an_order_the_fast_path_does_not_answer_has_its_status_and_reason():
    # δ = 30°, μ = 0.2, θW = 40°: order 2's downstream curve breaks down (the reference agrees)
    res = size_insert(Material(30, mu=0.2), Hopper(40), order=3, method="fast-only")
    assert res.success and [o.status for o in res.orders[:2]] == [Status.OK, Status.OK]
    o2 = res.orders[2]
    assert o2.status is Status.BREAKDOWN and o2.r_star is None and o2.W_over_R is None
    assert o2.reason and "admissible" in o2.reason
    assert res.expansion.statuses_by_order[2] is Status.BREAKDOWN
    _assert_expansion_orders(res, 3)


def test_statuses_by_order_of_the_reference():
    e = size_by_order(Material(30, mu=0.2), Hopper(40), order=2, method="shooting")
    assert e.status is Status.BREAKDOWN
    assert e.statuses_by_order[:2] == (Status.OK, Status.OK) and e.statuses_by_order[2] is Status.BREAKDOWN
    assert e.orders[2].reason == e.reasons_by_order[2] and e.orders[2].reason in e.message


def test_order1_breakdown_is_the_order_status():
    s = [x for x in family("sizing") if x.expect == "order1_undefined"][0]
    res = size_insert(*s.build(), method="shooting")
    assert res.status is Status.BREAKDOWN
    assert res.orders[0].status is Status.OK and res.orders[0].r_star is not None
    o1 = res.orders[1]
    assert o1.status is Status.BREAKDOWN and o1.r_star is None and o1.R is None and o1.W_over_R is None
    assert o1.reason == res.message
    _assert_aliases(res)


def test_no_solution_is_every_order_status():
    res = size_insert(*family("special")[2].build(), method="shooting")
    assert res.status is Status.NO_SOLUTION
    assert [o.status for o in res.orders] == [Status.NO_SOLUTION] * 2
    assert all(o.r_star is None and o.reason == res.message for o in res.orders)
    assert res.as_dict()["orders"][1]["status_name"] == "NO_SOLUTION"


def test_the_aliases_still_construct_and_replace():
    material, hopper = TYPICAL
    res = SizingResult(method="x", characteristics="stress", status=Status.OK, message="m", material=material,
                       hopper=hopper, r_star_order0=0.7, r_star_order1=0.6, r_wall_order0=1.2, r_wall_order1=0.9)
    assert (res.r_star_order0, res.r_wall_order1) == (0.7, 0.9)
    assert res.orders[1] == OrderSizing.of(1, 0.6, 0.9, hopper)
    moved = dataclasses.replace(res, r_star_order1=0.61)
    assert moved.orders[0] is res.orders[0] and moved.r_star_order1 == 0.61 and moved.r_wall_order1 == 0.9
    assert moved.W_over_R_order1 == geometry.w_over_r(0.61, hopper.theta_w_rad, hopper.a)
    failed = dataclasses.replace(res, status=Status.NOT_CONVERGED, message="gave up", r_star_order1=None)
    assert failed.orders[1].status is Status.NOT_CONVERGED and failed.orders[1].reason == "gave up"
    assert failed.W_over_R_order1 is None and failed.orders[0].status is Status.OK
    # the per-order status follows the result's: a breakdown verdict replaces a solver's failure
    broken = dataclasses.replace(failed, status=Status.BREAKDOWN, message="curve turns radial")
    assert broken.orders[1].status is Status.BREAKDOWN and broken.orders[1].reason == "curve turns radial"
    assert dataclasses.replace(res) == res


def test_order_sizing_of():
    hopper = Hopper(25, a=1.7)
    o = OrderSizing.of(2, 0.5, 1.1, hopper)
    assert o.success and (o.R, o.W, o.W_over_R) == geometry.insert_geometry(0.5, hopper.theta_w_rad, hopper.a)
    assert OrderSizing.of(2, 0.5, 1.1, hopper, W_over_R=0.25).W_over_R == 0.25
    undefined = OrderSizing.of(3, None, None, hopper, Status.BREAKDOWN, "why")
    assert not undefined.success and undefined.sizes() == (None,) * 5 and undefined.reason == "why"
    assert OrderSizing.of(3, None, None, hopper).status is Status.NOT_CONVERGED  # undefined is never OK
    assert SIZE_KEYS == ORDER_SIZE_KEYS and list(o.as_dict())[3:8] == list(ORDER_SIZE_KEYS)
    assert math.isclose(o.as_dict()["W"], 1.0 * math.sin(hopper.theta_w_rad))
