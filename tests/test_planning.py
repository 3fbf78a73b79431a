"""A_f, eq. (1) and the planners on hand-made height maps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from smartpack.domain import Item
from smartpack.heightmap import HeightMap
from smartpack.planning import PLANNERS, get_planner
from smartpack.planning.cost import footprint_cells, orientations, segments, window_max
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.lookahead import CoarseMap, LookaheadParams, _BasePlanner
from smartpack.planning.smart import SmartParams, plan_smart, ranked_positions
from smartpack.planning.support import inner_offsets, padded_heights, rests_stably
from smartpack.station import PlanningConfig

CRATE = (0.6, 0.4, 0.3)
R = 0.002


def flat(value: float = 0.0, size=CRATE, r: float = R) -> np.ndarray:
    return np.full((int(round(size[1] / r)), int(round(size[0] / r))), value, np.float32)


def cells(a_m: float, b_m: float, r: float = R) -> slice:
    return slice(int(round(a_m / r)), int(round(b_m / r)))


def random_scene(seed: int, r: float = R) -> np.ndarray:
    """A crate with a few axis-aligned blocks of random size and height."""
    rng = np.random.default_rng(seed)
    h = flat(r=r)
    for _ in range(rng.integers(2, 7)):
        w, d = rng.uniform(0.05, 0.25, 2)
        x, y = rng.uniform(0, CRATE[0] - w), rng.uniform(0, CRATE[1] - d)
        top = rng.uniform(0.02, 0.2)
        win = h[cells(y, y + d, r), cells(x, x + w, r)]
        win[...] = np.maximum(win, top)
    return h


def grown_window(hm: HeightMap, p, margin_m: float) -> tuple[slice, slice]:
    """The cells the placement's footprint, grown by the margin, touches."""
    sx, sy = p.footprint_m
    r = hm.resolution_m
    x0, x1 = p.x_m - sx / 2 - margin_m, p.x_m + sx / 2 + margin_m
    y0, y1 = p.y_m - sy / 2 - margin_m, p.y_m + sy / 2 + margin_m
    return (
        slice(math.floor(y0 / r + 1e-6), math.ceil(y1 / r - 1e-6)),
        slice(math.floor(x0 / r + 1e-6), math.ceil(x1 / r - 1e-6)),
    )


@pytest.mark.parametrize("kx, ky", [(1, 1), (3, 2), (7, 5), (12, 20)])
def test_window_max_is_the_brute_force_maximum(kx, ky):
    h = np.random.default_rng(kx * 31 + ky).random((23, 29)).astype(np.float32)
    M = window_max(h, kx, ky)
    assert M.shape == (23 - ky + 1, 29 - kx + 1)
    brute = np.array([[h[i : i + ky, j : j + kx].max() for j in range(M.shape[1])] for i in range(M.shape[0])])
    np.testing.assert_array_equal(M, brute)


def test_footprint_cells_round_up_and_grow_by_the_margin():
    assert footprint_cells(0.100, 0.0, 0.002) == 50
    assert footprint_cells(0.100, 0.005, 0.002) == 55
    assert footprint_cells(0.1001, 0.0, 0.002) == 51


def test_A_f_empty_means_no_placement():
    # Every position is covered at 0.25 m: an item 0.1 m deep would rise to 0.35 m > H_max.
    hm = HeightMap(flat(0.25), R, CRATE)
    for name, plan in PLANNERS.items():
        p = plan(hm, Item(0.1, 0.1, 0.1), PlanningConfig(), rng=0)
        assert not p and "no feasible placement" in p.reason, name


