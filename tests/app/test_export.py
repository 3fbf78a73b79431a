"""``smartpack export``: the review page opens from a file with no server; the CSV/JSON summary."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smartpack.recording import SessionRecorder
from smartpack.session import PLANNED, Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from smartpack.summary import CSV_COLUMNS


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    config = StationConfig()
    root = tmp_path_factory.mktemp("recordings")
    rec = SessionRecorder(root, "exp", config)
    station = Station(config, SimSource(config, rng=8), rec)
    state = station.start()
    for _ in range(2):
        assert state.phase == PLANNED, state.message
        state = station.confirm(state.step)
    state = station.undo()  # the second item comes out again
    station.skip()
    rec.close()
    return root / "exp"


def test_export_writes_summary_and_a_page_that_opens_without_a_server(session, tmp_path, browser):
    exe = Path(sys.executable).with_name("smartpack")
    out = subprocess.run([str(exe), "export", str(session), "--out", str(tmp_path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(tmp_path / f"exp.{ext}") for ext in ("html", "json", "csv")]
    summary = json.loads((tmp_path / "exp.json").read_text())
    outcomes = [it["outcome"] for it in summary["items"]]
    assert outcomes[:2] == ["placed", "undone"] and "skipped" in outcomes
    assert [b["step"] for b in summary["containers"][0]["boxes"]] == [1]
    assert summary["ended_cleanly"] and summary["source"] == "sim"
    assert summary["timings"]["decision"]["n"] == sum(it["ok"] is not None for it in summary["items"])
    occ = [p["occupancy"] for p in summary["occupancy"]]
    assert occ[0] == 0.0 and max(occ) > 0.0
    rows = list(csv.DictReader((tmp_path / "exp.csv").read_text().splitlines()))
    assert list(rows[0]) == list(CSV_COLUMNS) and len(rows) == len(summary["items"])
    assert float(rows[0]["w_mm"]) == summary["items"][0]["w_mm"]

    page = browser.new_page(viewport={"width": 1200, "height": 800})
    logs: list[str] = []
    page.on("console", lambda m: logs.append(m.text))
    page.on("request", lambda r: logs.append(f"request {r.url}"))
    page.goto((tmp_path / "exp.html").as_uri())
    # The 3D view's canvas (the client also holds hidden 0-size canvases), on a busy machine.
    page.wait_for_function("[...document.querySelectorAll('canvas')].some(c => c.width > 100 && c.height > 100)",
                           timeout=120_000)
    page.get_by_text("Smart Pack session exp").wait_for(timeout=30_000)
    for _ in range(300):
        if any("Embedded data loaded" in line for line in logs):
            break
        page.wait_for_timeout(100)
    assert any("Embedded data loaded" in line for line in logs), logs
    requests = [line for line in logs if line.startswith("request ") and not line.startswith("request file:")]
    assert not [r for r in requests if not r.startswith("request data:") and not r.startswith("request blob:")]
    embedded = json.loads(page.locator("#smartpack-summary").text_content())
    assert embedded["session"] == "exp"
    page.close()


def test_export_refuses_to_write_into_the_session(session):
    from smartpack.cli import main

    assert main(["export", str(session), "--out", str(session), "--no-html"]) == 2
    assert main(["export", str(session), "--out", str(session / "review"), "--no-html"]) == 2
    assert sorted(p.name for p in session.iterdir()) == ["container.db3", "journal.jsonl", "picker.db3", "station.toml"]


SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample"


def test_export_writes_strict_json_for_a_nan_in_the_journal(tmp_path, capsys):
    from smartpack.cli import main

    session = tmp_path / "nan"
    shutil.copytree(SAMPLE, session)
    journal = session / "journal.jsonl"
    lines = journal.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if '"event":"measurement"' in line)
    rec = json.loads(lines[k])
    lines[k] = json.dumps(rec).replace(json.dumps(rec["w_m"]), "NaN", 1)
    journal.write_text("\n".join(lines) + "\n")
    assert main(["export", str(session), "--out", str(tmp_path / "out"), "--no-html"]) == 0

    def refuse(constant):
        raise AssertionError(f"{constant} in the exported JSON")

    summary = json.loads((tmp_path / "out" / "nan.json").read_text(), parse_constant=refuse)
    assert summary["items"] == [] and f"line {k + 1}: non-finite number NaN" in summary["warnings"][0]
    out, err = capsys.readouterr()
    assert "non-finite number NaN" in err and "warning" not in out  # warnings go to stderr, as replay's do


def test_export_refuses_a_journal_whose_first_line_is_damaged(tmp_path, capsys):
    from smartpack.cli import main

    session = tmp_path / "torn"
    shutil.copytree(SAMPLE, session)
    (session / "journal.jsonl").write_bytes(b'{"seq": 0, "event": "jou')
    assert main(["export", str(session), "--out", str(tmp_path / "out"), "--no-html"]) == 2
    err = capsys.readouterr().err
    assert "nothing to export" in err and "line 1: not valid JSON" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("camera", ["picker", "container"])
@pytest.mark.parametrize(("damage", "match"), [("missing", "missing"), ("empty", "empty file"),
                                               ("text", "not a readable RealSense recording"),
                                               ("truncated", "not a readable RealSense recording")])
def test_export_warns_of_a_damaged_recording(tmp_path, capsys, camera, damage, match):
    from smartpack.cli import main

    session = tmp_path / "dmg"
    shutil.copytree(SAMPLE, session)
    db3 = session / f"{camera}.db3"
    if damage == "missing":
        db3.unlink()
    elif damage == "empty":
        db3.write_bytes(b"")
    elif damage == "text":
        db3.write_text("hello world\n")
    else:
        db3.write_bytes(db3.read_bytes()[:100_000])
    assert main(["export", str(session), "--out", str(tmp_path / "out"), "--no-html"]) == 0
    out, err = capsys.readouterr()
    assert out.split() == [str(tmp_path / "out" / f"dmg.{ext}") for ext in ("json", "csv")]
    assert err.count("\n") == 1 and err.startswith("smartpack export: warning: ") and f"{camera}.db3" in err, err
    assert match in err
    summary = json.loads((tmp_path / "out" / "dmg.json").read_text())
    assert len(summary["warnings"]) == 1 and match in summary["warnings"][0]
    assert len(summary["items"]) == 4  # the journal is intact: everything it holds is still exported


# app/export.py still passes viser's deprecated line_width (the subprocess tests above do not see the warning).
@pytest.mark.filterwarnings("ignore:The `line_width` parameter is deprecated:DeprecationWarning")
def test_export_reads_the_journal_and_each_recording_once(session, tmp_path, monkeypatch):
    """The recording check and the page's point cloud share one read of container.db3, the summary and the check
    one read of the journal (export decoded container.db3 twice and read the journal twice)."""
    import smartpack.recording
    import smartpack.summary
    from smartpack.cli import main
    from smartpack.sources import playback

    reads: list[str] = []
    read_frames, read_journal = playback._read_depth_frames, smartpack.recording.read_journal

    def counted_frames(path, shown):
        reads.append(Path(shown).name)
        yield from read_frames(path, shown)

    def counted_journal(path):
        reads.append(Path(path).name)
        return read_journal(path)

    monkeypatch.setattr(playback, "_read_depth_frames", counted_frames)
    monkeypatch.setattr(smartpack.recording, "read_journal", counted_journal)
    monkeypatch.setattr(smartpack.summary, "read_journal", counted_journal)
    assert main(["export", str(session), "--out", str(tmp_path)]) == 0
    assert sorted(reads) == ["container.db3", "journal.jsonl", "picker.db3"]


def test_the_recording_check_gives_each_cameras_last_recorded_frame(session, tmp_path):
    """The page's point cloud is the container camera's last recorded frame, as before the check shared its read."""
    from smartpack.recording import read_journal
    from smartpack.replay import check_recordings, load_session_config
    from smartpack.sources.playback import read_depth_frames

    config = load_session_config(session)
    warnings, last = check_recordings(session, read_journal(session / "journal.jsonl")[0], config)
    assert warnings == []
    for camera in ("picker", "container"):
        recorded = list(read_depth_frames(session / f"{camera}.db3"))
        assert np.array_equal(last[camera].depth_raw, recorded[-1].depth_raw), camera
    damaged = tmp_path / "damaged"
    shutil.copytree(session, damaged)
    (damaged / "container.db3").unlink()
    records = read_journal(damaged / "journal.jsonl")[0]
    named = max(r["container_frame"] for r in records if "container_frame" in r)
    warnings, last = check_recordings(damaged, records, config)
    assert warnings == [f"container.db3: missing; the journal names frame {named}"] and last["container"] is None


def test_export_warns_of_swapped_recordings(session, tmp_path, capsys):
    from smartpack.cli import main

    swapped = tmp_path / "swapped"
    shutil.copytree(session, swapped)
    (swapped / "picker.db3").rename(swapped / "tmp.db3")
    (swapped / "container.db3").rename(swapped / "picker.db3")
    (swapped / "tmp.db3").rename(swapped / "container.db3")
    assert main(["export", str(swapped), "--out", str(tmp_path / "out"), "--no-html"]) == 0
    summary = json.loads((tmp_path / "out" / "swapped.json").read_text())
    assert summary["warnings"][0].startswith("picker.db3 and container.db3 are swapped: "), summary["warnings"]
    assert "are swapped" in capsys.readouterr().err
