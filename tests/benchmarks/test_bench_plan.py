"""The planning benchmark compares planners on the same sequences."""

from __future__ import annotations

import json

from tests.helpers import load_bench


def test_every_planner_gets_the_same_sequences():
    bench = load_bench()
    alone = bench.run_workload("rs", ["dbl"], 3, seed=5, resolution_m=0.004, progress=False)
    after = bench.run_workload("rs", ["smart", "dbl"], 3, seed=5, resolution_m=0.004, progress=False)
    a, b = alone["planners"]["dbl"], after["planners"]["dbl"]
    assert a["occupancy_per_container"] == b["occupancy_per_container"]
    assert a["closed"] == b["closed"]


def test_an_offline_order_tries_every_item_of_it_largest_first():
    bench = load_bench()
    out = bench.run_workload("catalog", ["dbl"], 1, seed=5, resolution_m=0.004, progress=False,
                             catalog_sensing="ideal", order="volume")
    r = out["planners"]["dbl"]
    assert out["order"] == "volume"
    # Every item of the order is either packed or set aside: none closes the container early.
    assert r["items_placed"]["mean"] + r["set_aside_per_container"] == bench.ORDER_ITEMS
    assert r["closed"] == ["no more items"]


def test_the_fallback_plans_only_where_the_planner_finds_nothing_and_is_counted():
    bench = load_bench()
    kw = dict(seed=0, resolution_m=0.004, progress=False, catalog_sensing="ideal", top_rule="paper")
    plain = bench.run_workload("catalog", ["smart:blind"], 3, **kw)["planners"]["smart:blind"]
    fb = bench.run_workload("catalog", ["smart:blind"], 3, fallback="exact", **kw)["planners"]["smart:blind"]
    assert "fallback" not in plain and fb["fallback"]["planner"] == "exact"
    # Each container packs as before up to the item smart finds no place for, which exact then plans: the
    # container goes on from there, so it holds all it held, and more where the fallback was used.
    a, b = plain["occupancy_per_container"], fb["occupancy_per_container"]
    assert fb["fallback"]["placements"] > 0 and all(y >= x for x, y in zip(a, b)) and sum(b) > sum(a)
    assert bench.main(["--fallback", "bogus", "--rs-sequences", "0"]) == 2


def test_bed_bpp_orders_are_packed_in_their_recorded_order(tmp_path):
    """The BED-BPP format: cases keyed by position, each with its ``sequence``; the JSON's key order
    is not the arrival order."""
    bench = load_bench("bench_orders")
    case = {"product_group": "dairy", "weight/kg": 5.0}
    order = {"item_sequence": {
        "1": {**case, "article": "second", "length/mm": 400, "width/mm": 300, "height/mm": 200, "sequence": 2},
        "2": {**case, "article": "first", "length/mm": 600, "width/mm": 400, "height/mm": 250, "sequence": 1},
    }, "properties": {"target": "rollcontainer"}}
    path = tmp_path / "orders.json"
    path.write_text(json.dumps({"00000007": order}))
    [loaded] = bench.load_orders(path)
    assert loaded["size_m"] == (0.8, 0.7, 2.0)
    assert [(i.name, i.w_m, i.h_m, i.d_m) for i in loaded["items"]] == [("first", 0.6, 0.4, 0.25),
                                                                        ("second", 0.4, 0.3, 0.2)]
    out = bench.run(["dbl"], 0.005, 0, False, path)
    assert out["orders"][0]["planners"]["dbl"]["items_placed"] == 2


def test_the_vendored_bed_bpp_orders_are_read_by_default():
    """The five orders ship with the repo (benchmarks/data/bed-bpp/, beside their MIT licence)."""
    bench = load_bench("bench_orders")
    orders = bench.load_orders()
    assert [o["order"] for o in orders] == ["00100408", "00100001", "00100002", "00100003", "00100004"]
    assert all(26 <= len(o["items"]) <= 58 for o in orders)
    assert (bench.ORDERS_JSON.parent / "LICENSE").read_text().startswith("MIT License")