def test_exact_finds_the_lowest_quantised_h_thres_and_the_eq1_cost():
    # A floor at 34 mm with a 100 mm block in one corner; literal eq. (1): no walls.
    h = flat(0.034)
    h[cells(0.0, 0.1), cells(0.0, 0.1)] = 0.100
    hm = HeightMap(h, R, CRATE)
    config = PlanningConfig(eq1_walls="none", margin_m=0.0)
    p = get_planner("exact")(hm, Item(0.2, 0.1, 0.05), config)
    assert p and p.h_thres_m == pytest.approx(0.040)  # 34 mm -> the next 10 mm step
    segs = segments(hm)
    assert len(segs.centres_m) == 1  # the whole floor above 10 mm is one segment B_1
    b = segs.centres_m[0]
    expected = 1000 * 40 + 1 * 1e3 * math.hypot(p.x_m - b[0], p.y_m - b[1])
    assert p.cost == pytest.approx(expected, rel=1e-9)
    # The distance term pulls the item onto the segment's centre of mass, as far as the grid allows.
    assert math.hypot(p.x_m - b[0], p.y_m - b[1]) < R


def test_eq1_walls_pull_toward_the_home_corner():
    hm = HeightMap(flat(), R, CRATE)
    p = get_planner("exact")(hm, Item(0.2, 0.1, 0.05), PlanningConfig(margin_m=0.0, eq1_walls="corner"))
    sx, sy = p.footprint_m
    assert p.h_thres_m == 0 and (p.x_m, p.y_m) == pytest.approx((sx / 2, sy / 2))  # in the corner
    assert p.cost == pytest.approx(1e3 * (0.1 + 0.05))  # K2 * (x + y) in mm, either yaw


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("walls, constraint", [("corner", "lampinen"), ("none", "lampinen"), ("corner", "penalty")])
def test_exact_is_never_worse_than_de(seed, walls, constraint):
    """cost(exact) <= cost(de) + K2 * (sqrt(2) * n_segments + 2 * walls) * r  (lengths in mm).

    DE's p is continuous; the lattice window at the cell where DE's grown footprint starts is
    inside the cells DE's footprint touches, so its h_thres is no higher, and p moves by less than
    one cell along x and y: each distance term changes by less than sqrt(2) r, the wall term by 2 r.
    """
    hm = HeightMap(random_scene(seed), R, CRATE)
    config = PlanningConfig(eq1_walls=walls, de_constraint=constraint)
    item = Item(0.16, 0.11, 0.08)
    de = get_planner("de")(hm, item, config, rng=seed)
    ex = get_planner("exact")(hm, item, config)
    assert ex and de
    n = len(segments(hm).centres_m)
    bound = config.k2 * (math.sqrt(2) * n + (2 if walls == "corner" else 0)) * R * 1e3
    assert ex.cost <= de.cost + bound + 1e-6
    assert ex.h_thres_m <= de.h_thres_m + 1e-9


@pytest.mark.parametrize("name", list(PLANNERS))
@pytest.mark.parametrize("seed", range(3))
def test_planners_never_overlap_objects_or_walls_nor_exceed_H_max(name, seed):
    hm = HeightMap(random_scene(seed + 10), R, CRATE)
    config = PlanningConfig()
    rng = np.random.default_rng(seed)
    for _ in range(3):
        item = Item(*sorted(rng.uniform(0.05, 0.25, 2), reverse=True), rng.uniform(0.02, 0.2))
        p = get_planner(name)(hm, item, config, rng=seed)
        assert p, p.reason
        sx, sy = p.footprint_m
        m = config.margin_m
        assert sx / 2 + m - 1e-9 <= p.x_m <= CRATE[0] - sx / 2 - m + 1e-9
        assert sy / 2 + m - 1e-9 <= p.y_m <= CRATE[1] - sy / 2 - m + 1e-9
        rows, cols = grown_window(hm, p, m)
        assert hm.heights_m[rows, cols].max() <= p.h_thres_m + 1e-6  # clear of everything, margin included
        assert p.h_thres_m + item.d_m <= CRATE[2] + 1e-9
        assert p.decision_s > 0 and p.planner == name


def pit_with_pillar(pillar: bool) -> HeightMap:
    """Everything at 0.25 m except a 140 mm square pit; optionally a 20 mm pillar in the pit's corner."""
    h = flat(0.25)
    h[cells(0.1, 0.24), cells(0.2, 0.34)] = 0.0
    if pillar:
        h[cells(0.11, 0.13), cells(0.21, 0.23)] = 0.10
    return HeightMap(h, R, CRATE)


