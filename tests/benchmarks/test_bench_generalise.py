"""The paired sweep: same numbers however it runs, paired containers, clear errors."""

from __future__ import annotations

import dataclasses
import functools
import json
import math

import numpy as np
import pytest

from smartpack.planning.smart import SmartParams, plan_smart
from smartpack.sim.assortments import Assortment, Good, Workload, fixed_workloads, tuning_set
from smartpack.sim.packing import pack_container, station_for
from smartpack.sim.sweep import PlannerSpec, Task, run_task, run_tasks, summarise
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig
from tests.helpers import load_bench


def tiny_tasks(planners=("smart", "dbl")) -> list[Task]:
    workloads = [tuning_set()[0], fixed_workloads()[2]]  # a grocery assortment and cut sequences
    return [Task(w, c, planners, resolution_m=0.004) for w in workloads for c in range(2)]


def occupancies(results):
    return [(r["workload"], r["container"], {p: v["occupancy"] for p, v in r["planners"].items()}) for r in results]


@pytest.mark.subprocess  # a process pool inside run_tasks
def test_one_process_and_two_give_the_same_numbers():
    tasks = tiny_tasks()
    assert occupancies(run_tasks(tasks, jobs=1)) == occupancies(run_tasks(tasks, jobs=2))


def test_a_planner_packs_the_same_container_alone_or_beside_others():
    t = tiny_tasks()[0]
    alone = run_task(Task(t.workload, t.container, ("dbl",), resolution_m=t.resolution_m))
    both = run_task(t)
    timed = ("decision_ms_median", "decision_cpu_ms_median")
    assert alone["planners"]["dbl"] == {**both["planners"]["dbl"], **{k: alone["planners"]["dbl"][k] for k in timed}}
    assert all(0 < alone["planners"]["dbl"][k] < 60e3 for k in timed)


@pytest.mark.rendering
def test_rendered_containers_are_paired_too():
    """The camera's noise of the k-th frame is the same draw for every planner of a container."""
    # One good of which about a dozen fit the crate: few frames to render.
    w = Workload("boxes", Assortment("boxes", (Good("box", 0.19, 0.14, 0.14, 1.0),)))
    alone = run_task(Task(w, 0, ("dbl",), sensing="rendered", resolution_m=0.004))
    both = run_task(Task(w, 0, ("hm", "dbl"), sensing="rendered", resolution_m=0.004))
    for key in ("occupancy", "items_placed", "closed"):
        assert alone["planners"]["dbl"][key] == both["planners"]["dbl"][key]


def test_summary_pairs_the_containers():
    results = [{"workload": "w", "container": c, "items": 9, "planners": {
        "a": {"occupancy": oa, "items_placed": 5, "unstable": 0, "decision_ms_median": 1.0, "knowledge": "none"},
        "b": {"occupancy": ob, "items_placed": 4, "unstable": 1, "decision_ms_median": 2.0, "knowledge": "none"}}}
        for c, (oa, ob) in enumerate([(0.5, 0.45), (0.6, 0.5), (0.55, 0.55), (0.7, 0.6)])]
    s = summarise(results[::-1], "a")["w"]["planners"]  # in any order: paired by container
    assert s["b"]["diff_mean"] == pytest.approx(-0.0625)
    assert s["b"]["diff_low"] == pytest.approx(-0.0625 - 3.182446 * (0.006875 / 3) ** 0.5 / 2, abs=1e-6)
    assert s["a"]["diff_mean"] == 0.0
    assert all(math.isnan(s[p]["standing_mean"]) for p in "ab")  # containers without standing_occupancy


def test_the_table_shows_what_stands():
    bench = load_bench("bench_generalise")
    r = run_task(tiny_tasks(("smart", "dbl"))[0])
    for v in r["planners"].values():
        assert 0 < v["standing_occupancy"] <= v["occupancy"]
        assert (v["standing_occupancy"] < v["occupancy"]) <= (v["unstable"] > 0)  # only what would tip falls
    s = summarise([r], "smart")
    w = tiny_tasks()[0].workload
    table = bench.markdown(s, {w.name: bench.setting(w)}, "smart")
    assert "| would tip | standing |" in table
    standing = 100 * r["planners"]["dbl"]["standing_occupancy"]
    (row,) = [line for line in table.splitlines() if line.startswith("| dbl |")]
    assert row.endswith(f"| {r['planners']['dbl']['unstable']} | {standing:.1f}% |")


