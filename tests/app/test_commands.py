"""``smartpack serve`` and ``review`` on bad input: one line on stderr and an exit, never a hang or a traceback."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from app.dashboard import Dashboard
from smartpack.recording import read_journal
from smartpack.replay import replay_session
from smartpack.session import Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from tests.helpers import free_port

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample"


def smartpack(*args: str, timeout_s: float = 60) -> subprocess.CompletedProcess:
    """The command as a module of this checkout (the venv's ``smartpack`` script may run another one)."""
    return subprocess.run([sys.executable, "-m", "smartpack.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout_s)


def error_line(proc: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("args", [
    ("review", str(SAMPLE), "--port", "99999"),
    ("review", str(SAMPLE), "--port", "-1"),
    ("serve", "--no-record", "--port", "70000"),
])
def test_a_port_out_of_range_is_refused(args):
    proc = smartpack(*args)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr  # no usage block before it
    assert error_line(proc).endswith(f"argument --port: expected a port number 0-65535, got '{args[-1]}' "
                                     f"(see smartpack {args[0]} --help)")


@pytest.mark.parametrize("args, reason", [
    (("serve", "--no-record", "--host", "999.1.1.1"), "999.1.1.1:{port}: unknown host"),
    (("serve", "--no-record", "--host", "nonexistent.invalid"), "nonexistent.invalid:{port}: unknown host"),
    (("review", str(SAMPLE), "--host", "999.1.1.1"), "999.1.1.1:{port}: unknown host"),
    (("serve", "--no-record", "--host", "192.0.2.1"), "192.0.2.1:{port}: not an address of this machine"),
])
def test_an_address_that_cannot_be_bound_is_refused(args, reason):
    port = free_port()
    proc = smartpack(*args, "--port", str(port))
    assert proc.returncode == 2
    assert f"error: cannot listen on {reason.format(port=port)}" in error_line(proc)
    assert "warning" not in proc.stderr  # refused before anything else happened


@pytest.mark.parametrize("command", [("serve", "--no-record"), ("review", str(SAMPLE))])
def test_a_port_in_use_is_refused(command):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = smartpack(*command, "--port", str(port))
    assert proc.returncode == 2
    assert f"error: cannot listen on 127.0.0.1:{port}: port in use" in error_line(proc)


def test_an_unknown_planner_leaves_no_session_folder(tmp_path):
    proc = smartpack("serve", "--planner", "foo", "--recordings", str(tmp_path / "recordings"), "--port", "0")
    assert proc.returncode == 2
    assert "error: unknown planner 'foo'" in error_line(proc)
    assert not (tmp_path / "recordings").exists()


def test_serve_with_a_config_that_cannot_work_ends_with_one_line(tmp_path):
    """``planning.margin_m = inf`` once failed in ``Station.start`` and left a dead dashboard running;
    the loader now refuses it, and serve ends before any dashboard starts."""
    config = tmp_path / "station.toml"
    text = (ROOT / "station.toml").read_text()
    assert "margin_m = 0.005" in text
    config.write_text(text.replace("margin_m = 0.005", "margin_m = inf"))
    proc = smartpack("serve", "--config", str(config), "--port", "0", "--recordings", str(tmp_path / "rec"))
    assert proc.returncode == 2
    assert error_line(proc) == f"smartpack serve: error: {config}: planning.margin_m must be finite, got inf"
    assert "Smart Pack dashboard" not in proc.stdout  # no URL of a dashboard that cannot work


def test_a_serve_whose_station_fails_to_start_journals_the_failed_start(tmp_path):
    """The station's first frame cannot be recorded (a file size limit, ``ulimit -f``, as a full disk):
    the session folder's journal once ended as a clean session with nothing in it, or with no
    ``session_end`` at all when the disk refused it (a session killed mid-way, to review and replay).
    Its ``session_end`` now says the station did not start, and why."""
    limit = 100_000
    code = (f"import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit})); "
            "from smartpack.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "serve", "--port", "0", "--recordings", str(tmp_path),
                           "--session", "s"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    line = error_line(proc)
    assert line.startswith("smartpack serve: error: the station did not start: OSError: ") and "ulimit -f" in line
    records, warnings = read_journal(tmp_path / "s" / "journal.jsonl")
    assert not warnings and [r["event"] for r in records] == ["journal", "session_start", "error", "session_end"]
    assert records[2]["camera"] == "container" and "could not be recorded" in records[2]["message"]
    assert records[-1]["error"] == line.removeprefix("smartpack serve: error: ")
    report = replay_session(tmp_path / "s")
    assert not report.ended_cleanly and report.end_error.startswith("the station did not start: OSError")


class _FailingContainerCamera(SimSource):
    """A simulated station whose container camera fails in a way the Station does not handle (a
    driver bug: not a SourceError), so ``Station.start`` raises."""

    def container_frame(self):
        raise RuntimeError("driver bug")


def test_dashboard_start_raises_what_the_station_start_raised():
    cfg = StationConfig()
    dash = Dashboard(Station(cfg, _FailingContainerCamera(cfg, rng=0)), port=free_port())
    try:
        with pytest.raises(RuntimeError, match="driver bug"):
            dash.start()
    finally:
        dash.stop()
