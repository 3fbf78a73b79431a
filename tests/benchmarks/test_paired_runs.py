"""benchmarks/paired_runs.py: two runs of the same containers, paired by hand-checkable numbers."""

from __future__ import annotations

import pytest

from tests.helpers import load_bench


def run(per_container: dict[str, list[float]], seed: int = 0) -> dict:
    return {"seed": seed, "sensing": "rendered", "workloads": {
        w: {"planners": {"smart:none": {"occupancy_per_container": occ}}} for w, occ in per_container.items()}}


def test_the_interval_is_the_paired_t_interval():
    pr = load_bench("paired_runs")
    a = run({"w1": [0.40, 0.50], "w2": [0.30, 0.30, 0.30]})
    b = run({"w1": [0.42, 0.54], "w2": [0.30, 0.30, 0.30]})
    rows = pr.paired_table(a, b, "smart:none")
    # w1: differences 2 and 4 points, mean 3, sd sqrt(2), t(0.975, 1) = 12.706: half width 12.706.
    assert rows[2] == "| w1 | 2 | 45.0 | 48.0 | +3.0 [-9.7, +15.7] |"
    assert rows[3] == "| w2 | 3 | 30.0 | 30.0 | +0.0 [+0.0, +0.0] |"
    # all five: differences 2, 4, 0, 0, 0: mean 1.2, sd 1.789, t(0.975, 4) = 2.776: half width 2.22.
    assert rows[4] == "| all | 5 | 36.0 | 37.2 | +1.2 [-1.0, +3.4] |"


def test_runs_of_other_containers_are_refused(tmp_path, capsys):
    pr = load_bench("paired_runs")
    with pytest.raises(ValueError, match="different containers"):
        pr.paired_table(run({"w1": [0.4, 0.5]}), run({"w1": [0.4, 0.5]}, seed=1), "smart:none")
    (tmp_path / "a.json").write_text("{not json")
    (tmp_path / "b.json").write_text("{}")
    assert pr.main([str(tmp_path / "a.json"), str(tmp_path / "b.json")]) == 2
    assert capsys.readouterr().err.startswith("paired_runs: ")


def test_an_exact_run_pairs_with_a_rendered_one_only_when_asked():
    pr = load_bench("paired_runs")
    exact = {**run({"w1": [0.40, 0.50, 0.90]}), "sensing": "ideal"}
    rendered = run({"w1": [0.38, 0.46]})
    with pytest.raises(ValueError, match="sensing differs .* --across-sensing pairs them"):
        pr.paired_table(exact, rendered, "smart:none")
    with pytest.raises(ValueError, match="3 containers against 2 .--containers N"):
        pr.paired_table(exact, rendered, "smart:none", across_sensing=True)
    with pytest.raises(ValueError, match="--containers 3, but a run holds 2"):
        pr.paired_table(exact, rendered, "smart:none", across_sensing=True, containers=3)
    rows = pr.paired_table(exact, rendered, "smart:none", across_sensing=True, containers=2)
    # differences -2 and -4 points: mean -3, sd sqrt(2), t(0.975, 1) = 12.706: half width 12.706.
    assert rows[2] == "| w1 | 2 | 45.0 | 42.0 | -3.0 [-15.7, +9.7] |"


def test_the_command_line_passes_its_flags_and_refuses_bad_files(tmp_path, capsys):
    import json

    pr = load_bench("paired_runs")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({**run({"w1": [0.40, 0.50, 0.90]}), "sensing": "ideal"}))
    b.write_text(json.dumps(run({"w1": [0.38, 0.46]})))
    assert pr.main([str(a), str(b), "--across-sensing", "--containers", "2"]) == 0
    assert "| w1 | 2 | 45.0 | 42.0 | -3.0 [-15.7, +9.7] |" in capsys.readouterr().out
    assert pr.main([str(a), str(b), "--across-sensing", "--containers", "0"]) == 2
    assert "--containers must be at least 1" in capsys.readouterr().err
    for bad in ([1], {"workloads": [1]}, {"workloads": {}}, {"seed": 0, "workloads": {"w1": {"planners": {
            "smart:none": {"occupancy_per_container": []}}}}}):
        a.write_text(json.dumps(bad))
        b.write_text(json.dumps(bad))
        assert pr.main([str(a), str(b)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("paired_runs: ") and err.count("\n") == 1


def test_a_planner_of_one_run_pairs_with_another_planner_of_a_stored_run(tmp_path, capsys):
    import json

    pr = load_bench("paired_runs")
    stored = {"seed": 0, "sensing": "rendered", "workloads": {"w1": {"planners": {
        "de": {"occupancy_per_container": [0.30, 0.40]}, "smart:none": {"occupancy_per_container": [0.5, 0.5]}}}}}
    new = run({"w1": [0.34, 0.42]})
    rows = pr.paired_table(stored, new, "de", planner_b="smart:none")
    # differences 4 and 2 points: mean 3, sd sqrt(2), half width 12.706.
    assert rows[2] == "| w1 | 2 | 35.0 | 38.0 | +3.0 [-9.7, +15.7] |"
    with pytest.raises(ValueError, match="planner 'dbl' in A or 'smart:none' in B is not in both runs"):
        pr.paired_table(stored, new, "dbl", planner_b="smart:none")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(stored))
    b.write_text(json.dumps(new))
    assert pr.main([str(a), str(b), "--planner", "de", "--planner-b", "smart:none"]) == 0
    assert "| w1 | 2 | 35.0 | 38.0 | +3.0 [-9.7, +15.7] |" in capsys.readouterr().out


def test_families_pool_the_generated_assortments_of_a_family():
    pr = load_bench("paired_runs")
    a = run({"tune-1002-few-large": [0.40], "tune-1006-few-large": [0.50], "tune-1001-parcel": [0.3, 0.3], "rs": [0.7]})
    b = run({"tune-1002-few-large": [0.42], "tune-1006-few-large": [0.54], "tune-1001-parcel": [0.3, 0.3], "rs": [0.7]})
    rows = pr.paired_table(a, b, "smart:none", families=True)
    # few-large: differences 2 and 4 points, as in the first test; rs is no family; all: as in the first test.
    assert rows[-3:] == ["| family few-large | 2 | 45.0 | 48.0 | +3.0 [-9.7, +15.7] |",
                         "| family parcel | 2 | 30.0 | 30.0 | +0.0 [+0.0, +0.0] |",
                         "| all | 5 | 44.0 | 45.2 | +1.2 [-1.0, +3.4] |"]
    assert not any(r.startswith("| family") for r in pr.paired_table(a, b, "smart:none"))
    with pytest.raises(ValueError, match="--families: the runs hold no generated assortments"):
        pr.paired_table(run({"rs": [0.7]}), run({"rs": [0.7]}), "smart:none", families=True)
    with pytest.raises(ValueError, match="planner 'smart:none' in A or '' in B is not in both runs"):
        pr.paired_table(a, b, "smart:none", planner_b="")