def test_support_check_rejects_an_item_resting_on_one_corner():
    item, config = Item(0.12, 0.12, 0.10), PlanningConfig()
    p = plan_smart(pit_with_pillar(True), item, config)
    assert not p and "stable" in p.reason
    for name in ("dbl", "hm"):  # the baselines make the same check ...
        b = get_planner(name)(pit_with_pillar(True), item, config)
        assert not b and "stable" in b.reason
    for name in ("dbl-nosupport", "hm-nosupport"):  # ... and without it would balance the item on the pillar
        assert get_planner(name)(pit_with_pillar(True), item, config)
    q = plan_smart(pit_with_pillar(False), item, config)
    assert q and q.h_thres_m == 0.0


def test_support_check_accepts_a_bridge_over_two_supports():
    # Two 30 mm rails 0.1 m high under opposite edges of the only place the item fits.
    h = pit_with_pillar(False).heights_m.copy()
    h[cells(0.1, 0.24), cells(0.2, 0.23)] = 0.10
    h[cells(0.1, 0.24), cells(0.31, 0.34)] = 0.10
    p = plan_smart(HeightMap(h, R, CRATE), Item(0.12, 0.12, 0.10), PlanningConfig())
    assert p and p.h_thres_m == pytest.approx(0.10)


def test_smart_starts_in_the_corner_on_the_floor():
    p = plan_smart(HeightMap(flat(), R, CRATE), Item(0.2, 0.1, 0.05), PlanningConfig())
    assert p and p.h_thres_m == 0.0
    sx, sy = p.footprint_m
    assert p.x_m - sx / 2 == pytest.approx(0.005) and p.y_m - sy / 2 == pytest.approx(0.005)


def _hole_scene():
    """A flat layer 100 mm high covers the crate but for a 100 x 100 mm hole in the corner."""
    h = flat(0.10)
    h[cells(0, 0.10), cells(0, 0.10)] = 0.0
    return HeightMap(h, R, CRATE)


def test_told_the_order_smart_leaves_the_last_floor_spot_for_a_tall_good():
    # A short item fits the hole best (lowest top); a 250 mm tall good fits nowhere else. Told
    # nothing, smart fills the hole; told that the tall one is still to come, the rollouts find that
    # it fits only if the hole stays free, and the short item goes on the layer.
    hm, short = _hole_scene(), Item(0.09, 0.09, 0.06)
    tall = Item(0.09, 0.09, 0.25, name="tall bottle")
    blind = plan_smart(hm, short, PlanningConfig())
    told = plan_smart(hm, short, PlanningConfig(), goods=Knowledge.order([tall]), rng=0)
    assert blind and blind.h_thres_m == 0.0 and blind.x_m < 0.1 and blind.y_m < 0.1
    assert blind.knowledge == "none" and blind.rollouts == 0
    assert told and told.h_thres_m == pytest.approx(0.10)
    assert told.knowledge == "order" and told.rollouts == PlanningConfig().rollouts * LookaheadParams().candidates
    assert plan_smart(hm, tall, PlanningConfig(), goods=Knowledge.order([short])).h_thres_m == 0.0
    # Told an assortment in which it is frequent, too (the rollouts' base planner fills a free hole
    # with the next short good, so keeping it pays in the futures where the tall one comes next).
    assortment = Knowledge.assortment([short, tall], [1.0, 3.0])
    assert plan_smart(hm, short, PlanningConfig(), goods=assortment, rng=0).h_thres_m == pytest.approx(0.10)


def _same(p, q) -> bool:
    return (p.x_m, p.y_m, p.yaw_rad, p.h_thres_m, p.cost) == (q.x_m, q.y_m, q.yaw_rad, q.h_thres_m, q.cost)


