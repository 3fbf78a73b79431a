"""benchmarks/shelf_sensing.py: the checked packing is the unchecked one; its crate phases and paired runs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from smartpack.orders import Order, ShelfConfig
from smartpack.planning.knowledge import Knowledge
from smartpack.sim import orders as orders_mod
from tests.helpers import load_bench

bench = load_bench("shelf_sensing")


def test_checking_changes_nothing_and_the_exact_map_is_never_wrong():
    case = bench.cases("catalog", 1, 0)[0]
    order = Order("short", case["order"].items[:45])

    def pack():
        return orders_mod.pack_order(order, case["config"], "smart", shelf=ShelfConfig(3), operator=case["operator"],
                                     sensing="ideal", rng=np.random.default_rng([0, 0]), knowledge=Knowledge())

    plain = pack()
    checker = bench.Checker("neighbours")
    with checker.installed():
        checked = pack()
    assert orders_mod.decide_held is not checker.decide_held  # restored
    assert checked.crate_occupancy == plain.crate_occupancy and checked.shelf_moves == plain.shelf_moves
    tested = [x for x in checker.log if "fits_exact" in x]
    assert tested and not any(x["fits_exact"] for x in tested)  # sensed = exact: no decision contradicted


def test_crate_phases_and_summary():
    log = [{"kind": "held", "action": "place", "occupancy": 0.1, "boxes": 1},
           {"kind": "held", "action": "shelve", "occupancy": 0.4, "boxes": 5, "fits_exact": True},
           {"kind": "take", "action": None, "occupancy": 0.45, "boxes": 6, "fits_exact": False},
           {"kind": "held", "action": "new_crate", "occupancy": 0.5, "boxes": 7, "fits_exact": False},
           {"kind": "held", "action": "new_crate", "occupancy": 0.3, "boxes": 3, "fits_exact": True}]
    assert bench.crate_phases(log) == [(0.4, 0.5), (0.3, 0.3)]
    rows = [{"items": 10, "variants": {"0": {"crates": 2, "crate_occupancy": [0.3, 0.1], "shelf_moves": 0, "log": []},
                                       "3": {"crates": 3, "crate_occupancy": [0.5, 0.3, 0.1], "shelf_moves": 2,
                                             "log": log}}}]
    s = bench.summarise(rows, [0, 3])
    assert s["3"]["shelved_but_fits_exact"] == [1, 1] and s["3"]["closed_but_fits_exact"] == [1, 2]
    assert s["3"]["no_take_but_one_fits_exact"] == [0, 1] and s["3"]["shelf_moves_per_item"] == 0.2
    assert s["3-0"]["closed_points"][0] == pytest.approx(10.0)


def test_paired_runs(tmp_path):
    def run(path, occ0, occ3):
        rows = [{"order": f"o{k}", "variants": {"0:none": {"crate_occupancy": a}, "3:none": {"crate_occupancy": b}}}
                for k, (a, b) in enumerate(zip(occ0, occ3))]
        path.write_text(json.dumps({"orders": rows}))
        return str(path)

    a = run(tmp_path / "a.json", [[0.4, 0.1], [0.5, 0.2]], [[0.6, 0.1], [0.6, 0.1]])
    b = run(tmp_path / "b.json", [[0.38, 0.1], [0.5, 0.1]], [[0.54, 0.1], [0.56, 0.3]])
    out = bench.paired_runs(a, b)
    assert out["0:none"][0] == pytest.approx(-1.0) and out["3:none"][0] == pytest.approx(-5.0)
    assert out["3:none - 0:none"][0] == pytest.approx(-4.0) and out["3:none"][3] == 2
    assert not math.isnan(out["3:none"][1])


def write_run(path, variant, occs, first=0) -> str:
    """A stored run of one variant: orders ``o{first}``, ... with these crates' occupancies."""
    rows = [{"order": f"o{first + k}", "variants": {variant: {"crate_occupancy": o, "crates": len(o)}}}
            for k, o in enumerate(occs)]
    path.write_text(json.dumps({"orders": rows}))
    return str(path)


