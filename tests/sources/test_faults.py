"""Faults on a schedule: cameras that fail and come back, recordings that cannot be written and then
can. For each, the station says so (phase and message), journals it, resumes on Retry once the
fault clears, and loses or repeats no confirmed step; the session then replays with no difference."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from smartpack.recording import SessionRecorder, read_journal
from smartpack.replay import replay_session
from smartpack.session import AWAIT_ITEM, CAMERA_LOST, MISPLACED, NO_PLACEMENT, PLANNED, Station
from smartpack.sources.base import SourceError
from smartpack.sources.checks import FrameChecks
from smartpack.sources.faults import FAULT_KINDS, Fault, FaultySource, half_size
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig

REPO = Path(__file__).resolve().parents[2]
STEPS = 3


def events(path: Path, name: str) -> list[dict]:
    return [r for r in read_journal(path / "journal.jsonl")[0] if r["event"] == name]


def operate(station: Station, steps: int, on_state=None, max_commands: int = 60):
    """The automatic operator: confirm, Retry after a fault or a failed look, a new container when
    nothing fits; until ``steps`` are confirmed. Returns every state it saw."""
    state, seen = station.state(), []
    for _ in range(max_commands):
        seen.append(state)
        if on_state is not None:
            on_state(state)
        if state.step > steps:  # steps 1..steps done: the next item is presented
            return seen
        if state.phase == PLANNED:
            state = station.confirm(state.step)
        elif state.phase == MISPLACED:  # the placement check saw it off its proposal: leave it as seen
            state = station.accept_placement(state.step)
        elif state.phase == NO_PLACEMENT:
            state = station.new_container()
        else:
            state = station.retry()
    raise AssertionError(f"no {steps} steps in {max_commands} commands: {[s.phase for s in seen[-5:]]}")


def test_faulty_source_delivers_each_fault_then_comes_back():
    cfg = StationConfig()
    src = FaultySource(SimSource(cfg, rng=0), [Fault(k, "container", i + 1) for i, k in enumerate(FAULT_KINDS)])
    good = src.container_frame()
    with pytest.raises(SourceError, match="injected stall"):
        src.container_frame()
    with pytest.raises(SourceError, match="disconnected"):
        src.container_frame()
    assert not src.container_frame().depth_raw.any()  # zeros
    small = src.container_frame()
    assert small.depth_raw.shape == (good.depth_raw.shape[0] // 2, good.depth_raw.shape[1] // 2)
    assert src.container_frame() is not None  # stale: the last good frame again
    back = src.container_frame()
    assert back.timestamp_s > good.timestamp_s and back.depth_raw.shape == good.depth_raw.shape
    assert [i.fault.kind for i in src.injected] == list(FAULT_KINDS)
    assert src.name == "sim" and src.goods  # the wrapped source's


def test_frame_checks_refuse_a_frame_of_another_size_or_an_old_timestamp():
    cfg = StationConfig()
    sim = SimSource(cfg, rng=0)
    check = FrameChecks()
    first = check("container", sim.container_frame())
    with pytest.raises(SourceError, match="640x360 frame where this camera's frames are 1280x720"):
        check("container", half_size(sim.container_frame()))
    with pytest.raises(SourceError, match="stale frame"):
        check("container", first)
    check("container", sim.container_frame())
    check("picker", first)  # each camera its own
    clockless = np.zeros((720, 1280), np.uint16)
    from dataclasses import replace

    check("clockless", replace(first, timestamp_s=0.0, depth_raw=clockless))
    check("clockless", replace(first, timestamp_s=0.0, depth_raw=clockless))  # no clock: not stale


@pytest.mark.parametrize("camera", ["picker", "container"])
@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_a_camera_fault_is_shown_journalled_and_survived(tmp_path, kind, camera):
    """The fault hits the camera's second request: the picker's look at the second item, or the
    container's capture right after step 0 was confirmed."""
    cfg = StationConfig()
    src = FaultySource(SimSource(cfg, rng=2), [Fault(kind, camera, at=1, requests=2)], stall_s=0.01)
    recorder = SessionRecorder(tmp_path, "s", cfg)
    station = Station(cfg, src, recorder)
    station.start()
    said: list[str] = []

    def watch(state):
        if state.phase in (CAMERA_LOST, AWAIT_ITEM) and state.message:
            said.append(f"{state.phase}: {state.message}")

    final = operate(station, STEPS, watch)[-1]
    recorder.close()
    assert len(src.injected) == 2 and {i.fault.kind for i in src.injected} == {kind}
    assert said, "the station never said anything was wrong"
    if (kind, camera) == ("zeros", "picker"):  # a look that sees nothing: a failed measurement, journalled
        assert said[0].startswith(AWAIT_ITEM) and "measurement -1: " in said[0], said
        assert any(e["code"] == -1 for e in events(tmp_path / "s", "measurement"))
    else:
        assert said[0].startswith(CAMERA_LOST) and f"{camera} camera: " in said[0], said
        errors = events(tmp_path / "s", "error")
        assert len(errors) == 2 and {e["camera"] for e in errors} == {camera}, errors
    assert final.step == STEPS + 1 and final.phase == PLANNED
    assert [e["step"] for e in events(tmp_path / "s", "confirm")] == list(range(1, STEPS + 1))  # none lost, none twice
    assert len(final.history) == STEPS and len(src.source.world.boxes) == STEPS
    report = replay_session(tmp_path / "s")
    assert report.intact and not report.differences, report.to_dict()