@pytest.mark.parametrize("seed", range(6))
def test_told_nothing_the_lookahead_is_the_greedy_planner(seed):
    hm = HeightMap(random_scene(seed), R, CRATE)
    item = Item(0.15, 0.1, 0.08)
    greedy = ranked_positions(hm, item, PlanningConfig(), SmartParams())[0]
    for goods in ((), [], Knowledge(), Knowledge.order([])):
        p = plan_smart(hm, item, PlanningConfig(), goods=goods, rng=seed)
        assert (p.x_m, p.y_m, p.yaw_rad, p.h_thres_m) == (greedy.x_m, greedy.y_m, greedy.yaw_rad, greedy.rest_m)
        assert p.knowledge == "none" and p.rollouts == 0
    told = Knowledge.assortment([Item(0.2, 0.1, 0.1), Item(0.08, 0.08, 0.2)])
    no_rollouts = dataclasses.replace(PlanningConfig(), rollouts=0)
    assert _same(plan_smart(hm, item, no_rollouts, goods=told), plan_smart(hm, item, PlanningConfig()))


@pytest.mark.parametrize("seed", range(8))
def test_rollouts_propose_only_feasible_stable_positions_and_repeat_per_rng(seed):
    hm = HeightMap(random_scene(seed), R, CRATE)
    rng = np.random.default_rng(seed)
    goods = [Item(*sorted(rng.uniform(0.04, 0.25, 2), reverse=True), rng.uniform(0.02, 0.25)) for _ in range(5)]
    knowledge = Knowledge.order(goods) if seed % 2 else Knowledge.assortment(goods)
    item, config, P = goods[0], PlanningConfig(), SmartParams()
    p = plan_smart(hm, item, config, goods=knowledge, rng=seed)
    ranked = ranked_positions(hm, item, config, P)
    assert bool(p) == bool(ranked)
    if not p:
        return
    # The chosen position is one the greedy ranked as stable; clear of everything, under H_max.
    assert any((q.x_m, q.y_m, q.yaw_rad, q.rest_m) == (p.x_m, p.y_m, p.yaw_rad, p.h_thres_m) for q in ranked)
    ys, xs = grown_window(hm, p, config.margin_m)
    assert hm.heights_m[ys, xs].max() <= p.h_thres_m + 1e-6
    assert p.h_thres_m + item.d_m <= CRATE[2] + 1e-9
    o = next(o for o in orientations(hm, item, config.margin_m, config.yaws) if o.yaw_rad == p.yaw_rad)
    xs_c, ys_c = o.centres(hm, config.margin_m)
    i, j = int(np.argmin(np.abs(ys_c - p.y_m))), int(np.argmin(np.abs(xs_c - p.x_m)))
    mx, my = inner_offsets(o, config.margin_m, R)
    assert rests_stably(padded_heights(hm.heights_m), o, i, j, p.h_thres_m, mx, my, P.support, R)[0]
    assert _same(p, plan_smart(hm, item, config, goods=knowledge, rng=seed))  # deterministic per rng
    assert _same(p, plan_smart(hm, item, config, goods=knowledge, rng=np.random.default_rng(seed)))


