"""Session recordings: the journal, the per-camera recordings, replay --check, kill -9 and damaged sessions."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from smartpack.geometry import DepthFrame
from smartpack.recording import SessionRecorder, read_journal, resolve_session
from smartpack.replay import replay_session
from smartpack.session import NO_PLACEMENT, PLANNED, PLAYBACK_ENDED, Station
from smartpack.sources import open_source
from smartpack.sources.playback import PlaybackSource, RecordingError, read_depth_frames
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from tests.helpers import smartpack


def run_station(source, recorder, config, steps: int) -> None:
    """The automatic operator of ``smartpack record``: confirm every proposal."""
    station = Station(config, source, recorder)
    state = station.start()
    while state.step <= steps:  # steps 1..steps done
        if state.phase == PLANNED:
            state = station.confirm(state.step)
        elif state.phase == NO_PLACEMENT:
            state = station.new_container()
        else:
            break
    recorder.close()
    source.close()


@pytest.fixture(scope="module")
def sim_session(tmp_path_factory) -> Path:
    """A two-step session recorded from the simulated station (read-only for the tests)."""
    config = StationConfig()
    root = tmp_path_factory.mktemp("recordings")
    run_station(SimSource(config, rng=5), SessionRecorder(root, "sim", config), config, steps=2)
    return root / "sim"


@pytest.fixture()
def session_copy(sim_session, tmp_path) -> Path:
    dst = tmp_path / "recordings" / "copy"
    shutil.copytree(sim_session, dst)
    return dst


def events(session: Path, name: str) -> list[dict]:
    return [r for r in read_journal(session / "journal.jsonl")[0] if r["event"] == name]


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --- the recorder -------------------------------------------------------------------------------


def test_session_layout_journal_and_frames(tmp_path, config, picker_camera):
    rec = SessionRecorder(tmp_path, "s1", config)
    frames = [picker_camera.render([]) for _ in range(3)]
    assert [rec.record_frame("picker", f) for f in frames] == [0, 1, 2]
    r = rec.log("measurement", picker_frame=2, w_m=float("nan"), size=(1, 2), n=np.int64(3))
    assert r["seq"] == 1 and r["event"] == "measurement"
    rec.close()
    rec.close()  # idempotent
    assert sorted(p.name for p in rec.path.iterdir()) == ["journal.jsonl", "picker.db3", "station.toml"]
    assert StationConfig.__name__ and (rec.path / "station.toml").read_text() == config.to_toml()
    lines = [json.loads(line) for line in (rec.path / "journal.jsonl").read_text().splitlines()]
    assert [x["seq"] for x in lines] == [0, 1, 2]
    assert lines[0]["event"] == "journal" and lines[-1]["event"] == "session_end"
    assert lines[1]["w_m"] is None and lines[1]["size"] == [1, 2] and lines[1]["n"] == 3
    back = list(read_depth_frames(rec.path / "picker.db3"))
    assert len(back) == 3
    for a, b in zip(frames, back, strict=True):
        assert np.array_equal(a.depth_raw, b.depth_raw) and a.intrinsics == b.intrinsics and b.serial == a.serial


def test_recorder_refuses_other_cameras_and_bad_events(tmp_path, config, picker_camera):
    rec = SessionRecorder(tmp_path, None, config)
    f = picker_camera.render([])
    rec.record_frame("picker", f)
    with pytest.raises(ValueError, match="another camera"):
        rec.record_frame("picker", DepthFrame(f.depth_raw, f.intrinsics, f.depth_scale_m, serial="OTHER"))
    with pytest.raises(ValueError, match="camera must be one of"):
        rec.record_frame("side", f)
    with pytest.raises(ValueError, match="reserved"):
        rec.log("x", seq=3)
    with pytest.raises(ValueError, match="cannot record"):
        rec.log("x", value=object())
    rec.close()
    assert len(rec.path.name) == len("20261212-013000")


@pytest.mark.parametrize("name", ["../outside", "a/b", "/tmp/x", ".hidden", "", "..", "x" * 65, "a\\b"])
def test_session_name_is_never_a_path(tmp_path, config, name):
    with pytest.raises(ValueError, match="session name"):
        SessionRecorder(tmp_path / "recordings", name, config)
    assert not (tmp_path / "outside").exists()


def test_existing_session_is_never_overwritten(tmp_path, config):
    SessionRecorder(tmp_path, "same", config).close()
    before = (tmp_path / "same" / "journal.jsonl").read_bytes()
    with pytest.raises(ValueError, match="exists already"):
        SessionRecorder(tmp_path, "same", config)
    assert (tmp_path / "same" / "journal.jsonl").read_bytes() == before


def test_a_session_ended_by_an_exception_says_so_in_session_end(tmp_path, config):
    with pytest.raises(RuntimeError), SessionRecorder(tmp_path, "err", config) as rec:
        rec.log("session_start", source="sim")
        raise RuntimeError("driver bug\non two lines")
    end = events(rec.path, "session_end")[0]
    assert end["error"] == "RuntimeError: driver bug on two lines"
    with pytest.raises(KeyboardInterrupt), SessionRecorder(tmp_path, "ctrl-c", config):
        raise KeyboardInterrupt  # the operator stopping it: a clean end
    assert "error" not in events(tmp_path / "ctrl-c", "session_end")[0]
    report = replay_session(rec.path)
    assert not report.ended_cleanly and report.end_error == "RuntimeError: driver bug on two lines"


REPO = Path(__file__).resolve().parents[1]


def test_record_on_a_file_size_limit_ends_on_the_error_and_replay_and_export_say_so(tmp_path):
    """``smartpack record`` on a full disk stopped with one line (exit 2) but journalled ``session_end`` as
    on a clean end, and replay and export said "ended cleanly". A file size limit (``ulimit -f``) makes
    the recording's writes fail as a full disk does, with no root and no small file system: here the
    second picker frame does not fit."""
    limit = 700_000
    code = (f"import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit})); "
            "from smartpack.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "record", "--steps", "5", "--seed", "1", "--quiet",
                           "--recordings", str(tmp_path), "--session", "full"], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    message = proc.stderr.strip().removeprefix("smartpack record: error: ")
    assert message.startswith(f"the file size limit ({limit} bytes, ulimit -f) leaves no room"), message
    session = tmp_path / "full"
    records = read_journal(session / "journal.jsonl")[0]
    assert records[-1]["event"] == "session_end" and records[-1]["error"] == message

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "smartpack.cli", *args], cwd=REPO, capture_output=True,
                              text=True, timeout=120)

    out = cli("replay", str(session), "--check")
    assert out.returncode == 0, out.stderr  # what was recorded replays as recorded
    assert f"(ended on an error: {message})" in out.stdout and "ended cleanly" not in out.stdout
    out = cli("export", str(session), "--out", str(tmp_path / "review"))
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "review" / "full.json").read_text())
    assert not summary["ended_cleanly"] and summary["end_error"] == message
    page = (tmp_path / "review" / "full.html").read_text()
    assert "ended on an error: " in page and "ended cleanly" not in page


# --- replay -----------------------------------------------------------------------------------


def test_sim_session_replays_with_no_difference(sim_session):
    report = replay_session(sim_session)
    assert report.intact and report.ended_cleanly and not report.differences, report.to_dict()
    assert report.plans == len(events(sim_session, "plan")) >= 3
    assert report.measurements == len(events(sim_session, "measurement"))


def test_replay_check_finds_a_changed_decision(session_copy):
    journal = session_copy / "journal.jsonl"
    lines = journal.read_text().splitlines()
    n = next(i for i, line in enumerate(lines) if '"event":"plan"' in line)
    rec = json.loads(lines[n])
    rec["x_m"] += 0.002
    lines[n] = json.dumps(rec)
    n2 = next(i for i, line in enumerate(lines) if '"event":"plan"' in line and i > n)
    rec = json.loads(lines[n2])
    rec["cost"] += 1.0  # the score changes, the placement does not
    lines[n2] = json.dumps(rec)
    m = next(i for i, line in enumerate(lines) if '"event":"measurement"' in line)
    rec = json.loads(lines[m])
    rec["w_m"] -= 0.001
    lines[m] = json.dumps(rec)
    journal.write_text("\n".join(lines) + "\n")
    report = replay_session(session_copy)
    assert {(d.event, d.key) for d in report.differences} == {("plan", "x_m"), ("measurement", "w_m")}
    assert [(d.event, d.key) for d in report.notes] == [("plan", "cost")]  # the score alone is not a decision
    out = smartpack("replay", str(session_copy), "--check")
    assert out.returncode == 1, out.stderr
    assert "x_m recorded" in out.stdout and "2 difference(s)" in out.stdout


def test_sim_and_playback_sources_give_identical_measurements_and_plans(sim_session, tmp_path, config):
    # Played back from the session's folder, the station is told the recorded session's assortment.
    src = open_source("playback", config, picker_recording=sim_session / "picker.db3",
                      container_recording=sim_session / "container.db3")
    told = [(g.w_m, g.h_m, g.d_m) for g in SimSource(config).goods]
    assert [(g.w_m, g.h_m, g.d_m) for g in src.goods] == told and told
    run_station(src, SessionRecorder(tmp_path, "pb", config), config, steps=2)
    keys = ("code", "w_m", "h_m", "d_m", "phi_rad", "px_m", "py_m", "ok", "x_m", "y_m", "yaw_rad", "h_thres_m", "cost")
    for kind in ("measurement", "plan"):
        a, b = events(sim_session, kind), events(tmp_path / "pb", kind)
        assert len(a) == len(b) > 0
        for ra, rb in zip(a, b):
            assert {k: ra.get(k) for k in keys} == {k: rb.get(k) for k in keys}
    for cam in ("picker", "container"):
        a = list(read_depth_frames(sim_session / f"{cam}.db3"))
        b = list(read_depth_frames(tmp_path / "pb" / f"{cam}.db3"))
        assert len(a) == len(b) and all(np.array_equal(x.depth_raw, y.depth_raw) for x, y in zip(a, b))
    assert not replay_session(tmp_path / "pb").differences


def test_the_end_of_a_playback_ends_the_session_and_is_no_fault(sim_session, tmp_path, config):
    """Played to its end, a recording put the station in CAMERA_LOST: the dashboard showed the red
    "Camera lost" and a Retry that could never work. The end of a recording is the end of the session."""
    src = PlaybackSource(config, sim_session / "picker.db3", sim_session / "container.db3")
    recorder = SessionRecorder(tmp_path, "end", config)
    station = Station(config, src, recorder)
    state = station.start()
    while state.phase == PLANNED:
        state = station.confirm(state.step)
    assert state.phase == PLAYBACK_ENDED, state.message
    assert state.message.endswith("playback ended: 3 items placed; the container recording has no more frames "
                                  "(3 played)")
    assert state.placement is None and state.heightmap is None
    # Every command needs a frame the recording does not have: none changes anything.
    for command in (station.retry, station.skip, station.undo, station.new_container):
        after = command()
        assert (after.version, after.phase, len(after.placed)) == (state.version, PLAYBACK_ENDED, 3), command
    station.close()
    src.close()
    session = tmp_path / "end"
    assert events(session, "error") == []
    (end,) = events(session, "end_of_recording")
    assert end["camera"] == "container" and end["frames"] == 3
    assert "end of recording after 3 frames" in end["message"]
    report = replay_session(session)
    assert report.ended_cleanly and not report.differences and report.plans == 3


def test_record_on_a_playback_ends_the_session_at_the_end_of_the_recording(sim_session, tmp_path, capsys):
    """``smartpack record`` and the dashboard take the end of a playback from the same place
    (EndOfRecording, the Station's PLAYBACK_ENDED): the end after a step is a clean end, exit 0."""
    from smartpack.cli import main

    assert main(["record", "--source", "playback", "--picker-recording", str(sim_session / "picker.db3"),
                 "--container-recording", str(sim_session / "container.db3"), "--steps", "10",
                 "--recordings", str(tmp_path), "--session", "pb", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert events(tmp_path / "pb", "error") == []
    assert [e["camera"] for e in events(tmp_path / "pb", "end_of_recording")] == ["container"]


# --- kill -9 ----------------------------------------------------------------------------------


@pytest.mark.parametrize("trial", range(2))
def test_kill_9_of_smartpack_record_at_a_random_point_replays_up_to_there(tmp_path, trial):
    delay_s = float(np.random.default_rng([7, trial]).uniform(0.0, 3.0))
    root = tmp_path / "recordings"
    exe = Path(sys.executable).with_name("smartpack")
    proc = subprocess.Popen(
        [str(exe), "record", "--steps", "100", "--seed", str(trial), "--recordings", str(root), "--session", "k"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    journal = root / "k" / "journal.jsonl"
    try:
        assert proc.stdout.readline().strip() == str(root / "k")  # the session exists
        time.sleep(delay_s)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    printed = [int(line.split()[1].rstrip(":")) for line in out.splitlines() if ": planned:" in line]
    records, warnings = read_journal(journal)
    assert len(warnings) <= 1 and all("incomplete line" in w for w in warnings)  # only the last line may be torn
    planned_steps = {r["step"] for r in records if r["event"] == "plan" and r["ok"]}
    assert set(printed) <= planned_steps  # every step the recorder reported before the kill is in the journal
    report = replay_session(root / "k")
    assert not report.ended_cleanly
    assert report.stopped_at_seq is None, report.warnings  # every frame the journal refers to is there
    assert not report.differences, report.to_dict()
    assert report.plans == sum(r["event"] == "plan" for r in records)


SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample"


@pytest.mark.parametrize("trial", range(3))
def test_kill_9_of_a_recording_process_loses_nothing_it_reported(tmp_path, trial):
    """tests/record_stress.py appends frames and events back to back, so kills land inside appends too."""
    delay_s = float(np.random.default_rng([11, trial]).uniform(0.2, 1.2))
    script = Path(__file__).with_name("record_stress.py")
    cams = ("picker", "container")
    proc = subprocess.Popen(
        [sys.executable, str(script), str(tmp_path), "s", *(str(SAMPLE / f"{c}.db3") for c in cams)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        ready = proc.stdout.readline()
        first = proc.stdout.readline() if ready == "ready\n" else ""  # the delay runs from the first frame,
        time.sleep(delay_s if first else 0.0)  # however loaded the machine
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=30)
    # Once it failed here (CI beside two benchmarks, 2026-12-12): say why the script did not start.
    assert ready == "ready\n", f"record_stress.py exited {proc.returncode} before 'ready': {err.strip()[-1500:]}"
    reported = [line.split() for line in (first + out).splitlines(keepends=True) if line.endswith("\n")]
    assert reported and reported[0][0] == "picker", first
    session = tmp_path / "s"
    records, warnings = read_journal(session / "journal.jsonl")
    assert len(warnings) <= 1 and all("incomplete line" in w for w in warnings)
    assert int(reported[-1][2]) < len(records)  # every event reported before the kill is in the journal
    source = {c: list(read_depth_frames(SAMPLE / f"{c}.db3")) for c in cams}
    recorded = {c: list(read_depth_frames(session / f"{c}.db3")) for c in cams if (session / f"{c}.db3").exists()}
    for c in cams:
        n_reported = sum(r[0] == c for r in reported)
        assert n_reported <= len(recorded.get(c, [])) <= n_reported + 1  # at most one frame not yet logged
    for r in records:
        if r["event"] == "frame_recorded":
            got = recorded[r["camera"]][r["frame"]].depth_raw
            assert np.array_equal(got, source[r["camera"]][r["source_frame"]].depth_raw)


def _kill_inside_an_append(db3: Path) -> None:
    """A process killed while it appends a frame to ``db3``: the SQLite transaction is left half done."""
    code = (
        "import os, signal, sqlite3, sys\n"
        "db = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
        "db.execute('pragma cache_size=5'); db.execute('begin immediate')\n"
        "for i in range(8):\n"
        "    db.execute('insert into messages (topic_id, timestamp, data) values (10, ?, ?)', (10**15 + i,"
        " os.urandom(200000)))\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(db3)], timeout=60)
    assert proc.returncode == -signal.SIGKILL


def test_kill_inside_a_frame_append_rolls_back_to_the_last_frame(session_copy):
    db3 = session_copy / "picker.db3"
    before = [f.depth_raw for f in read_depth_frames(db3)]
    _kill_inside_an_append(db3)
    assert (session_copy / "picker.db3-journal").stat().st_size > 0  # the hot journal the SDK cannot read past
    damaged = digest(db3)
    after = list(read_depth_frames(db3))
    assert len(after) == len(before) and all(np.array_equal(a, b.depth_raw) for a, b in zip(before, after))
    report = replay_session(session_copy)
    assert not report.differences and report.stopped_at_seq is None, report.to_dict()
    assert digest(db3) == damaged  # reading never modifies a recording


# --- damaged sessions -------------------------------------------------------------------------


def test_torn_last_journal_line_replays_the_rest(session_copy):
    journal = session_copy / "journal.jsonl"
    n = len(journal.read_text().splitlines())
    with open(journal, "a") as f:
        f.write('{"seq": 99, "event": "pla')
    report = replay_session(session_copy)
    assert report.events == n and not report.differences
    assert len(report.warnings) == 1 and f"line {n + 1}: incomplete line" in report.warnings[0]
    assert report.complete  # the line a kill cut short was never a logged event: --check passes


@pytest.mark.parametrize("content", [b'{"seq": 0, "event": "sess', bytes(range(11, 256))],
                         ids=["torn-first-line", "random-bytes"])
def test_a_first_line_cut_short_is_damage_not_a_kill(session_copy, content):
    # A torn last line is a kill's, and the records before it replay; a torn first line leaves none, and a
    # check that compared nothing must not pass (random bytes without a newline read as one torn line).
    (session_copy / "journal.jsonl").write_bytes(content)
    report = replay_session(session_copy)
    assert report.stopped_at_seq == 0 and not report.complete
    assert any("line 1: not valid JSON" in w for w in report.warnings), report.warnings


def test_damaged_journal_line_ends_the_replay_there(session_copy):
    journal = session_copy / "journal.jsonl"
    lines = journal.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if '"event":"plan"' in line)
    lines[k] = lines[k][: len(lines[k]) // 2]
    journal.write_text("\n".join(lines) + "\n")
    report = replay_session(session_copy)
    assert report.events == k and report.plans == 0 and not report.differences
    assert "not valid JSON" in report.warnings[0] and "later line(s) ignored" in report.warnings[0]
    assert report.stopped_at_seq == k and not report.complete


@pytest.mark.parametrize(
    ("damage", "match"),
    [("text", "line 1: not valid JSON"), ("no header", "line 1: seq 1 where 0 was expected"),
     ("format 2", "line 1 is not a format 1 journal header")],
)
def test_replay_check_fails_on_a_journal_with_nothing_to_check(session_copy, damage, match):
    journal = session_copy / "journal.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    if damage == "text":
        journal.write_text("hello world\n")
    elif damage == "no header":
        journal.write_text("".join(lines[1:]))
    else:
        journal.write_text(lines[0].replace('"format":1', '"format":2') + "".join(lines[1:]))
    report = replay_session(session_copy)
    assert report.stopped_at_seq == 0 and report.measurements == report.plans == 0 and not report.complete
    assert any(match in w for w in report.warnings), report.warnings
    out = smartpack("replay", str(session_copy), "--check", "--json")
    assert out.returncode == 1 and json.loads(out.stdout)["stopped_at_seq"] == 0, out.stderr
    assert "check failed: the replay stopped at seq 0" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("number", ["NaN", "-Infinity", "1e400"])
def test_a_non_finite_number_in_the_journal_is_damage(session_copy, number):
    journal = session_copy / "journal.jsonl"
    lines = journal.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if '"event":"measurement"' in line)
    rec = json.loads(lines[k])
    lines[k] = json.dumps(rec).replace(json.dumps(rec["w_m"]), number, 1)
    journal.write_text("\n".join(lines) + "\n")
    records, warnings = read_journal(journal)
    assert len(records) == k and len(warnings) == 1 and f"line {k + 1}: non-finite number {number}" in warnings[0]
    report = replay_session(session_copy)
    assert report.stopped_at_seq == k and report.measurements == 0 and not report.differences


@pytest.mark.parametrize(
    ("event", "key", "value", "match"),
    [
        ("measurement", "picker_frame", "x", "picker_frame must be a frame index (0 or more), got 'x'"),
        ("measurement", "picker_frame", -1, "picker_frame must be a frame index (0 or more), got -1"),
        ("measurement", "w_m", None, "measurement lacks w_m"),  # None: the key is deleted
        ("measurement", "w_m", "abc", "w_m must be a number or null, got 'abc'"),
        ("plan", "container_frame", "x", "container_frame must be a frame index (0 or more), got 'x'"),
    ],
)
def test_an_event_replay_cannot_use_is_damage(session_copy, event, key, value, match):
    journal = session_copy / "journal.jsonl"
    lines = journal.read_text().splitlines()
    k = [i for i, line in enumerate(lines) if f'"event":"{event}"' in line][1]  # the second step's
    rec = json.loads(lines[k])
    if value is None:
        del rec[key]
    else:
        rec[key] = value
    lines[k] = json.dumps(rec)
    journal.write_text("\n".join(lines) + "\n")
    report = replay_session(session_copy)
    assert report.stopped_at_seq == rec["seq"] and not report.differences
    assert len(report.warnings) == 1 and f"journal seq {rec['seq']}: " in report.warnings[0]
    assert match in report.warnings[0], report.warnings
    out = smartpack("replay", str(session_copy), "--check")
    assert out.returncode == 1 and match in out.stderr and "check failed" in out.stderr, out.stderr


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        ("missing", "picker.db3: missing"),
        ("foreign", "not a database"),
        ("empty", "empty file"),
    ],
)
def test_damaged_picker_recording_replays_up_to_it(session_copy, damage, match):
    db3 = session_copy / "picker.db3"
    if damage == "missing":
        db3.unlink()
    elif damage == "foreign":
        db3.write_bytes(np.random.default_rng(0).bytes(8192))
    else:
        db3.write_bytes(b"")
    report = replay_session(session_copy)
    first = events(session_copy, "measurement")[0]["seq"]
    assert report.stopped_at_seq == first and report.measurements == 0
    assert len(report.warnings) == 1 and match in report.warnings[0] and "\n" not in report.warnings[0]
    out = smartpack("replay", str(session_copy), "--check")
    # Nothing differs in what could be replayed, but nothing was checked either.
    assert out.returncode == 1 and match in out.stderr and "check failed" in out.stderr, out.stderr
    assert "the rest is not checked" in out.stdout
    out = smartpack("replay", str(session_copy))
    assert out.returncode == 0 and match in out.stderr  # without --check: the partial replay, with its warning


@pytest.mark.parametrize("damage", ["missing", "truncated"])
def test_replay_check_fails_when_the_container_recording_is_damaged(session_copy, damage):
    db3 = session_copy / "container.db3"
    if damage == "missing":
        db3.unlink()
    else:
        db3.write_bytes(db3.read_bytes()[:100_000])
    report = replay_session(session_copy)
    assert report.stopped_at_seq == events(session_copy, "plan")[0]["seq"] and report.plans == 0
    assert report.measurements == 1 and not report.complete and len(report.warnings) == 1
    out = smartpack("replay", str(session_copy), "--check")
    assert out.returncode == 1 and "container.db3" in out.stderr and "check failed" in out.stderr, out.stderr


@pytest.mark.parametrize(("camera", "event"), [("picker", "measurement"), ("container", "plan")])
def test_a_recording_that_is_a_directory_is_damage_not_a_traceback(session_copy, camera, event):
    db3 = session_copy / f"{camera}.db3"
    db3.unlink()
    db3.mkdir()
    report = replay_session(session_copy)
    assert report.stopped_at_seq == events(session_copy, event)[0]["seq"]
    assert len(report.warnings) == 1 and f"{camera}.db3: not a file" in report.warnings[0]
    out = smartpack("replay", str(session_copy))
    assert out.returncode == 0 and "Traceback" not in out.stderr and out.stderr.count("\n") == 1, out.stderr


def test_truncated_recording_replays_the_frames_before_the_damage(session_copy):
    db3 = session_copy / "picker.db3"
    n = len(list(read_depth_frames(db3)))
    db3.write_bytes(db3.read_bytes()[: int(db3.stat().st_size * 0.8)])
    damaged = digest(db3)
    with pytest.raises(RecordingError, match="malformed"):
        list(read_depth_frames(db3))
    report = replay_session(session_copy)
    assert 1 <= report.measurements < n and not report.differences
    k = report.measurements  # the frames before the damage
    assert "malformed" in report.warnings[0] and f"using the {k} frame(s) before the damage" in report.warnings[0]
    assert f"picker.db3: holds {k} frame(s) before the damage; the journal names frame {k}" in report.warnings[1]
    measured = [r["seq"] for r in events(session_copy, "measurement")]
    assert report.stopped_at_seq == measured[report.measurements]
    assert digest(db3) == damaged


def swap_recordings(session: Path) -> None:
    """picker.db3 and container.db3 swapped, as by a user copying files by hand."""
    picker, container, tmp = session / "picker.db3", session / "container.db3", session / "swap.db3"
    picker.rename(tmp)
    container.rename(picker)
    tmp.rename(container)


def test_swapped_recordings_are_one_warning_and_nothing_is_replayed(session_copy):
    """Swapped, the container camera's frames were re-measured as picker frames, with no word of why."""
    swap_recordings(session_copy)
    report = replay_session(session_copy)
    assert report.stopped_at_seq == events(session_copy, "measurement")[0]["seq"] and not report.differences
    assert report.measurements == report.plans == 0 and len(report.warnings) == 1
    assert report.warnings[0].startswith(
        "picker.db3 and container.db3 are swapped: picker.db3 holds the container camera's frames (serial "
        "SIMCONTAINER, 1280x720), container.db3 holds the picker camera's frames (serial SIMPICKER, 1280x720); "
    ), report.warnings
    out = smartpack("replay", str(session_copy), "--check")
    assert out.returncode == 1 and "are swapped" in out.stderr and "check failed" in out.stderr, out.stderr
    shutil.copyfile(session_copy / "container.db3", session_copy / "picker.db3")  # the picker camera's, twice
    assert "do not match their cameras" in replay_session(session_copy).warnings[0]


def test_swapped_recordings_are_known_by_serial_and_by_intrinsics(tmp_path):
    """Cameras with serials of their own (station.toml names them), and a playback station that names none,
    whose cameras differ in their intrinsics."""
    from dataclasses import replace

    base = StationConfig()
    pc, cc = base.picker_camera, base.container_camera
    named = replace(base, picker_camera=replace(pc, serial="PICKER-1"), container_camera=replace(
        cc, serial="CONTAINER-2", intrinsics=replace(cc.intrinsics, ppx=cc.intrinsics.ppx + 4.0)))
    run_station(SimSource(named, rng=5), SessionRecorder(tmp_path, "named", named), named, steps=1)
    unnamed = replace(named, picker_camera=replace(named.picker_camera, serial=""),
                      container_camera=replace(named.container_camera, serial=""))
    src = PlaybackSource(unnamed, tmp_path / "named" / "picker.db3", tmp_path / "named" / "container.db3")
    run_station(src, SessionRecorder(tmp_path, "unnamed", unnamed), unnamed, steps=1)
    for session in (tmp_path / "named", tmp_path / "unnamed"):
        assert replay_session(session).intact
        swap_recordings(session)
        report = replay_session(session)
        assert len(report.warnings) == 1 and report.stopped_at_seq is not None, (session.name, report.warnings)
        assert report.warnings[0].startswith("picker.db3 and container.db3 are swapped: picker.db3 holds the "
                                             "container camera's frames (serial CONTAINER-2, 1280x720)")


def test_replay_bad_sessions_get_one_line_errors(tmp_path, session_copy):
    (tmp_path / "recordings" / "nojournal").mkdir(parents=True)
    (tmp_path / "recordings" / "empty").mkdir()
    (tmp_path / "recordings" / "empty" / "journal.jsonl").write_text("")
    cases = [("nojournal", "no such journal"), ("empty", "empty journal"), ("nothere", "no such session"),
             ("../etc", "not a session directory")]
    for name, match in cases:
        out = smartpack("replay", name, "--recordings", str(tmp_path / "recordings"))
        assert out.returncode == 2 and match in out.stderr and out.stderr.count("\n") == 1, (name, out.stderr)
    (session_copy / "station.toml").unlink()
    with pytest.raises(ValueError, match="no station.toml"):
        replay_session(session_copy)
    with pytest.raises(ValueError, match="session name"):
        resolve_session("..", tmp_path / "recordings")


def test_sample_session_replays_with_no_difference():
    sample = Path(__file__).resolve().parents[1] / "recordings" / "sample"
    report = replay_session(sample)
    assert report.intact and report.ended_cleanly and report.plans >= 3
    assert not report.differences, (
        "recordings/sample no longer replays identically: if the change to measurement or planning is intended, "
        "re-record it (rm -r recordings/sample && smartpack record --steps 3 --seed 1 --session sample)\n"
        + "\n".join(map(str, report.differences))
    )


def test_a_calibration_applied_mid_session_is_replayed_and_reviewed_with_it(tmp_path):
    """Replay and review used the session's station.toml throughout, so every decision after a
    calibration applied from the dashboard (journal ``reconfigure``) was replayed with the wrong one."""
    from dataclasses import replace

    from smartpack.review_states import load_session

    cfg = StationConfig()
    wider = replace(cfg, planning=replace(cfg.planning, margin_m=0.02))  # plans other spots than 5 mm
    recorder = SessionRecorder(tmp_path, "recalibrated", cfg)
    station = Station(cfg, SimSource(cfg, rng=4), recorder)
    state = station.confirm(station.start().step)
    state = station.reconfigure(wider)
    for _ in range(2):
        assert state.phase == PLANNED
        state = station.confirm(state.step)
    recorder.close()
    report = replay_session(recorder.path)
    assert report.intact and report.plans == 5 and not report.differences, report.differences
    session = load_session(recorder.path)
    assert any("configuration updated" in s.message for s in session.states) and not session.warnings
