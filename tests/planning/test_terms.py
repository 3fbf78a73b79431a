"""The height terms' length scale: the crate's height for a crate, the floor's scale for a tall target."""

from __future__ import annotations

import math

import numpy as np
import pytest

from smartpack.domain import Item
from smartpack.heightmap import HeightMap
from smartpack.planning.smart import SmartParams, ranked_positions
from smartpack.planning.terms import cheap_score, height_scale_m
from smartpack.station import PlanningConfig

CRATE_M = (0.6, 0.4, 0.3)
ROLL_CONTAINER_M = (0.8, 0.7, 2.0)


@pytest.mark.parametrize("size_m, scale_m", [
    (CRATE_M, 0.3),  # H <= (L + W) / 2 = 0.5 m: the crate's height, as with the default
    ((0.4, 0.4, 0.4), 0.4),  # the RS-like cube: H = (L + W) / 2
    (ROLL_CONTAINER_M, 0.75),  # (800 + 700) / 2 mm, not 2 m
    ((1.2, 0.8, 2.0), 1.0),  # the euro pallet's 2 m target
])
def test_the_scale_is_the_height_up_to_the_mean_of_the_floor_sides(size_m, scale_m):
    assert height_scale_m(size_m, 0.5) == pytest.approx(scale_m)
    assert height_scale_m(size_m) == size_m[2]  # inf: the container's height, the default
    assert SmartParams().height_scale_floor_ratio == math.inf


def _scene(size_m, seed: int, r: float = 0.005) -> HeightMap:
    rng = np.random.default_rng(seed)
    h = np.zeros((int(round(size_m[1] / r)), int(round(size_m[0] / r))), np.float32)
    for _ in range(6):
        i, j = rng.integers(0, h.shape[0] - 20), rng.integers(0, h.shape[1] - 20)
        h[i : i + rng.integers(10, 40), j : j + rng.integers(10, 40)] = rng.uniform(0.02, 0.2)
    return HeightMap(h, r, size_m)


@pytest.mark.parametrize("seed", range(3))
def test_a_crate_scores_as_before_and_a_tall_target_weighs_height_more(seed):
    item, config = Item(0.15, 0.1, 0.08), PlanningConfig()
    floor = SmartParams(height_scale_floor_ratio=0.5)
    hm = _scene(CRATE_M, seed)
    assert ranked_positions(hm, item, config, floor) == ranked_positions(hm, item, config, SmartParams())
    # In the roll container a metre of height weighs 2 / 0.75 as much as by H, the corner term the same.
    rest, gap, x, y = np.array([0.1, 0.3]), np.array([0.0, 0.02]), np.array([0.1, 0.4]), np.array([0.2, 0.1])
    P0 = SmartParams(w_corner=0.0)
    by_H = cheap_score(P0, rest, gap, x, y, 0.08, ROLL_CONTAINER_M)
    by_floor = cheap_score(SmartParams(w_corner=0.0, height_scale_floor_ratio=0.5), rest, gap, x, y, 0.08,
                           ROLL_CONTAINER_M)
    assert by_floor == pytest.approx(by_H * 2.0 / 0.75)
    corner = SmartParams(w_top=0.0, w_waste=0.0)
    assert cheap_score(corner, rest, gap, x, y, 0.08, ROLL_CONTAINER_M) == pytest.approx(
        cheap_score(SmartParams(w_top=0.0, w_waste=0.0, height_scale_floor_ratio=0.5), rest, gap, x, y, 0.08,
                    ROLL_CONTAINER_M))