@pytest.mark.parametrize("seed", range(6))
def test_the_rollouts_base_planner_places_only_where_a_good_fits_and_is_supported(seed):
    """On a coarse map each placement rests on the highest cell under it, under H_max; a good that
    fits nowhere is refused and changes nothing."""
    hm = HeightMap(random_scene(seed), R, CRATE)
    P = LookaheadParams()
    cm = CoarseMap(hm, P.cell_m)
    f = int(round(P.cell_m / R))
    assert cm.heights.shape == (hm.shape[0] // f, hm.shape[1] // f)
    assert cm.heights[1, 2] == hm.heights_m[f : 2 * f, 2 * f : 3 * f].max()  # conservative: the highest fine cell
    base = _BasePlanner(cm, 0.005, "axis", P, SmartParams())
    rng = np.random.default_rng(seed)
    h = cm.heights.copy()
    placed = 0
    for _ in range(15):
        good = Item(*sorted(rng.uniform(0.03, 0.2, 2), reverse=True), rng.uniform(0.02, 0.2))
        before = h.copy()
        if not base.place(h, good):
            np.testing.assert_array_equal(h, before)
            continue
        placed += 1
        raised = h != before
        rows, cols = np.nonzero(raised)
        top = float(h[raised].max())
        assert top <= CRATE[2] + 1e-6
        under = before[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
        assert top == pytest.approx(float(under.max()) + good.d_m, abs=1e-6)  # rests on the highest cell under it
        assert np.all(h[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1] == np.float32(top))
    assert placed > 0


@pytest.mark.parametrize("seed", range(4))
def test_the_base_planners_ranked_positions_start_with_its_choice_and_each_fits(seed):
    """``positions(n)`` lists the base planner's own choice first, then worse scores, each under H_max."""
    hm = HeightMap(random_scene(seed), R, CRATE)
    P = LookaheadParams()
    cm = CoarseMap(hm, P.cell_m)
    base = _BasePlanner(cm, 0.005, "axis", P, SmartParams())
    good = Item(0.12, 0.08, 0.06)
    ranked = base.positions(cm.heights, good, 10)
    assert len(ranked) > 1
    assert ranked[0] == base.positions(cm.heights, good, 1)[0]
    scores = [r[0] for r in ranked]
    assert scores == sorted(scores)
    assert all(top <= CRATE[2] + 1e-6 for *_, top in ranked)
    h = cm.heights.copy()
    assert base.place(h, good)
    _, x, y, sx, sy, top = ranked[0]
    expected = cm.heights.copy()
    cm.cover(expected, x, y, sx, sy, top)
    np.testing.assert_array_equal(h, expected)  # place() puts it at the first of the ranking


def test_knowledge_samples_the_rest_of_an_order_or_goods_by_frequency():
    a, b, c = Item(0.1, 0.1, 0.1, name="a"), Item(0.2, 0.1, 0.1, name="b"), Item(0.3, 0.1, 0.1, name="c")
    order = Knowledge.order([a, b, b, c])
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert sorted(g.name for g in order.sample(rng, 10)) == ["a", "b", "b", "c"]
    assert len(order.sample(rng, 2)) == 2
    counted = Knowledge.assortment([a, b, b, b])  # an items file's goods with their counts
    assert [g.name for g in counted.goods] == ["a", "b"] and counted.weights == (1.0, 3.0)
    draws = [g.name for g in counted.sample(np.random.default_rng(1), 4000)]
    assert draws.count("b") / len(draws) == pytest.approx(0.75, abs=0.03)
    assert not Knowledge() and not Knowledge.order([]) and not Knowledge.of(())
    assert Knowledge.of([a, a]).weights == (2.0,)
    with pytest.raises(ValueError, match="knowledge must be one of"):
        Knowledge("everything")
    with pytest.raises(ValueError, match="weights"):
        Knowledge.assortment([a, b], [1.0, -1.0])


def test_de_finds_a_rare_feasible_spot_that_the_penalty_alone_misses():
    """A crate filled to 250 mm but for a 120 x 120 mm hole to the floor: a 100 mm cube fits only in
    the hole (on top it would rise to 350 mm). Almost no initial candidate is feasible; with the
    1,000,000 penalty alone their costs are all equal and DE stops at once. Ranked by how far the
    footprint's highest cell rises above h_thres (the constraint handling of the paper's [27]), the
    population moves into the hole."""
    heights = flat(0.25)
    heights[-60:, -60:] = 0.0
    hm = HeightMap(heights, R, CRATE)
    item = Item(0.09, 0.09, 0.1)
    found = [get_planner("de")(hm, item, PlanningConfig(), rng=seed) for seed in range(3)]
    assert all(found), [p.reason for p in found]
    for p in found:
        assert p.h_thres_m == 0.0 and p.x_m > CRATE[0] - 0.12 and p.y_m > CRATE[1] - 0.12
    missed = [get_planner("de")(hm, item, PlanningConfig(de_constraint="penalty"), rng=seed) for seed in range(3)]
    assert not any(missed)


def test_de_gives_up_after_a_while_without_a_feasible_candidate(monkeypatch):
    import smartpack.planning.de as de

    runs = []
    real = de.differential_evolution
    monkeypatch.setattr(de, "differential_evolution", lambda *a, **k: runs.append(real(*a, **k)) or runs[-1])
    p = get_planner("de")(HeightMap(flat(0.15), R, CRATE), Item(0.2, 0.2, 0.2), PlanningConfig(), rng=0)
    assert not p and "no feasible placement" in p.reason
    assert [r.nit for r in runs] == [de.GIVE_UP_GENERATIONS] * 3  # not SciPy's maxiter, 1000


def test_de_is_reproducible_with_a_seed():
    hm = HeightMap(random_scene(3), R, CRATE)
    config = dataclasses.replace(PlanningConfig(), de_runs=1)
    a = get_planner("de")(hm, Item(0.1, 0.1, 0.1), config, rng=5)
    b = get_planner("de")(hm, Item(0.1, 0.1, 0.1), config, rng=5)
    assert (a.x_m, a.y_m, a.h_thres_m, a.cost) == (b.x_m, b.y_m, b.h_thres_m, b.cost)


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(w_m=0.0, h_m=0.1, d_m=0.1), "w_m"), (dict(w_m=0.1, h_m=float("nan"), d_m=0.1), "h_m"),
     (dict(w_m=0.1, h_m=0.1, d_m=-1.0), "d_m")],
)
def test_bad_items_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Item(**kwargs)


