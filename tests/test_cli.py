"""Bad input at the command line: one line on stderr, a non-zero exit, nothing left behind.

Each case was found by trying the commands as a user would; before its fix it gave a traceback,
ran forever or left an empty session behind.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smartpack.cli import main
from smartpack.geometry import DepthFrame
from smartpack.recording import write_recording
from smartpack.station import StationConfig

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "recordings" / "sample"


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_record_with_an_unknown_planner_makes_no_session(tmp_path, capsys):
    for planner in ("foo", ""):
        assert main(["record", "--steps", "1", "--recordings", str(tmp_path / "rec"), "--session", "s",
                     "--planner", planner, "--quiet"]) == 2
        assert "unknown planner" in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "rec" / "s").exists()


def test_record_into_a_file_or_an_unwritable_folder(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["record", "--steps", "1", "--recordings", str(afile), "--session", "s", "--quiet"]) == 2
    assert _one_line(capsys.readouterr().err) == f"smartpack record: error: File exists: {afile}"
    assert main(["export", str(SAMPLE), "--out", str(afile / "sub")]) == 2
    assert "Not a directory" in _one_line(capsys.readouterr().err)


@pytest.mark.rendering  # record renders the simulated station inside smartpack.cli
def test_record_stops_when_nothing_can_be_measured(tmp_path, capsys):
    """A configuration under which no item is ever measurable (here A_min of 0.1 m2, more than any
    simulated good's footprint) once made ``record`` skip items forever; it now stops after MAX_SKIPS
    items in a row."""
    from smartpack.commands.record import MAX_SKIPS

    text = StationConfig().to_toml().replace("a_min_m2 = 0.0004", "a_min_m2 = 0.1")
    assert "a_min_m2 = 0.1" in text
    cfg = tmp_path / "amin.toml"
    cfg.write_text(text)
    rec = tmp_path / "rec"
    # A skipped item is a step too: more steps than MAX_SKIPS, so the run meets its limit first.
    assert main(["record", "--steps", str(MAX_SKIPS + 5), "--recordings", str(rec), "--session", "s",
                 "--config", str(cfg), "--quiet"]) == 1
    assert f"stopped: {MAX_SKIPS} items in a row could not be measured" in capsys.readouterr().err
    journal = (rec / "s" / "journal.jsonl").read_text()
    assert journal.count('"event":"skip"') == MAX_SKIPS
    end = json.loads(journal.splitlines()[-1])
    assert end["event"] == "session_end"
    assert end["error"].startswith(f"{MAX_SKIPS} items in a row could not be measured")


def test_an_a_min_larger_than_the_container_floor_is_refused(tmp_path, capsys):
    """``picker.a_min_m2`` had no upper bound: 1000 m2 loaded, and every picker frame was "no object" forever."""
    cfg = tmp_path / "amin.toml"
    cfg.write_text(StationConfig().to_toml().replace("a_min_m2 = 0.0004", "a_min_m2 = 1000.0"))
    for argv in (["record", "--steps", "1", "--recordings", str(tmp_path / "rec"), "--quiet"],
                 ["measure", str(SAMPLE / "picker.db3"), "--json"]):
        assert main([*argv, "--config", str(cfg)]) == 2
        assert _one_line(capsys.readouterr().err) == (
            f"smartpack {argv[0]}: error: {cfg}: picker.a_min_m2 must be below the container floor, 0.6 x 0.4 m = "
            "0.24 m^2: no item that fits would be measured; got 1000.0")
    assert not (tmp_path / "rec").exists()


def test_record_from_playback_that_records_no_step_fails(tmp_path, capsys):
    """A picker recording in which nothing can be measured (no depth at all): the session ends at the
    end of the playback with no step."""
    K = StationConfig().picker_camera.intrinsics.to_intrinsics()
    blank = [DepthFrame(np.zeros((K.height, K.width), np.uint16), K, 0.001, 1.0 + i / 30, "PICKER1", i + 1)
             for i in range(4)]
    picker = write_recording(tmp_path / "blank.db3", blank)
    assert main(["record", "--source", "playback", "--picker-recording", str(picker),
                 "--container-recording", str(SAMPLE / "container.db3"), "--steps", "2",
                 "--recordings", str(tmp_path), "--session", "blank", "--quiet"]) == 1
    assert "playback ended: 0 items placed;" in capsys.readouterr().err


def test_measure_refuses_a_container_recording(capsys):
    """``measure`` of a session's container.db3 reported the crate as a 604 x 402 x 202 mm object."""
    assert main(["measure", str(SAMPLE / "container.db3"), "--json"]) == 2
    assert _one_line(capsys.readouterr().err) == (
        f"smartpack measure: error: {SAMPLE / 'container.db3'}: holds the container camera's frames (serial "
        "SIMCONTAINER); measure reads a picker camera's recording")


def test_record_refuses_swapped_recordings(tmp_path, capsys):
    """The two recordings swapped (the simulator's serials tell them apart): refused before the session."""
    assert main(["record", "--source", "playback", "--picker-recording", str(SAMPLE / "container.db3"),
                 "--container-recording", str(SAMPLE / "picker.db3"), "--steps", "2",
                 "--recordings", str(tmp_path), "--session", "swap", "--quiet"]) == 2
    assert "are the picker and container recordings swapped?" in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "swap").exists()


