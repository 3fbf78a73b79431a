"""What the dashboard shows when a camera fails, or a frame cannot be recorded, and how it resumes."""

from __future__ import annotations

import subprocess

import pytest

from app.dashboard import Dashboard
from smartpack.recording import SessionRecorder
from smartpack.session import CAMERA_LOST, PLANNED, Station
from smartpack.sources.faults import Fault, FaultySource
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from tests.helpers import free_port


@pytest.fixture()
def faulty(tmp_path, request):
    """A dashboard on a simulated station with the faults a test gives (``indirect`` parametrization)."""
    cfg = StationConfig()
    source = FaultySource(SimSource(cfg, rng=3), getattr(request, "param", ()))
    recorder = SessionRecorder(tmp_path, "s", cfg)
    dash = Dashboard(Station(cfg, source, recorder), port=free_port())
    yield dash
    dash.stop()
    recorder.close()


@pytest.mark.parametrize("faulty", [[Fault("disconnect", "container", at=1)]], indirect=True)
def test_a_lost_camera_is_shown_in_red_and_retry_resumes(faulty):
    dash = faulty
    assert dash.start().phase == PLANNED
    state = dash._run(dash.station.confirm, 1).result()  # the container camera drops on the capture after it
    assert state.phase == CAMERA_LOST and state.step == 1  # the next item is not presented yet
    title, body, color = dash.last_notice
    assert (title, color) == ("Camera lost", "red") and "container camera: device disconnected" in body
    assert "camera lost" in dash.view.status_md.content and "container camera" in dash.view.status_md.content
    assert dash._run(dash.station.retry).result().phase == PLANNED  # the camera is back


def test_a_frame_that_cannot_be_recorded_is_shown_and_retry_resumes(faulty):
    dash = faulty
    dash.start()
    folder = dash.station.recorder.path
    if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i (a folder no file can be created in) needs root")
    try:
        state = dash._run(dash.station.confirm, 1).result()  # None: the command raised, and said so
        assert state is None
        title, body, color = dash.last_notice  # after "Station error", the state it left
        assert title == "Camera lost" and color == "red" and "could not be recorded: Operation not permitted" in body
        shown = dash._shown
        assert shown.phase == CAMERA_LOST and "could not be recorded" in shown.message
        assert "could not be recorded" in dash.view.status_md.content
    finally:
        subprocess.run(["chattr", "-i", str(folder)], check=True)
    assert dash._run(dash.station.retry).result().phase == PLANNED
    assert dash.station.state().step == 2