def test_unknown_planner():
    with pytest.raises(ValueError, match="unknown planner 'nope'"):
        get_planner("nope")


@pytest.mark.parametrize(
    "blocks, stable",
    [
        ([(0, 0, 10, 10)], False),  # one corner
        ([(0, 0, 10, 10), (40, 40, 50, 50)], True),  # two opposite corners: the diagonal carries the centre
        ([(0, 0, 50, 10)], False),  # one edge
        ([(0, 0, 50, 10), (0, 40, 50, 50)], True),  # two opposite edges: a bridge
        ([(20, 20, 30, 30)], True),  # under the centre
        ([(0, 0, 10, 10), (0, 40, 10, 50), (40, 0, 50, 10)], True),  # three corners
    ],
)
def test_centre_over_support(blocks, stable):
    from smartpack.planning.support import centre_inside_support

    s = np.zeros((50, 50), bool)
    for i0, j0, i1, j1 in blocks:
        s[i0:i1, j0:j1] = True
    assert centre_inside_support(s, 1.0) is stable


def test_fast_support_tests_agree_with_the_hull():
    """Support in all four quadrants implies a stable centre; a stable centre implies support on
    both sides of both centre lines (the fast tests never contradict the exact one)."""
    from smartpack.planning.cost import Orientation
    from smartpack.planning.support import (
        SupportRule,
        centre_inside_support,
        padded_heights,
        quadrant_tests,
        rests_stably,
        support_mask,
    )

    rng = np.random.default_rng(0)
    rule = SupportRule(hull_margin_m=0.001)  # any margin > 0: the centre strictly inside
    o = Orientation(0.0, 0.05, 0.042, 25, 21, np.zeros((1, 1)))  # odd sides: the halves share a centre line
    agree = {"sufficient": 0, "stable_by_hull_only": 0, "necessary_only": 0, "neither": 0}
    for _ in range(300):
        heights = np.zeros((21, 25), np.float32)
        for _ in range(rng.integers(1, 6)):  # a few supporting blocks at the rest height
            i0, j0 = rng.integers(0, 21), rng.integers(0, 25)
            heights[i0 : i0 + rng.integers(1, 10), j0 : j0 + rng.integers(1, 10)] = 0.1
        padded = padded_heights(heights)
        support = support_mask(padded, o, 0, 0, 0.1, 0, 0, rule)
        sufficient, necessary = quadrant_tests(support, rule)
        stable = centre_inside_support(support, rule.hull_margin_m / 0.002)
        assert not sufficient or stable
        assert stable <= necessary
        assert rests_stably(padded, o, 0, 0, 0.1, 0, 0, rule, 0.002) == (stable, not sufficient and necessary)
        if sufficient:
            agree["sufficient"] += 1
        elif stable:
            agree["stable_by_hull_only"] += 1
        else:
            agree["necessary_only" if necessary else "neither"] += 1
    assert min(agree.values()) >= 5, agree  # every branch was exercised