def test_a_container_too_large_for_memory_is_refused(capsys):
    assert main(["simulate", "--container", "6000x4000x3000", "--containers", "1", "--sensing", "ideal",
                 "--quiet"]) == 2
    assert "container.inner_size_m must be at most 2 m a side" in _one_line(capsys.readouterr().err)


def test_count_and_seed_flags_name_themselves(capsys):
    assert main(["demo", "--items", "0"]) == 2
    assert _one_line(capsys.readouterr().err) == "smartpack demo: error: --items must be at least 1, got 0"
    for argv in (["demo", "--seed", "-1"], ["record", "--seed", "-1"], ["bench", "measure", "--seed", "-1"],
                 ["serve", "--seed", "-1", "--no-record"]):
        assert main(argv) == 2
        assert "--seed must be >= 0, got -1" in _one_line(capsys.readouterr().err)


def test_replay_with_an_empty_planner_name_is_refused(capsys):
    assert main(["replay", str(SAMPLE), "--planner", ""]) == 2
    assert "unknown planner ''" in _one_line(capsys.readouterr().err)


def test_serve_refuses_a_bad_orders_file_before_the_session(tmp_path, capsys):
    bad = tmp_path / "orders.csv"
    bad.write_text("order,name,w_mm\nA,milk,70\n")
    argv = ["serve", "--recordings", str(tmp_path / "rec"), "--port", "0"]
    assert main([*argv, "--orders", str(bad)]) == 2
    assert "missing column h_mm" in _one_line(capsys.readouterr().err)
    assert main([*argv, "--orders", str(tmp_path / "none.csv")]) == 2
    assert "no such orders file" in _one_line(capsys.readouterr().err)
    bad.write_text("order,name,w_mm,h_mm,d_mm\nA,milk,70,70,200\nA,tray,595,100,100\n")  # fits, not with the margin
    assert main([*argv, "--orders", str(bad)]) == 2
    assert "order A: item 2 (tray, 595 x 100 x 100 mm) does not fit an empty" in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "rec").exists()


@pytest.mark.rendering  # the simulated station's empty crate is rendered inside serve
def test_serve_on_the_simulated_station_refuses_a_good_its_camera_leaves_no_room_for(tmp_path, capsys):
    orders = tmp_path / "orders.csv"
    orders.write_text("order,name,w_mm,h_mm,d_mm\nA,milk,70,70,200\nA,juice,100,100,298\n")
    argv = ["serve", "--recordings", str(tmp_path / "rec"), "--port", "0", "--orders", str(orders)]
    assert main(argv) == 2
    assert "order A: item 2 (juice, 100 x 100 x 298 mm) fits nowhere in an empty" in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "rec").exists()


def _paired_run(path: Path) -> str:
    occ = [0.4, 0.5, 0.6]
    path.write_text(json.dumps({"seed": 0, "sensing": "ideal", "workloads": {
        f"w{k}": {"planners": {"smart:none": {"occupancy_per_container": occ}}} for k in range(200)}}))
    return str(path)


@pytest.mark.parametrize("what", ["smartpack demo", "smartpack --help", "a benchmark's table"])
def test_output_piped_into_a_reader_that_stops_ends_quietly(tmp_path, what):
    """`smartpack demo | head -1`: no traceback and no error line, exit 141 as after SIGPIPE; the same for
    argparse's help, which exits from inside the command."""
    if what.startswith("smartpack"):
        argv = ["-m", "smartpack.cli", *what.split()[1:]]
    else:  # every benchmark script ends through smartpack.cli.run_script
        argv = [str(REPO / "benchmarks" / "paired_runs.py"), _paired_run(tmp_path / "a.json"),
                _paired_run(tmp_path / "b.json")]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # as a shell runs it: stdout buffered
    with subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO,
                          env=env) as proc:
        proc.stdout.close()  # the reader is gone before the first line: every write fails
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=120) == 141, err
    assert err == ""


@pytest.mark.parametrize("argv", [["serve", "--port", "notaport"], ["nosuch"], ["bench"], ["simulate", "--bogus"]])
def test_a_malformed_command_line_gives_one_line(argv, capsys):
    """argparse's own errors print the whole usage first; the command's are one line that points to --help."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("smartpack") and ": error: " in line and line.endswith("--help)")


def test_help_is_still_the_whole_help(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["simulate", "--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: smartpack simulate") and "--planner NAME" in out


def test_a_broken_pipe_that_is_not_stdouts_is_an_error(capsys, monkeypatch):
    """stdout is fine (here pytest's capture, no file descriptor): the broken pipe is another's, so it is
    reported, not taken for `| head`."""
    import smartpack.commands.devices as devices

    def broken(args):
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(devices, "run", broken)
    assert main(["devices"]) == 2
    assert "smartpack devices: error: Broken pipe" in _one_line(capsys.readouterr().err)