def test_across_runs(tmp_path):
    """Two variants of two runs: per order B's variant minus A's, the closed crates' fill and the crates."""
    a = write_run(tmp_path / "a.json", "0:none", [[0.4, 0.4, 0.1], [0.5, 0.2]])
    b = write_run(tmp_path / "b.json", "3:order", [[0.5, 0.1], [0.6, 0.1]])
    out = bench.across_runs(a, "0:none", b, "3:order")
    assert out["closed_points"][0] == pytest.approx(10.0) and out["closed_points"][3] == 2
    assert out["crates"][0] == pytest.approx(-0.5)
    with pytest.raises(KeyError):
        bench.across_runs(a, "3:none", b, "3:order")


def test_runs_of_consecutive_orders_are_read_as_one(tmp_path):
    """``A.json,B.json`` is the orders of both in turn: two runs of orders 1-2 and 3 pair with one run of 1-3."""
    whole = write_run(tmp_path / "whole.json", "3", [[0.4, 0.1], [0.5, 0.1], [0.6, 0.1]], first=1)
    parts = (write_run(tmp_path / "p1.json", "3", [[0.5, 0.1], [0.5, 0.1]], first=1) + ","
             + write_run(tmp_path / "p2.json", "3", [[0.3, 0.1]], first=3))
    assert [r["order"] for r in bench.load_orders(parts)] == ["o1", "o2", "o3"]
    out = bench.across_runs(whole, "3", parts, "3")
    assert out["closed_points"][0] == pytest.approx((10 + 0 - 30) / 3) and out["closed_points"][3] == 3
    with pytest.raises(ValueError, match="different orders"):
        bench.across_runs(whole, "3", parts.split(",")[0], "3")
    # --orders N: the first N orders of both, so a shorter run pairs with a longer one's start
    out = bench.across_runs(whole, "3", parts.split(",")[0], "3", orders=2)
    assert out["closed_points"][0] == pytest.approx((10 + 0) / 2) and out["closed_points"][3] == 2


def test_paired_runs_read_the_first_orders(tmp_path, capsys):
    whole = write_run(tmp_path / "whole.json", "0:none", [[0.4, 0.1], [0.5, 0.1], [0.6, 0.1]])
    start = write_run(tmp_path / "start.json", "0:none", [[0.5, 0.1], [0.5, 0.1]])
    assert bench.main(["--paired-runs", whole, start]) == 2  # 3 orders against 2
    assert "different orders" in capsys.readouterr().err
    out = bench.paired_runs(whole, start, variants=("0:none",), orders=2)
    assert out["0:none"][0] == pytest.approx(5.0) and out["0:none"][3] == 2
    assert bench.main(["--paired-runs", whole, start, "--orders", "1"]) == 2  # no interval from one order
    assert capsys.readouterr().err.strip() == "shelf_sensing: --orders: expected at least 2, got 1"
    assert bench.main(["--paired-runs", whole, start, "--orders", "3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "shelf_sensing: --paired-runs: ValueError: --orders 3, but a run holds 2"
    assert bench.main(["--orders", "0"]) == 2 and "expected at least 1, got 0" in capsys.readouterr().err
    assert bench.main(["--slots", "0,three"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "shelf_sensing: --slots: expected comma-separated slot counts, got '0,three'"


@pytest.mark.parametrize("option", [["--paired-runs", "{a}", "{missing}"], ["--summary", "{missing}"],
                                    ["--across", "{a}", "3", "{missing}", "3"]])
def test_a_missing_run_is_one_line_and_exit_2(tmp_path, capsys, option):
    a = write_run(tmp_path / "a.json", "3", [[0.4, 0.1]])
    argv = [x.format(a=a, missing=tmp_path / "missing.json") for x in option]
    assert bench.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"shelf_sensing: {option[0]}: FileNotFoundError")