def test_smart_with_changed_weights_packs_as_smart_with_those_params():
    t = tiny_tasks()[0]
    r = run_task(Task(t.workload, t.container, ("smart:none", "smart+w_top=0.3:none", "smart+w_top=0+top_k=2:none"),
                      resolution_m=t.resolution_m))["planners"]
    assert r["smart+w_top=0.3:none"]["occupancy"] == r["smart:none"]["occupancy"]  # the default value: the same
    base = station_for(StationConfig(), t.workload.container_size_m, margin_m=t.workload.margin_m)
    base = dataclasses.replace(base, planning=dataclasses.replace(base.planning, resolution_m=t.resolution_m))
    items = t.workload.container_items(np.random.default_rng([*t.entropy(), 0]))
    by_hand = pack_container(items, base, functools.partial(plan_smart, params=SmartParams(w_top=0.0, top_k=2)),
                             operator=SimulatedOperator(t.workload.error_m, t.workload.error_rad), sensing="ideal",
                             rng=np.random.default_rng([*t.entropy(), 1]))
    assert r["smart+w_top=0+top_k=2:none"]["occupancy"] == by_hand.occupancy
    assert by_hand.occupancy != r["smart:none"]["occupancy"]  # the changed weights pack this container otherwise
    assert SmartParams.changed(["w_top=0", "top_k=2"]) == SmartParams(w_top=0.0, top_k=2)


@pytest.mark.parametrize("spec, message", [
    ("dbl+w_top=0", "only smart takes changed weights"),
    ("smart+w_nothing=1", "expected k=v with k a SmartParams field"),
    ("smart+support=1", "expected k=v with k a SmartParams field"),
    ("smart+w_top=high", "w_top: expected a number, got 'high'"),
    ("smart+w_top=inf", "w_top: expected a finite number"),
    ("smart+top_k=2.5", "top_k: expected a whole number of at least 1"),
    ("smart+batch=0", "batch: expected a whole number of at least 1"),
    ("smart++w_top=0", "expected k=v with k a SmartParams field"),
    ("smart+w_top=0+w_top=1", "w_top is given twice"),
    ("smart+ w_top=0", "no spaces"),
])
def test_changed_weights_that_are_refused(spec, message):
    with pytest.raises(ValueError, match=message):
        PlannerSpec.parse(spec)


def test_signed_numbers_in_changed_weights():
    assert PlannerSpec.parse("smart+w_top=1e+3+top_k=+2:order").params == ("w_top=1e+3", "top_k=+2")
    assert SmartParams.changed(["hull_tests=0"]).hull_tests == 0  # the quadrant tests alone


def test_planner_names_and_knowledge_variants():
    assert PlannerSpec.parse("smart:blind").knowledge("order") == "none"
    assert PlannerSpec.parse("smart:order").knowledge("none") == "order"
    assert PlannerSpec.parse("dbl").knowledge("assortment") == "assortment"
    for bad in ("nope", "smart:sideways", "dbl:penalty"):
        with pytest.raises(ValueError, match="unknown planner"):
            PlannerSpec.parse(bad)


def test_command_line_table_and_json(tmp_path, capsys):
    bench = load_bench("bench_generalise")
    out = tmp_path / "g.json"
    rc = bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "dbl,hm", "--containers", "2",
                     "--resolution-mm", "4", "--jobs", "1", "--json", str(out), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "### cut: 2 containers" in text and "| hm | assortment |" in text
    data = json.loads(out.read_text())
    assert data["baseline"] == "dbl" and len(data["containers_raw"]) == 2
    assert set(data["workloads"]["cut"]["planners"]) == {"dbl", "hm"}
    assert data["smart_params"] == {} and data["planning_defaults"]["rollouts"] == StationConfig().planning.rollouts


