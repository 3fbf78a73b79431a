"""The cut sequences' search: its packings are real (replayed as boxes) and never below the base planner's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from smartpack.domain import Item
from smartpack.sim.assortments import cut_items
from smartpack.sim.packing import pack_container, station_for
from smartpack.station import StationConfig
from tests.helpers import load_bench

CRATE = (0.6, 0.4, 0.3)


def test_the_search_packs_at_least_the_base_planner_and_its_packing_replays():
    bench = load_bench("cut_bound")
    items = cut_items(CRATE, 3)
    base = bench.base_planner(CRATE)
    alone = bench.rollout(base, base.cm.heights, items)
    searched, expanded = bench.search(items, base, beam=3, branch=3)
    single, expanded_single = bench.search(items, base, beam=1, branch=1)
    assert single == alone  # no branching: the base planner alone
    assert expanded > expanded_single  # it did branch
    assert bench.volume_m3(searched) > bench.volume_m3(alone)  # and found more (on this cut: 72.1% against 66.8%)
    assert bench.replay(searched, CRATE)[1] == 0


def test_a_sequence_in_a_buildable_order_is_packed_whole():
    """Four slabs of the crate's floor, each on the one before: the search and the base planner pack 100%."""
    bench = load_bench("cut_bound")
    slabs = [Item(0.6, 0.4, 0.075, 0.0, "cut")] * 4
    base = bench.base_planner(CRATE)
    for puts in (bench.rollout(base, base.cm.heights, slabs), bench.search(slabs, base, 2, 2)[0]):
        assert len(puts) == 4
        assert bench.replay(puts, CRATE) == (pytest.approx(1.0), 0)


def test_a_packing_the_crate_cannot_hold_is_refused():
    bench = load_bench("cut_bound")
    floor = bench.Put(0.3, 0.2, 0.6, 0.4, 0.2, 0.2)
    assert bench.replay([floor], CRATE) == (pytest.approx(0.2 / 0.3), 0)
    for wrong in ([floor, bench.Put(0.3, 0.2, 0.6, 0.4, 0.4, 0.2)],  # its top 100 mm above H_max
                  [bench.Put(0.25, 0.2, 0.6, 0.4, 0.2, 0.2)],  # 50 mm through the wall at x = 0
                  [floor, bench.Put(0.3, 0.2, 0.2, 0.2, 0.1, 0.1)]):  # not where the world drops it (on the floor box)
        with pytest.raises(AssertionError):
            bench.replay(wrong, CRATE)


def test_told_the_order_places_each_piece_at_a_position_that_replays():
    bench = load_bench("cut_bound")
    items = cut_items(CRATE, 5)
    base = bench.base_planner(CRATE)
    puts = bench.told_the_order(items, base, branch=3, rollouts=2, rng=np.random.default_rng(0))
    assert 0 < len(puts) <= len(items)
    assert bench.replay(puts, CRATE)[1] == 0
    assert np.array_equal(base.cm.heights, bench.base_planner(CRATE).cm.heights)  # the empty crate is untouched
    one = bench.told_the_order(items, base, branch=1, rollouts=2, rng=np.random.default_rng(0))
    assert one == bench.rollout(base, base.cm.heights, items)  # one position each: the base planner's


def test_with_no_shelf_the_first_crate_is_the_planners_container_and_a_shelf_keeps_every_piece():
    bench = load_bench("cut_bound")
    items = cut_items(CRATE, 3)
    config = station_for(StationConfig(), CRATE, margin_m=0.0)
    alone = pack_container(items, config, "smart", sensing="ideal", rng=0)
    none = bench.with_shelf(items, CRATE, 0, (0.4, 0.3), "none", np.random.default_rng(0))
    assert none["occupancy"] == pytest.approx(alone.occupancy) and none["shelf_moves"] == 0
    assert none["items_placed"] == len(items) and none["crates"] > 1  # the rest went into more crates
    shelved = bench.with_shelf(items, CRATE, 3, (0.6, 0.4), "none", np.random.default_rng(0))
    assert shelved["items_placed"] == len(items) and shelved["unstable"] == 0
    assert shelved["shelf_moves"] > 0 and shelved["occupancy"] > none["occupancy"]


def test_a_run_writes_its_containers_and_pairs_with_a_stored_run(tmp_path, capsys):
    bench = load_bench("cut_bound")
    stored = tmp_path / "stored.json"
    stored.write_text(json.dumps({"containers_raw": [
        {"workload": "cut", "container": 0, "planners": {"smart:none": {"occupancy": 0.5}}}]}))
    out = tmp_path / "run.json"
    assert bench.main(["--containers", "1", "--beam", "2", "--branch", "2", "--paired", str(stored),
                       "--planners", "smart:none", "--json", str(out)]) == 0
    row = json.loads(out.read_text())["containers"][0]
    assert row["smart:none"] == 0.5 and row["occupancy"] >= row["base_occupancy"]
    printed = capsys.readouterr().out
    assert "| stored `smart:none` | 1 | 50.0% | +0.0 |" in printed
    searched = f"| searched, the sequence known: beam 2 x 2 positions | 1 | {100 * row['occupancy']:.1f}% |"
    assert searched in printed
    assert bench.main(["--table", str(out), str(out), "--paired", str(stored), "--planners", "smart:none"]) == 0
    again = capsys.readouterr().out
    assert again.count("searched, the sequence known") == 1  # a packing met twice is printed once
    assert searched in again
    assert bench.main(["--table", str(out)]) == 0  # nothing stored: paired with the base planner alone
    alone = capsys.readouterr().out
    assert "- base planner alone (10 mm), points" in alone
    assert "| base planner alone (10 mm) | 1 | {:.1f}% | +0.0 |".format(100 * row["base_occupancy"]) in alone


def test_a_stored_run_without_every_container_is_refused_before_the_search(tmp_path, capsys):
    bench = load_bench("cut_bound")
    stored = tmp_path / "stored.json"
    stored.write_text(json.dumps({"containers_raw": [
        {"workload": "cut", "container": 0, "planners": {"smart:none": {"occupancy": 0.5}}}]}))
    with pytest.raises(SystemExit) as e:
        bench.main(["--containers", "2", "--paired", str(stored), "--planners", "smart:none"])
    assert e.value.code == 2
    assert "smart:none did not pack cut container 1" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["--beam", "0"], ["--containers", "0"], ["--rollouts", "-1"],
                                  ["--paired", "/nonexistent.json"], ["--json", "/nonexistent/run.json"],
                                  ["--shelf-slots", "x"], ["--shelf-slots", "99"], ["--slot-mm", "400"],
                                  ["--table", "/nonexistent.json"], ["--table", str(Path(__file__))], ["--seed", "-1"],
                                  ["--json", "/"], ["--baseline", "smart:none"]])
def test_bad_input_is_one_line_and_exit_2(args, capsys):
    bench = load_bench("cut_bound")
    with pytest.raises(SystemExit) as e:
        bench.main(args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cut_bound.py: error: ")
