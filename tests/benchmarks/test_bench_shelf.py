"""benchmarks/bench_shelf.py: its variants, its paired summary and its bad input."""

from __future__ import annotations

import math

import pytest

from tests.helpers import load_bench

bench = load_bench("bench_shelf")


def test_variants_parse():
    V = bench.Variant.parse
    assert V("3:order") == bench.Variant("3:order", 3, "order")
    assert V("1:none@0.5").waste_share == 0.5 and V("1:none@inf").waste_share == math.inf
    assert V("offline").told == "order" and V("offline:none").kind == "offline"
    assert V("3:none/noswap").swap is False and V("3:none/noswap").slots == 3 and V("3:none").swap
    assert V("3:none+keep2").keep == 2 and V("3:none+keep2").slots == 3 and V("3:none").keep == 0
    assert V("3:order+keep1/noswap") == bench.Variant("3:order+keep1/noswap", 3, "order", swap=False, keep=1)
    for bad in ("x", "3:all", "-1:none", "2:none@-1", "2:none+keep2", "2:none+keepx", "1:none+keep-1"):
        with pytest.raises(ValueError, match="expected K:none"):
            V(bad)


def row(crates: dict, items=10, lb=2):
    return {"items": items, "lower_bound_crates": lb, "variants": {
        v: {"crates": len(occ), "crate_occupancy": occ, "items_placed": items, "shelf_moves": moves,
            "decision_ms_median": 1.0, "decision_cpu_ms_median": 0.5} for v, (occ, moves) in crates.items()}}


def test_summary_pairs_orders():
    rows = [row({"0:none": ([0.4, 0.4, 0.1], 0), "3:none": ([0.5, 0.2], 4), "offline": ([0.6, 0.1], 0)}),
            row({"0:none": ([0.3, 0.2], 0), "3:none": ([0.45, 0.1], 2), "offline": ([0.5, 0.05], 0)})]
    s = bench.summarise(rows, ["0:none", "3:none", "offline"])
    assert s["0:none"]["crates_mean"] == 2.5 and s["3:none"]["crates_mean"] == 2
    assert s["3:none"]["crates_over_offline"] == 1 and s["0:none"]["crates_over_lower_bound"] == 1.25
    assert s["3:none"]["closed_minus_base"][0] == pytest.approx(((0.5 - 0.4) + (0.45 - 0.3)) / 2)
    assert s["3:none"]["shelf_moves_per_item"] == pytest.approx(6 / 20)
    assert s["0:none"]["occupancy_closed_mean"] == pytest.approx((0.4 + 0.4 + 0.3) / 3)
    assert "|" in bench.markdown(s)


def test_bad_variant_exits_2(capsys):
    assert bench.main(["--variants", "3:maybe"]) == 2
    assert "bench_shelf: variant '3:maybe'" in capsys.readouterr().err


@pytest.mark.slow
def test_jobs_give_the_rows_of_one_process(tmp_path):
    """Each order's draws depend on its index only: two processes pack exactly what one does."""
    import json

    one, two = tmp_path / "one.json", tmp_path / "two.json"
    for jobs, out in ((1, one), (2, two)):
        assert bench.main(["--workload", "catalog", "--orders", "2", "--variants", "0:none,1:none", "--quiet",
                           "--jobs", str(jobs), "--json", str(out)]) == 0
    rows = [[{k: v for k, v in r.items()} for r in json.loads(p.read_text())["orders"]] for p in (one, two)]
    for r in (*rows[0], *rows[1]):
        for v in r["variants"].values():  # times differ from run to run
            for key in ("decision_ms_median", "decision_cpu_ms_median", "wall_s"):
                v.pop(key)
    assert rows[0] == rows[1] and len(rows[0]) == 2


def test_bad_jobs_exit_2(capsys):
    assert bench.main(["--jobs", "0"]) == 2
    assert "--jobs expects at least 1" in capsys.readouterr().err