def _random_blocks(rng, shape, n_blocks=12) -> np.ndarray:
    """(rows, cols) float32 heights, metres: blocks with tops a few mm apart on an empty floor."""
    heights = np.zeros(shape, np.float32)
    for _ in range(n_blocks):
        i0, j0 = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        heights[i0 : i0 + rng.integers(2, 12), j0 : j0 + rng.integers(2, 12)] = rng.uniform(0.03, 0.06)
    return heights


def test_first_stable_is_the_best_scored_stable_window():
    """The baselines' search (batches, the batched filter, the hull-test budget) returns what a
    plain walk over the windows in score order returns."""
    from smartpack.planning.cost import Orientation
    from smartpack.planning.support import (
        SupportRule,
        first_stable,
        padded_heights,
        rests_stably,
    )

    rng = np.random.default_rng(2)
    rule, kx, ky = SupportRule(quadrant_min=0.6), 12, 9  # a strict fast path: many windows need the hull test
    found = 0
    for _ in range(20):
        heights = _random_blocks(rng, (40, 50), n_blocks=60)  # crowded: most windows rest on part of a block
        padded = padded_heights(heights)
        o = Orientation(0.0, 0.024, 0.018, kx, ky, window_max(heights, kx, ky))
        ii, jj = np.nonzero(np.ones_like(o.M, bool))
        ell = o.M[ii, jj].astype(np.float64)
        score = rng.random(len(ii))
        order = np.argsort(score, kind="stable")
        for budget in (10**9, 3, 0):  # hull tests allowed; after the budget only four-quadrant support counts
            expected, tested = None, 0
            for k in order:
                window = (padded, o, int(ii[k]), int(jj[k]), float(ell[k]), 1, 1, rule, 0.002)
                stable, hull = rests_stably(*window, exact=tested < budget)
                tested += hull
                if stable:
                    expected = int(k)
                    break
            got = first_stable(padded, o, ii, jj, ell, score, 1, 1, rule, 0.002, batch=64, max_hull_tests=budget)
            assert got == expected
            found += got is not None
    assert found >= 20


def test_smart_keeps_the_best_few_stable_positions_of_a_batch():
    """``_score_batch`` leaves finite exactly the ``top_k`` best-scored stable positions."""
    from smartpack.planning.cost import orientations
    from smartpack.planning.smart import SmartParams, _score_batch
    from smartpack.planning.support import inner_offsets, padded_heights

    rng = np.random.default_rng(3)
    item = Item(0.024, 0.018, 0.02)
    for _ in range(10):
        hm = HeightMap(_random_blocks(rng, (40, 50)), 0.002, (0.1, 0.08, 0.3))
        o = orientations(hm, item, 0.002, "zero")[0]
        ii, jj = np.nonzero(np.ones_like(o.M, bool))
        ell = o.M[ii, jj].astype(np.float64)
        mx, my = inner_offsets(o, 0.002, 0.002)
        args = (padded_heights(hm.heights_m), o, item)
        rest = (ii, jj, ell, np.zeros(len(ii)), mx, my, 0.002)
        every = _score_batch(*args, SmartParams(top_k=10**9, hull_tests=10**9), *rest)
        best = _score_batch(*args, SmartParams(top_k=8, hull_tests=10**9), *rest)
        stable = np.nonzero(np.isfinite(every))[0]
        assert len(stable) > 8
        kept = stable[np.argsort(every[stable], kind="stable")[:8]]
        assert set(np.nonzero(np.isfinite(best))[0]) == set(kept)
        assert np.array_equal(best[kept], every[kept])


