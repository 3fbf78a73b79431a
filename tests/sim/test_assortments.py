"""Generated assortments, the fixed workloads and the paired interval."""

from __future__ import annotations

import math
from itertools import islice

import numpy as np
import pytest

from smartpack.items import fits_container
from smartpack.sim.assortments import (
    CLEARANCE_M,
    CRATE_M,
    FAMILIES,
    FRESH_SEEDS,
    TEST_SEEDS,
    TUNING_SEEDS,
    check_set,
    cut_items,
    fixed_workloads,
    fresh_set,
    generate_assortment,
    held_out_set,
    tuning_set,
)
from smartpack.sim.compare import paired_difference


def test_the_same_seed_gives_the_same_assortment_and_stream():
    for family in FAMILIES:
        a, b = generate_assortment(7, family), generate_assortment(7, family)
        assert a == b
        assert list(islice(a.stream(3), 50)) == list(islice(b.stream(3), 50))
        assert generate_assortment(8, family) != a
    assert generate_assortment(np.random.default_rng(5)) == generate_assortment(np.random.default_rng(5))


@pytest.mark.parametrize("family", FAMILIES)
def test_every_generated_good_fits_the_crate_every_way_it_may_rest(family):
    for seed in range(40):
        a = generate_assortment(seed, family)
        assert math.isclose(sum(g.frequency for g in a.goods), 1.0)
        for g in a.goods:
            assert g.w_m >= g.h_m > 0 and g.d_m > 0
            for w, h, d in g.faces():
                assert fits_container(w, h, d, [v - CLEARANCE_M for v in CRATE_M]), g
        for item in islice(a.stream(seed), 200):  # arrivals too, on whichever face they come
            assert fits_container(item.w_m, item.h_m, item.d_m, CRATE_M)
            assert a.is_upright(item.name) is False or item.d_m == next(g.d_m for g in a.goods if g.name == item.name)


@pytest.mark.parametrize("size_m", [(0.3, 0.2, 0.15), (0.4, 0.4, 0.4), (1.2, 0.8, 0.2)])
def test_goods_fit_other_containers_too(size_m):
    for seed in range(10):
        for family in FAMILIES:
            for g in generate_assortment(seed, family, size_m).goods:
                assert g.fits(size_m, CLEARANCE_M), (size_m, g)
    with pytest.raises(ValueError, match="expected sides above"):
        generate_assortment(0, "parcel", (0.02, 0.4, 0.3))
    with pytest.raises(ValueError, match="family must be one of"):
        generate_assortment(0, "furniture")


def test_the_families_differ_in_the_way_their_names_say():
    grocery = [g for s in range(20) for g in generate_assortment(s, "grocery").goods]
    assert any(g.d_m > 0.2 and g.w_m < 0.12 and g.upright for g in grocery)  # tall bottles, upright
    assert any(g.d_m < 0.08 and g.w_m > 0.15 and g.upright for g in grocery)  # flat trays
    cubes = [g for s in range(20) for g in generate_assortment(s, "near-cube").goods]
    assert all(max(g.w_m, g.d_m) / min(g.h_m, g.d_m) < 1.25 for g in cubes)
    for s in range(20):  # the large goods are the rare ones
        goods = generate_assortment(s, "few-large").goods
        large = [g for g in goods if g.name.startswith("large")]
        small = [g for g in goods if g.name.startswith("small")]
        assert max(g.frequency for g in large) <= min(g.frequency for g in small)


def test_streams_follow_the_frequencies():
    a = generate_assortment(3, "grocery")
    names = [it.name for it in islice(a.stream(0), 20000)]
    for g in a.goods:
        assert abs(names.count(g.name) / len(names) - g.frequency) < 0.02


def test_cut_pieces_fill_the_container_exactly():
    for seed in range(20):
        items = cut_items(CRATE_M, seed)
        assert 10 <= len(items) <= 30
        assert math.isclose(sum(i.w_m * i.h_m * i.d_m for i in items), math.prod(CRATE_M), rel_tol=1e-9)
        assert all(min(i.w_m, i.h_m, i.d_m) >= 0.05 - 1e-9 for i in items)
    assert cut_items(CRATE_M, 4) == cut_items(CRATE_M, 4)


def test_the_sets_are_fixed_named_and_disjoint():
    tune, test = tuning_set(), held_out_set()
    assert [w.name for w in tune] == [f"tune-{s}-{FAMILIES[i % 4]}" for i, s in enumerate(TUNING_SEEDS)]
    assert not set(TUNING_SEEDS) & set(TEST_SEEDS) and not (set(TUNING_SEEDS) | set(TEST_SEEDS)) & set(FRESH_SEEDS)
    assert [w.name for w in fresh_set()] == [f"fresh-{s}-{FAMILIES[i % 4]}" for i, s in enumerate(FRESH_SEEDS)]
    assert tuning_set() == tune  # fixed in code: every run the same
    assert [w.assortment for w in test] != [w.assortment for w in tune]
    names = [w.name for w in fixed_workloads()]
    assert names[:3] == ["catalog", "rs", "cut"]


def test_the_check_set_holds_chilled_goods_none_of_the_catalogs():
    (w,) = check_set()
    goods = w.assortment.goods
    assert w.name == "check-chilled" and len(goods) == 40 and (w.margin_m, w.error_m) == (0.005, 0.003)
    assert math.isclose(sum(g.frequency for g in goods), 1.0) and all(g.upright and g.w_m >= g.h_m for g in goods)
    assert all(g.fits(CRATE_M) for g in goods)
    catalog = {(round(g.w_m, 3), round(g.h_m, 3), round(g.d_m, 3)) for g in fixed_workloads()[0].assortment.goods}
    assert not catalog & {(round(g.w_m, 3), round(g.h_m, 3), round(g.d_m, 3)) for g in goods}
    assert check_set() == [w]


def test_a_container_holds_more_than_fits():
    for w in tuning_set()[:4] + fixed_workloads()[:2] + check_set():
        items = w.container_items(0)
        assert sum(i.w_m * i.h_m * i.d_m for i in items) > math.prod(w.container_size_m)
        assert w.container_items(0) == items


def test_paired_interval_by_hand():
    a = [0.50, 0.60, 0.55, 0.70]
    b = [0.45, 0.50, 0.55, 0.60]
    # d = 0.05, 0.10, 0.00, 0.10: mean 0.0625; sample variance ((-0.0125)^2 + 0.0375^2 + 0.0625^2
    # + 0.0375^2) / 3 = 0.006875 / 3; t_{0.975, 3} = 3.182446.
    half = 3.182446 * math.sqrt(0.006875 / 3) / 2
    d = paired_difference(a, b)
    assert d.n == 4
    assert d.mean == pytest.approx(0.0625)
    assert d.low == pytest.approx(0.0625 - half, abs=1e-6)
    assert d.high == pytest.approx(0.0625 + half, abs=1e-6)
    assert d.significant is False  # 0.0625 - 0.0762 < 0


def test_paired_interval_edges():
    same = paired_difference([0.5, 0.6, 0.7], [0.4, 0.5, 0.6])
    assert (same.low, same.high) == pytest.approx((0.1, 0.1)) and same.significant
    one = paired_difference([0.5], [0.4])
    assert one.mean == pytest.approx(0.1) and math.isnan(one.low)
    with pytest.raises(ValueError, match="equally long"):
        paired_difference([0.1, 0.2], [0.1])
