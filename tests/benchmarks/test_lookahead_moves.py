"""The lookahead's move count: it counts the planner's own decisions and changes none."""

from __future__ import annotations

from smartpack.planning import lookahead
from smartpack.sim.assortments import tuning_set
from smartpack.sim.sweep import Task, run_task
from tests.helpers import load_bench


def test_counts_the_lookahead_decisions_and_leaves_them_as_they_were():
    bench = load_bench("lookahead_moves")
    w = tuning_set()[0]  # a grocery assortment: two distinct candidates at most decisions
    told = Task(w, 0, ("smart:order",), resolution_m=0.004)
    counts = bench.count_moves([told, Task(w, 1, ("smart:none",), resolution_m=0.004)])[w.name]
    placed = run_task(told)["planners"]["smart:order"]["items_placed"]
    assert 0 < counts["decisions"] <= placed + 1  # told the order: about one per item (not the greedy's 0)
    assert counts["moved"] <= counts["decisions"] and counts["alike"] <= counts["decisions"]
    assert lookahead.better_than_greedy.__name__ == "better_than_greedy"  # the wrapper is gone
    alone = bench.count_moves([told])[w.name]
    assert alone == {**counts, "items": placed}  # the untold container adds items, no decisions


def test_bad_input_is_one_line_and_exit_2(capsys):
    bench = load_bench("lookahead_moves")
    assert bench.main(["--planner", "nope"]) == 2
    assert bench.main(["--workloads", "tune-9999-x"]) == 2
    assert bench.main(["--containers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("lookahead_moves: ") for line in err)