def test_the_batched_support_filter_never_rules_out_a_stable_window():
    """``maybe_supported`` (many windows at once, rest heights grouped) is False only where the
    exact per-window necessary test is False, also for windows that share a group."""
    from smartpack.planning.cost import Orientation
    from smartpack.planning.support import SupportRule, maybe_supported, padded_heights, quadrant_tests, support_mask

    rng = np.random.default_rng(1)
    rule = SupportRule()
    kx, ky = 12, 9
    ruled_out = kept = 0
    for _ in range(20):
        # Tops a few mm apart: rest heights share groups, and some cells sit near a tolerance's edge.
        heights = _random_blocks(rng, (40, 50))
        padded = padded_heights(heights)
        o = Orientation(0.0, 0.024, 0.018, kx, ky, window_max(heights, kx, ky))
        ii, jj = np.nonzero(np.ones_like(o.M, bool))
        ell = o.M[ii, jj].astype(np.float64)
        maybe = maybe_supported(padded, o, ii, jj, ell, 1, 1, rule)
        for k in range(len(ii)):
            support = support_mask(padded, o, int(ii[k]), int(jj[k]), float(ell[k]), 1, 1, rule)
            _, necessary = quadrant_tests(support, rule)
            assert maybe[k] or not necessary
            ruled_out += not maybe[k]
            kept += bool(maybe[k])
    assert ruled_out > 100 and kept > 100  # the filter did both


def test_told_the_order_the_guard_is_the_orders_own(monkeypatch):
    """Futures of the order hold exactly the goods to come; futures drawn from an assortment may miss a
    rare one: each knowledge gets its guard and its candidates' spacing."""
    from smartpack.planning import lookahead

    seen = []
    real = lookahead.better_than_greedy
    monkeypatch.setattr(lookahead, "better_than_greedy", lambda v, gain, conf: seen.append(conf) or real(v, gain, conf))
    spaced = []
    real_distinct = lookahead.distinct_candidates
    monkeypatch.setattr(lookahead, "distinct_candidates", lambda r, n, d: spaced.append(d) or real_distinct(r, n, d))
    hm, short, tall = _hole_scene(), Item(0.09, 0.09, 0.06), Item(0.09, 0.09, 0.25)
    plan_smart(hm, short, PlanningConfig(), goods=Knowledge.order([tall]), rng=0)
    plan_smart(hm, short, PlanningConfig(), goods=Knowledge.assortment([short, tall], [1.0, 3.0]), rng=0)
    P = LookaheadParams()
    assert seen == [P.order_confidence, P.confidence] and spaced == [P.order_distinct_m, P.distinct_m]
    assert P.order_confidence < P.confidence and P.order_distinct_m > P.distinct_m


def test_the_lookahead_leaves_the_greedy_choice_only_for_a_clear_paired_gain():
    from smartpack.planning.lookahead import better_than_greedy

    v = np.array([[1.0, 2.0, 3.0, 4.0], [1.1, 2.1, 3.1, 4.1], [5.0, 0.0, 5.0, 0.0]])
    # Candidate 1 gains 0.1 in every future (no spread): taken. Candidate 2 gains 0 on average, with spread.
    assert better_than_greedy(v, 0.0, 2.0) == 1
    assert better_than_greedy(v, 0.2, 2.0) == 0  # less than the minimum gain
    noisy = np.array([[1.0, 1.0, 1.0, 1.0], [2.0, 0.5, 2.0, 0.5]])  # mean gain 0.25, standard error 0.43
    assert better_than_greedy(noisy, 0.0, 2.0) == 0 and better_than_greedy(noisy, 0.0, 0.5) == 1
    assert better_than_greedy(np.zeros((3, 5)), 0.0, 2.0) == 0  # a tie keeps the greedy's choice