# --- recorder faults (in a subprocess: a file size limit is per process) ----------------------

RECORD_FAULT = r"""
import json, resource, subprocess, sys
from pathlib import Path
from smartpack.recording import SessionRecorder
from smartpack.session import CAMERA_LOST, NO_PLACEMENT, PLANNED, Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig

root, fault, steps = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
cfg = StationConfig()
recorder = SessionRecorder(root, "s", cfg)
station = Station(cfg, SimSource(cfg, rng=1), recorder)
state = station.start()
armed, failed, shown, commands = False, [], [], 0

def arm():  # the disk fills (a file size limit just above the recordings' size), or the folder turns read-only
    if fault == "disk_full":
        size = max(p.stat().st_size for p in recorder.path.glob("*.db3"))
        resource.setrlimit(resource.RLIMIT_FSIZE, (size + 4096, resource.RLIM_INFINITY))
    else:
        subprocess.run(["chattr", "+i", str(recorder.path)], check=True)

def clear():
    if fault == "disk_full":
        resource.setrlimit(resource.RLIMIT_FSIZE, (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    else:
        subprocess.run(["chattr", "-i", str(recorder.path)], check=True)

while state.step <= steps and commands < 60:
    commands += 1
    if state.step == 2 and not armed:  # after the first confirmation
        arm()
        armed = True
    try:
        if state.phase == PLANNED:
            state = station.confirm(state.step)
        elif state.phase == NO_PLACEMENT:
            state = station.new_container()
        else:
            state = station.retry()
    except OSError as exc:
        failed.append(str(exc))
        state = station.state()
        shown.append([state.phase, state.message])
        if len(failed) >= 2:  # a Retry on the full disk fails the same way; then the disk is freed
            clear()
recorder.close()
print(json.dumps({"failed": failed, "shown": shown, "step": state.step, "phase": state.phase}))
"""


def chattr_works(tmp_path: Path) -> bool:
    if shutil.which("chattr") is None:
        return False
    probe = tmp_path / "probe"
    probe.mkdir()
    ok = subprocess.run(["chattr", "+i", str(probe)], capture_output=True).returncode == 0
    subprocess.run(["chattr", "-i", str(probe)], capture_output=True)
    return ok


@pytest.mark.parametrize("fault", ["disk_full", "read_only"])
def test_a_recording_that_cannot_be_written_is_shown_journalled_and_survived(tmp_path, fault):
    """The disk fills (a file size limit, ``ulimit -f``) or the session folder turns read-only at step
    1; the station says why, journals it, a Retry on the same fault fails the same way, and once the
    fault clears a Retry resumes. Root ignores file modes, so as root the folder is made immutable
    (``chattr +i``: no file can be created in it), which is what a read-only folder does to a recording."""
    if fault == "read_only" and not (os.geteuid() == 0 and chattr_works(tmp_path)):
        pytest.skip("the folder is made read-only with chattr +i, which needs root and a file system that has it")
    proc = subprocess.run([sys.executable, "-c", RECORD_FAULT, str(tmp_path), fault, str(STEPS)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(out["failed"]) == 2, out
    why = "the file size limit" if fault == "disk_full" else "Operation not permitted"
    assert all(why in f for f in out["failed"]), out
    phase, message = out["shown"][0]
    assert phase == CAMERA_LOST and "could not be recorded" in message and why in message, out
    assert out["step"] == STEPS + 1 and out["phase"] == PLANNED, out
    session = tmp_path / "s"
    assert [e["step"] for e in events(session, "confirm")] == list(range(1, STEPS + 1))
    errors = events(session, "error")
    assert len(errors) == 2 and all("could not be recorded" in e["message"] for e in errors), errors
    records, warnings = read_journal(session / "journal.jsonl")
    assert not warnings and records[-1]["event"] == "session_end" and "error" not in records[-1]
    report = replay_session(session)
    assert report.intact and not report.differences, report.to_dict()
