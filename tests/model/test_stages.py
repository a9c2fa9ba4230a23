"""The stage catalogue (hoppercas.model.stages.CATALOGUE): one key per stage, and the name functions
are lookups in it."""

from __future__ import annotations

import pytest

from hoppercas.model import equations, expansion
from hoppercas.model.stages import (CATALOGUE, STAGE_KINDS, STAGE_NAMES, STAGE_VARIANTS, StageKey,
                                    order_stage_name, sizing_order_stage_name, sizing_stage_name,
                                    sizing_upto_stage_name, stage, stage_key, stage_name, trace_stage_name)

ORDERS = range(expansion.MAX_ORDER + 1)
CHARACTERISTICS = equations.CHARACTERISTIC_KINDS


def _by_name_function(key: StageKey) -> str | None:
    """The name a name function gives for ``key`` (None for the two stages no name function reaches)."""
    kind, order, chars, variant = key
    if kind in ("stress", "velocity") and variant == "":
        return order_stage_name(kind, order)
    if kind == "sizing_order":
        return sizing_order_stage_name(chars, order)
    if kind == "sizing_upto" and variant == "":
        return sizing_upto_stage_name(chars, order)
    if kind == "sizing_upto":
        return sizing_stage_name(chars, order, monolithic=variant == "monolithic")
    if kind == "trace":
        return trace_stage_name(chars, order, variant)
    return None


def test_the_catalogue_is_a_bijection_onto_the_stage_names():
    assert len(CATALOGUE) == len(STAGE_NAMES)
    assert sorted(CATALOGUE.values()) == sorted(STAGE_NAMES)
    assert len(set(CATALOGUE.values())) == len(CATALOGUE)
    for key, name in CATALOGUE.items():
        assert stage_name(*key) == name
        assert stage_key(name) == key
    for name in STAGE_NAMES:
        assert CATALOGUE[stage_key(name)] == name


def test_every_key_is_well_formed():
    for key in CATALOGUE:
        assert isinstance(key, StageKey)
        assert key.kind in STAGE_KINDS and key.variant in STAGE_VARIANTS
        assert isinstance(key.order, int) and not isinstance(key.order, bool) and key.order in ORDERS
        if key.kind in ("stress", "velocity"):
            assert key.characteristics is None and key.variant in ("", "named", "monolithic")
        else:
            assert key.characteristics in CHARACTERISTICS
        assert (key.kind == "trace") == (key.variant in ("down", "up"))


def test_the_name_functions_agree_with_the_catalogue():
    reached = {}
    for key, name in CATALOGUE.items():
        by_function = _by_name_function(key)
        if by_function is not None:
            assert by_function == name, key
            reached[key] = name
    # only the two field stages of orders 0 and 1 by name have no name function of their own
    assert {CATALOGUE[k] for k in set(CATALOGUE) - set(reached)} == {"velocity", "monolithic"}
    assert stage_name("velocity", 1, None, "named") == "velocity"
    assert stage_name("velocity", 1, None, "monolithic") == "monolithic"


def test_the_name_functions_cover_their_domain_and_keep_the_names():
    """Over their whole domain the name functions give registered stages with the names as they are
    (the names name the CasADi Functions and so the cached generated code)."""
    for k in ORDERS:
        assert order_stage_name("stress", k) == f"order{k}"
        assert order_stage_name("velocity", k) == f"velocity{k}"
        for c in CHARACTERISTICS:
            assert sizing_order_stage_name(c, k) == f"sizing_order{k}_{c}"
            assert sizing_upto_stage_name(c, k) == f"sizing_upto{k}_{c}"
    for c in CHARACTERISTICS:
        assert sizing_stage_name(c) == sizing_stage_name(c, 1, True) == f"sizing_{c}_monolithic"
        assert sizing_stage_name(c, 1, monolithic=False) == f"sizing_{c}"
        assert sizing_stage_name(c, 0, monolithic=True) == f"sizing0_{c}_monolithic"
        assert sizing_stage_name(c, 0, monolithic=False) == f"sizing0_{c}"
        for order in (0, 1):
            for curve in ("down", "up"):
                assert trace_stage_name(c, order, curve) == f"trace_{c}{order}_{curve}"


def test_the_keys_say_what_the_stages_solve():
    """Each key's kind, order and variant agree with the stage's unknowns, free scalars and the stage it
    requires (orders ≤ 2: cheap to build)."""
    for key, name in CATALOGUE.items():
        if key.order > 2:
            continue
        st = stage(name)
        k = key.order
        unknown = st.states[st.unknown]
        if key.variant == "monolithic":
            assert st.requires is None and st.unknown.start == 0
        elif key.kind in ("sizing_order", "sizing_upto", "trace"):
            assert st.requires == stage_name("stress", k)
        elif key.kind == "velocity":
            assert st.requires == stage_name("stress", k)
        elif k > 0:
            assert st.requires == (stage_name("stress", 0) if k == 1 else stage_name("velocity", k - 1))
        else:
            assert st.requires is None
        curves = tuple(f"ln_r_{side}{j}" for j in range(k + 1) for side in ("down", "up"))
        if key.kind == "sizing_order":
            assert st.free == (f"r_star{k}",) and unknown == curves[-2:]
        elif key.kind == "sizing_upto":
            assert st.free == tuple(f"r_star{j}" for j in range(k + 1)) and unknown[-len(curves):] == curves
        elif key.kind == "trace":
            assert st.free == () and unknown == (f"ln_r_{key.variant}{k}",)
        else:
            assert st.free == () and not any(s.startswith("ln_r_") for s in st.states)


def test_the_catalogue_is_read_only_and_rejects_unknown_keys():
    with pytest.raises(TypeError):
        CATALOGUE[StageKey("stress", 7)] = "order7"  # type: ignore[index]
    with pytest.raises(ValueError, match="no 'stress' stage of order 7"):
        stage_name("stress", 7)
    with pytest.raises(ValueError, match="kind must be one of"):
        stage_name("density", 0)
    with pytest.raises(ValueError, match="stage must be one of"):
        stage_key("order7")
    with pytest.raises(ValueError, match="orders must be 0 or 1"):
        sizing_stage_name("stress", 2)
    with pytest.raises(ValueError, match="characteristics must be one of"):
        sizing_order_stage_name("slip", 1)
    with pytest.raises(ValueError, match="order must be an integer"):
        order_stage_name("stress", expansion.MAX_ORDER + 1)
    with pytest.raises(ValueError, match="curve must be"):
        trace_stage_name("stress", 0, "sideways")