def test_a_run_stores_the_params_each_smart_spec_packed_with(tmp_path, capsys):
    bench = load_bench("bench_generalise")
    out = tmp_path / "g.json"
    planners = "smart:none,smart+w_top=0+top_k=2:none,dbl"
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", planners, "--containers", "1",
                       "--resolution-mm", "4", "--jobs", "1", "--json", str(out), "--quiet"]) == 0
    stored = json.loads(out.read_text())["smart_params"]
    assert set(stored) == {"smart:none", "smart+w_top=0+top_k=2:none"}
    assert stored["smart:none"] == dataclasses.asdict(SmartParams())
    assert stored["smart+w_top=0+top_k=2:none"]["w_top"] == 0 and stored["smart+w_top=0+top_k=2:none"]["top_k"] == 2
    assert stored["smart:none"]["lookahead"]["candidates"] == SmartParams().lookahead.candidates


def test_a_stored_run_prints_again_against_another_baseline(tmp_path, capsys):
    bench = load_bench("bench_generalise")
    out = tmp_path / "g.json"
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "dbl,hm", "--containers", "2",
                       "--resolution-mm", "4", "--jobs", "1", "--json", str(out), "--quiet"]) == 0
    first = capsys.readouterr().out
    assert bench.main(["--table", str(out)]) == 0
    again = capsys.readouterr().out
    def tables(text):
        return text[text.index("### "):text.index("machine: ")]

    assert tables(again) == tables(first) and again.startswith(f"{out}: fixed set, ideal sensing")
    assert again.splitlines()[-1] == first.splitlines()[-1]  # the machine and the run's time
    assert bench.main(["--table", str(out), "--baseline", "hm"]) == 0
    rebased = capsys.readouterr().out
    data = json.loads(out.read_text())["workloads"]["cut"]["planners"]
    flipped = summarise(json.loads(out.read_text())["containers_raw"], "hm")["cut"]["planners"]["dbl"]
    assert flipped["diff_mean"] == pytest.approx(-data["hm"]["diff_mean"])
    assert "- hm (points)" in rebased and f"| {100 * flipped['diff_mean']:+.1f} |" in rebased


def test_a_stored_run_gives_its_own_goods_count_and_says_when_the_generator_changed(tmp_path, capsys):
    bench = load_bench("bench_generalise")
    out = tmp_path / "g.json"
    assert bench.main(["--set", "tuning", "--workloads", "tune-1000-grocery", "--planners", "dbl", "--containers",
                       "1", "--resolution-mm", "4", "--jobs", "1", "--json", str(out), "--quiet"]) == 0
    first = capsys.readouterr().out
    n = len(tuning_set()[0].assortment.goods)
    assert f"sensing, {n} goods" in first
    assert bench.main(["--table", str(out)]) == 0
    assert "note:" not in capsys.readouterr().out  # the same goods as today's generator draws
    run = json.loads(out.read_text())
    run["assortments"]["tune-1000-grocery"]["goods"].pop()
    out.write_text(json.dumps(run))
    assert bench.main(["--table", str(out)]) == 0
    again = capsys.readouterr().out
    assert f"sensing, {n - 1} goods" in again
    assert "note: the goods of tune-1000-grocery are not the ones the generator draws today" in again


def test_a_stored_run_gives_its_own_container_margin_and_error(tmp_path, capsys):
    bench = load_bench("bench_generalise")
    out = tmp_path / "g.json"
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "dbl", "--containers", "1",
                       "--resolution-mm", "4", "--jobs", "1", "--json", str(out), "--quiet"]) == 0
    assert "### cut: 1 containers, 600x400x300 mm, margin 0 mm, error +-0 mm / +-0 deg" in capsys.readouterr().out
    run = json.loads(out.read_text())
    assert run["settings"]["cut"] == {"container_mm": [600, 400, 300], "margin_mm": 0, "error_mm": 0,
                                      "error_deg": 0, "goods": None}
    run["settings"]["cut"].update(container_mm=[500, 400, 250], margin_mm=2, error_mm=1.5, error_deg=2)
    out.write_text(json.dumps(run))
    assert bench.main(["--table", str(out)]) == 0
    again = capsys.readouterr().out
    assert "### cut: 1 containers, 500x400x250 mm, margin 2 mm, error +-1.5 mm / +-2 deg" in again
    assert "note:" not in again
    del run["settings"]["cut"]["goods"]  # a setting short of a key: today's, not a traceback
    out.write_text(json.dumps(run))
    assert bench.main(["--table", str(out)]) == 0
    assert "note: the run stores no usable container, margin and error for its workloads" in capsys.readouterr().out
    del run["settings"]  # a run from before runs stored them: today's, and a note that says so
    out.write_text(json.dumps(run))
    assert bench.main(["--table", str(out)]) == 0
    old = capsys.readouterr().out
    assert "### cut: 1 containers, 600x400x300 mm, margin 0 mm" in old
    note = "note: the run stores no usable container, margin and error for its workloads; the tables give today's"
    assert note in old


