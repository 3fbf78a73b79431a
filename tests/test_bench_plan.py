"""The planning benchmark compares planners on the same sequences."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def load_bench():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_plan.py"
    spec = importlib.util.spec_from_file_location("bench_plan", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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
