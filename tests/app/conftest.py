"""Fixtures for the dashboard tests: an in-process dashboard on the simulated station, and a real
headless Chromium (Debian's, driven by Playwright; never a downloaded browser)."""

from __future__ import annotations

import os
import shutil
import socket
import time
from pathlib import Path

import pytest

from smartpack.session import Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run",
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"


def chromium_path() -> str:
    path = os.environ.get("SMARTPACK_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not path:
        pytest.fail("Chromium is missing: `make test` installs it (apt-get install chromium)")
    return path


def wait_for(predicate, timeout_s: float = 90.0, what: str = "condition"):
    """Poll ``predicate`` until it returns something truthy; fail after ``timeout_s``."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="session")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture()
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


def make_station(tmp_path: Path, seed: int = 3):
    from smartpack.recording import SessionRecorder

    config = StationConfig()
    recorder = SessionRecorder(tmp_path / "recordings", "browser-test", config)
    return Station(config, SimSource(config, rng=seed), recorder), recorder


@pytest.fixture()
def dashboard(tmp_path):
    from app.dashboard import Dashboard

    station, recorder = make_station(tmp_path)
    dash = Dashboard(station, port=free_port())
    dash.start()
    yield dash
    dash.stop()
    recorder.close()