def test_a_stored_run_prints_its_standing_occupancy(tmp_path, capsys):
    bench = load_bench("bench_generalise")
    out = tmp_path / "g.json"
    assert bench.main(["--set", "tuning", "--workloads", "tune-1002-few-large", "--planners", "dbl,hm",
                       "--containers", "2", "--resolution-mm", "4", "--jobs", "1", "--json", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert bench.main(["--table", str(out), "--measure", "standing"]) == 0
    text = capsys.readouterr().out
    assert "; the tables give the standing occupancy" in text.splitlines()[0]
    rows = json.loads(out.read_text())["containers_raw"]
    standing = summarise(rows, "dbl", "standing_occupancy")["tune-1002-few-large"]["planners"]["hm"]
    assert standing["occupancy_mean"] == pytest.approx(
        sum(r["planners"]["hm"]["standing_occupancy"] for r in rows) / 2)
    assert f"| hm | assortment | {100 * standing['occupancy_mean']:.1f}% |" in text
    for r in rows:  # a run stored without the standing occupancy cannot give its table
        for v in r["planners"].values():
            del v["standing_occupancy"]
    out.write_text(json.dumps({**json.loads(out.read_text()), "containers_raw": rows}))
    assert bench.main(["--table", str(out), "--measure", "standing"]) == 2
    assert capsys.readouterr().err.strip().endswith("its containers hold no standing_occupancy")
    assert bench.main(["--measure", "standing"]) == 2  # a live run's tables give both
    assert "--measure: goes with --table" in capsys.readouterr().err


def test_the_summary_counts_every_planner_but_the_baseline():
    bench = load_bench("bench_generalise")

    def container(w, c, occ):
        return {"workload": w, "container": c, "sensing": "ideal", "planners": {
            p: {"occupancy": o, "items_placed": 3, "unstable": 0, "decision_ms_median": 1.0, "knowledge": "none"}
            for p, o in occ.items()}}

    # w1: b is 10 points below a in both containers; w2: b is 2 below. c ties a everywhere.
    results = [container("w1", 0, {"a": 0.50, "b": 0.40, "c": 0.50}),
               container("w1", 1, {"a": 0.60, "b": 0.50, "c": 0.60}),
               container("w2", 0, {"a": 0.50, "b": 0.48, "c": 0.50}),
               container("w2", 1, {"a": 0.40, "b": 0.38, "c": 0.40})]
    cut = fixed_workloads()[2]
    text = bench.markdown(summarise(results, "c"), {"w1": bench.setting(cut), "w2": bench.setting(cut)}, "c")
    summary = text[text.index("Against c"):]
    assert "| a | 50.0% | 0 | 2 | 0 | 0 |" in summary  # a is never below c
    assert "| b | 44.0% | 0 | 0 | 2 | 1 |" in summary  # b below on both, 5+ points below on w1 only
    assert "| c |" not in summary


def test_a_run_against_another_baseline_stores_it(tmp_path, capsys):
    bench = load_bench("bench_generalise")
    out = tmp_path / "g.json"
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "dbl,hm", "--baseline", "hm",
                       "--containers", "2", "--resolution-mm", "4", "--jobs", "1", "--json", str(out), "--quiet"]) == 0
    data = json.loads(out.read_text())
    assert data["baseline"] == "hm"
    rows = data["workloads"]["cut"]["planners"]
    assert rows["hm"]["diff_mean"] == 0.0
    dbl, hm = (rows[p]["occupancy_per_container"] for p in ("dbl", "hm"))
    assert rows["dbl"]["diff_mean"] == pytest.approx(sum(d - h for d, h in zip(dbl, hm)) / 2)
    assert "- hm (points)" in capsys.readouterr().out


