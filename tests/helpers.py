"""Helpers the test modules share (not a test module): polling, free ports, stations, benchmark scripts."""

from __future__ import annotations

import importlib.util
import socket
import time
from pathlib import Path

from smartpack.session import Station
from smartpack.sources.base import SourceError
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig

ROOT = Path(__file__).resolve().parents[1]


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


class FlakySource(SimSource):
    """The simulated station whose container camera can be unplugged."""

    unplugged = False

    def container_frame(self):
        if self.unplugged:
            raise SourceError("no frame for 5 s (unplugged?)")
        return super().container_frame()


def make_station(tmp_path: Path, seed: int = 3):
    """A recording Station on the simulated station, and its recorder (the caller closes it)."""
    from smartpack.recording import SessionRecorder

    config = StationConfig()
    recorder = SessionRecorder(tmp_path / "recordings", "browser-test", config)
    return Station(config, SimSource(config, rng=seed), recorder), recorder


def load_bench(name: str = "bench_plan"):
    """A benchmark script (``benchmarks/NAME.py``) as a module."""
    path = ROOT / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
