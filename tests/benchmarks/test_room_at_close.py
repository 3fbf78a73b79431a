"""The room-at-close analysis: a paired table, smart with other weights beside it, clear errors."""

from __future__ import annotations

import pytest

from tests.helpers import load_bench


def test_the_table_splits_the_crate_and_adds_smart_with_other_weights(capsys):
    bench = load_bench("room_at_close")
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "smart:none,dbl", "--containers", "1",
                       "--params", "w_top=0.0"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| cut |")]
    assert [r.split(" | ")[1] for r in rows] == ["smart:none", "dbl", "smart+params"]
    for r in rows:  # occupancy + trapped + open above = the crate
        occ, trapped, above = (float(r.split(" | ")[k].rstrip("%")) for k in (2, 4, 5))
        assert occ + trapped + above == pytest.approx(100.0, abs=0.3)


def test_another_container_and_several_weight_sets(capsys):
    bench = load_bench("room_at_close")
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "smart:none", "--containers", "1",
                       "--container", "300,200,150", "--first", "1", "--params", "w_top=0", "--params",
                       "w_top=0.3"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| cut |")]
    assert [r.split(" | ")[1] for r in rows] == ["smart:none", "smart+params1", "smart+params2"]
    assert "in a 300,200,150 mm container, 1 containers from container 1" in out
    assert "smart+params2: w_top=0.3" in out
    assert rows[2].split(" | ")[2:] == rows[0].split(" | ")[2:]  # the default's weights: packed alike


@pytest.mark.parametrize("argv, message", [
    (["--container", "800,700"], "L,W,H in mm"),
    (["--first", "-1"], "--first"),
    (["--params", "w_nothing=1"], "SmartParams field"),
    (["--params", "w_top=high"], "expected a number"),
    (["--params", ","], "expected k=v"),
    (["--params", "w_top=0:penalty"], "w_top: expected a number, got '0:penalty'"),
    (["--workloads", "nowhere"], "none of"),
])
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    assert load_bench("room_at_close").main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