@pytest.mark.parametrize("stored, message", [
    ({"containers_raw": [1, 2], "planners": ["a"], "set": "test"}, "its containers are not a bench_generalise.py"),
    ({"containers_raw": [], "planners": ["a"], "set": "test"}, "the run holds no containers"),
    ({"containers_raw": [], "planners": ["a"], "set": "nosuch"}, "set must be one of"),
    ({"containers_raw": [], "planners": ["a"], "set": "test", "baseline": "b"}, "--baseline: 'b' is not in the run"),
    ({"containers_raw": [], "planners": [], "set": "test"}, "not a bench_generalise.py run"),
    ({"containers_raw": [], "planners": "smart", "set": "test"}, "not a bench_generalise.py run"),
    ([1], "not a bench_generalise.py run"),
])
def test_a_damaged_stored_run_is_a_one_line_error(stored, message, tmp_path, capsys):
    bench = load_bench("bench_generalise")
    path = tmp_path / "run.json"
    path.write_text(json.dumps(stored))
    assert bench.main(["--table", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize("argv, message", [
    (["--planners", "smart,bogus"], "unknown planner 'bogus'"),
    (["--planners", "dbl,hm", "--baseline", "de"], "--baseline: 'de' is not one of --planners"),
    (["--table", "nosuch.json"], "--table: nosuch.json: No such file or directory"),
    (["--table", __file__], "test_bench_generalise.py: not a bench_generalise.py run"),
    (["--table", __file__, "--json", "out.json"], "--table prints a stored run: --json does not go with it"),
    (["--containers", "0"], "--containers"),
    (["--workloads", "nosuch"], "no workload 'nosuch'"),
    (["--jobs", "0"], "--jobs"),
    (["--planners", "dbl,dbl"], "listed twice"),
])
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys):
    bench = load_bench("bench_generalise")
    assert bench.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@pytest.mark.subprocess  # ray.init starts Ray's processes
def test_the_same_tasks_on_a_local_ray_give_the_same_numbers():
    import ray  # the test extra installs it (a missing ray fails this test); `ray.init` takes 10-30 s here

    tasks = [Task(fixed_workloads()[2], c, ("dbl",), resolution_m=0.004) for c in range(2)]
    # A new local cluster, on loopback only (by default Ray's node takes the machine's LAN address).
    ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
    try:
        on_ray = run_tasks(tasks, ray_address="auto")  # the session initialised here is used as it is
    finally:
        ray.shutdown()
    assert occupancies(on_ray) == occupancies(run_tasks(tasks, jobs=1))


def test_without_ray_the_command_says_how_to_install_it(monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    bench = load_bench("bench_generalise")
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "dbl", "--containers", "1",
                       "--ray-address", "auto", "--quiet"]) == 2
    assert "pip install -e '.[ray]'" in capsys.readouterr().err


def test_an_unreachable_cluster_is_a_one_line_error_not_a_hang(capsys):
    pytest.importorskip("ray")
    bench = load_bench("bench_generalise")
    assert bench.main(["--set", "fixed", "--workloads", "cut", "--planners", "dbl", "--containers", "1",
                       "--ray-address", "127.0.0.1:1", "--quiet"]) == 2  # port 1: nothing listens, refused at once
    err = capsys.readouterr().err
    assert "cannot reach the Ray cluster at '127.0.0.1:1'" in err and err.count("\n") == 1


def test_workloads_without_error_are_packed_on_the_exact_height_map():
    cut = fixed_workloads()[2]
    assert cut.exact and cut.sensing("rendered") == "ideal"
    assert not tuning_set()[0].exact and tuning_set()[0].sensing("rendered") == "rendered"
    r = run_task(Task(cut, 0, ("dbl",), sensing="rendered", resolution_m=0.004))
    assert r["sensing"] == "ideal"
    ideal = run_task(Task(cut, 0, ("dbl",), resolution_m=0.004))
    assert r["planners"]["dbl"]["occupancy"] == ideal["planners"]["dbl"]["occupancy"]
