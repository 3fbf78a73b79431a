"""The soak run's CI size: a short shift (200 steps) with every fault, two browsers and two kills.

The full run (2,000 steps, 20 kills) is a benchmark: ``benchmarks/soak.py`` (docs/reliability.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from smartpack.sources.faults import CAMERAS, FAULT_KINDS
from tests.helpers import load_bench


@pytest.mark.slow
def test_a_short_soak_survives_every_fault_and_every_kill(tmp_path):
    soak = load_bench("soak")
    out = tmp_path / "soak"
    result = soak.main(["--steps", "200", "--sample-every", "50", "--kills", "2", "--kill-after-s", "0", "5",
                        "--max-minutes", "40", "--out", str(out)])
    assert json.loads(out.with_suffix(".json").read_text())["targets"] == result["targets"]
    assert out.with_suffix(".png").stat().st_size > 1000
    t, run = result["targets"], result["long_run"]
    assert run["done"]["stopped"] == "steps" and (t["from_step"], t["to_step"]) == (50, 200)
    injected = {(f["kind"], f["camera"]) for f in run["done"]["camera_faults"]}
    assert injected == {(k, c) for k in FAULT_KINDS for c in CAMERAS}  # every fault, on both cameras
    assert t["recorder_faults_injected"] >= 1 and t["recorder_faults_cleared"] == t["recorder_faults_injected"]
    assert t["no_step_lost"], t["confirmed_vs_journalled"]
    assert t["replay_check_ok"], run["replay_check"]
    assert t["kills"] == t["kills_survived"] == 2, result["kills"]
    assert t["fds_flat"] and t["threads_flat"], t
    assert min(s["clients"] for s in run["samples"]) == 2  # both browsers connected throughout
    assert all(s["probe_cpu_ms"] > 0 and s["control_cpu_ms"] > 0 and s["probe_ratio"] > 0 for s in run["samples"])
    assert t["probe_ratio"] == [t_s["probe_ratio"] for t_s in (run["samples"][1], run["samples"][-1])]
    assert run["browser_reconnects"] == [0, 0], run["browser_closes"]  # no connection lost while the server ran
    assert all(closes and "(server stopping)" in closes[-1] for closes in run["browser_closes"])
    assert run["tracebacks"] == 0
    assert run["journal"]["errors"] >= len(injected)  # each camera fault journalled
    assert "| 200 |" in soak.report(result)  # the last sample's row of the docs' table


def test_the_report_prints_an_earlier_runs_json_and_refuses_what_is_none(tmp_path, capsys):
    """``--report`` turns a soak's JSON into docs/reliability.md's Markdown; figures an earlier
    version did not take (the probe) are "-"; a file that is no soak's JSON exits 2 with one line."""
    soak = load_bench("soak")
    saved = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "soak-100-steps.json"
    assert soak.main(["--report", str(saved)]) == 0
    text = capsys.readouterr().out
    assert "| 81 | 508 | 16 | 12 |" in text and "81 / 81 (none lost, none twice)" in text
    assert "no probe in this version" in text
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert soak.main(["--report", str(bad)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not a soak's JSON" in err
