"""The free-space term: the largest open-topped empty box a placement leaves (``space.py``)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from smartpack.domain import Item
from smartpack.heightmap import HeightMap
from smartpack.planning.smart import SmartParams, _with_space, plan_smart, ranked_positions
from smartpack.planning.space import covered, largest_free_m3
from smartpack.station import PlanningConfig

CRATE = (0.6, 0.4, 0.3)
R = 0.002


def random_scene(seed: int) -> np.ndarray:
    """A 2 mm height map of the crate with a few axis-aligned blocks of random size and height."""
    rng = np.random.default_rng(seed)
    h = np.zeros((200, 300), np.float32)
    for _ in range(rng.integers(2, 7)):
        (w, d), top = rng.uniform(0.05, 0.25, 2), rng.uniform(0.02, 0.2)
        j, i = int(rng.uniform(0, CRATE[0] - w) / R), int(rng.uniform(0, CRATE[1] - d) / R)
        block = h[i : i + int(d / R), j : j + int(w / R)]
        np.maximum(block, top, out=block)
    return h


def brute_force_m3(heights: np.ndarray, cell_m: float, H_m: float, levels: int) -> float:
    """Every rectangle of cells at every level: the largest (area x level) whose cells all have that much free."""
    rows, cols = heights.shape
    best = 0.0
    for k in range(1, levels + 1):
        f = H_m * k / levels
        for i0, i1 in itertools.combinations_with_replacement(range(rows), 2):
            for j0, j1 in itertools.combinations_with_replacement(range(cols), 2):
                if (H_m - heights[i0 : i1 + 1, j0 : j1 + 1] >= f - 1e-9).all():
                    best = max(best, (i1 - i0 + 1) * (j1 - j0 + 1) * cell_m**2 * f)
    return best


@pytest.mark.parametrize("seed", range(12))
def test_the_largest_free_box_is_the_brute_force_one(seed):
    rng = np.random.default_rng(seed)
    rows, cols = rng.integers(1, 10, 2)
    maps = rng.choice([0.0, 0.05, 0.1, 0.2, 0.3], size=(3, rows, cols), p=[0.4, 0.2, 0.2, 0.1, 0.1])
    got = largest_free_m3(maps, 0.02, 0.3, levels=6)
    assert got == pytest.approx([brute_force_m3(m, 0.02, 0.3, 6) for m in maps])


def test_an_empty_crate_is_one_free_box_and_a_full_one_has_none():
    assert largest_free_m3(np.zeros((1, 20, 30)), 0.02, 0.3) == pytest.approx([0.6 * 0.4 * 0.3])
    assert largest_free_m3(np.full((1, 20, 30), 0.3), 0.02, 0.3) == pytest.approx([0.0])


def test_a_box_in_the_middle_leaves_the_larger_side_and_the_room_above_it():
    coarse = np.zeros((20, 30))
    # 200 x 400 mm, 300 mm high, at x 250-450 mm: the larger side is x 0-250 mm, whose whole 20 mm cells
    # end at 240 mm (the cell at 240-260 mm is touched).
    split = covered(coarse, 0.02, 0.35, 0.2, 0.2, 0.4, 0.3)
    assert largest_free_m3(split[None], 0.02, 0.3) == pytest.approx([0.24 * 0.4 * 0.3])
    # 100 mm high instead: the whole crate above its top (200 mm free) beats either side.
    low = covered(coarse, 0.02, 0.35, 0.2, 0.2, 0.4, 0.1)
    assert largest_free_m3(low[None], 0.02, 0.3, levels=3) == pytest.approx([0.6 * 0.4 * 0.2])
    # The same in float32, as the coarse map holds it: 0.3 - 0.1 falls an ulp short of the 0.2 level.
    low32 = covered(coarse.astype(np.float32), 0.02, 0.35, 0.2, 0.2, 0.4, 0.1)
    assert largest_free_m3(low32[None], 0.02, 0.3, levels=3) == pytest.approx([0.6 * 0.4 * 0.2])
    assert largest_free_m3(np.zeros((2, 0, 5)), 0.02, 0.3).tolist() == [0.0, 0.0]  # no whole cell: no box


def test_a_footprint_raises_every_cell_it_touches_and_no_other():
    coarse = np.zeros((4, 5))
    out = covered(coarse, 0.02, 0.05, 0.03, 0.04, 0.02, 0.1)  # x 30-70 mm, y 20-40 mm
    assert coarse.max() == 0.0  # a copy
    assert np.argwhere(out > 0).tolist() == [[1, 1], [1, 2], [1, 3]]
    # Past the walls: only the cells inside are raised.
    corner = covered(coarse, 0.02, 0.0, 0.0, 0.05, 0.05, 0.1)  # x, y -25..25 mm
    assert np.argwhere(corner > 0).tolist() == [[0, 0], [0, 1], [1, 0], [1, 1]]


def test_the_space_term_takes_the_share_of_the_crate_its_box_keeps_off_the_score():
    # An empty crate: the item in the corner (5 mm margin: x 5-205, y 5-105 mm) leaves the whole crate
    # above its 50 mm top free, 600 x 400 x 250 mm, 5/6 of the crate (larger than either side of it).
    hm, item = HeightMap(np.zeros((200, 300), np.float32), R, CRATE), Item(0.2, 0.1, 0.05)
    plain = ranked_positions(hm, item, PlanningConfig(), SmartParams(w_space=0.0))[0]
    spaced = {(p.yaw_rad, p.x_m, p.y_m): p.score
              for p in ranked_positions(hm, item, PlanningConfig(), SmartParams(w_space=1.0))}
    assert (plain.x_m, plain.y_m) == (pytest.approx(0.105), pytest.approx(0.055))
    assert spaced[(plain.yaw_rad, plain.x_m, plain.y_m)] == pytest.approx(plain.score - 5 / 6)


def test_the_space_term_reorders_positions_on_some_scenes():
    orders = []
    for seed in range(6):
        hm, item = HeightMap(random_scene(seed), R, CRATE), Item(0.15, 0.1, 0.08)
        orders.append([[(p.yaw_rad, p.x_m, p.y_m) for p in ranked_positions(hm, item, PlanningConfig(), SmartParams(
            w_space=w))] for w in (0.0, 2.0)])
    assert any(plain != spaced for plain, spaced in orders)


@pytest.mark.parametrize("seed", range(6))
def test_the_space_term_only_reorders_the_stable_positions(seed):
    hm = HeightMap(random_scene(seed), R, CRATE)
    item = Item(0.15, 0.1, 0.08)
    plain = ranked_positions(hm, item, PlanningConfig(), SmartParams(w_space=0.0))
    spaced = ranked_positions(hm, item, PlanningConfig(), SmartParams(w_space=2.0))
    key = lambda p: (p.yaw_rad, p.x_m, p.y_m, p.rest_m)  # noqa: E731
    assert sorted(map(key, plain)) == sorted(map(key, spaced))
    by_key = {key(p): p.score for p in _with_space(hm, plain, item, SmartParams(w_space=1.0))}
    for p in spaced:  # each score lowered by twice the share of the crate its largest free box keeps
        assert p.score == pytest.approx(by_key[key(p)] * 2 - dict((key(q), q.score) for q in plain)[key(p)])
    assert [p.score for p in spaced] == sorted(p.score for p in spaced)


def test_the_space_term_keeps_the_large_free_box_for_what_may_come():
    # The right half of the crate is full but for a 200 x 200 mm pocket at the far corner; the left half
    # is free. By the other terms a 150 x 150 mm item goes to the crate's corner (as much contact as in
    # a corner of the pocket, nearer the origin); weighed by the free box it leaves, it goes into the
    # pocket and the left half stays one 300 x 400 x 300 mm box.
    h = np.zeros((200, 300), np.float32)
    h[:, 150:] = 0.3
    h[100:, 200:] = 0.0  # the pocket: x 400-600 mm, y 200-400 mm
    hm, item = HeightMap(h, R, CRATE), Item(0.15, 0.15, 0.1)
    plain = plan_smart(hm, item, PlanningConfig(), params=SmartParams(w_space=0.0))
    spaced = plan_smart(hm, item, PlanningConfig(), params=SmartParams(w_space=2.0))
    assert plain and plain.x_m < 0.3
    assert spaced and spaced.x_m > 0.4 and spaced.y_m > 0.2 and spaced.h_thres_m == 0.0
