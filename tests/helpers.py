"""Helpers the test modules share (not a test module): polling, free ports, stations, benchmark scripts."""

from __future__ import annotations

import importlib.util
import socket
import subprocess
import sys
import time
from pathlib import Path

from smartpack.journal import schema as ev
from smartpack.journal.fold import SessionState, fold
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
    """A benchmark script (``benchmarks/NAME.py``) as a module, registered as ``NAME`` (a process pool pickles
    its functions by that name)."""
    path = ROOT / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def open_page(browser, dash, width: int = 1400, height: int = 900):
    """A new page of the dashboard ``dash`` in ``browser``, once its 3D view has drawn."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.set_default_timeout(120_000)  # software WebGL on a busy 2-core machine is slow
    page.goto(dash.url)
    # The 3D view's canvas (the page also holds hidden plot canvases).
    page.wait_for_function("[...document.querySelectorAll('canvas')].some(c => c.width > 100 && c.height > 100)")
    return page


FRAME_KEYS = ["frame", "code", "w_mm", "h_mm", "d_mm", "phi_deg", "px_mm", "py_mm", "center_x_mm", "center_y_mm",
              "time_ms"]  # `smartpack measure --json`: the keys of each frame (docs/architecture.md)


def smartpack(*args: str, timeout_s: float = 120, **kw) -> subprocess.CompletedProcess:
    """Run this venv's ``smartpack`` command (its script, else the module) and capture its output."""
    exe = Path(sys.executable).with_name("smartpack")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "smartpack.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout_s, **kw)


class Journal:
    """A journal written by hand, one event at a time (``seq`` and ``t`` counted)."""

    def __init__(self):
        self.records: list[dict] = []
        self.add(ev.JOURNAL, format=ev.JOURNAL_FORMAT, session="hand")
        self.add(ev.SESSION_START, source="sim", planner="smart", goods=[[0.2, 0.1, 0.05]])

    def add(self, event: str, **fields) -> Journal:
        self.records.append({"seq": len(self.records), "t": 100.0 + len(self.records), "event": event, **fields})
        return self

    def item(self, step: int, name: str, w_m: float = 0.2, ok: bool = True, x_m: float = 0.1,
             presented: bool = True) -> Journal:
        """An item presented (``presented``; else the held one), measured (w x 0.1 x 0.05 m) and planned at (x, 0.1)."""
        if presented:
            self.add(ev.ITEM_PRESENTED, step=step, name=name)
        self.add(ev.MEASUREMENT, step=step, picker_frame=len(self.records), code=0, reason="", w_m=w_m, h_m=0.1,
                 d_m=0.05, phi_rad=0.0, px_m=0.0, py_m=0.0, center_x_m=0.0, center_y_m=0.0, z_bottom_m=0.95,
                 round=False, time_s=0.01)
        return self.add(ev.PLAN, step=step, container_frame=0, seed=0, planner="smart", ok=ok,
                        reason="" if ok else "no room", x_m=x_m, y_m=0.1, yaw_rad=0.0, h_thres_m=0.0, cost=-1.0,
                        w_m=w_m, h_m=0.1, d_m=0.05, decision_s=0.02)

    def capture(self, step: int, container: int = 1, occupancy: float = 0.0) -> Journal:
        return self.add(ev.CONTAINER_CAPTURE, step=step, container=container, container_frame=0, occupancy=occupancy)

    def state(self, config: StationConfig | None = None) -> SessionState:
        return fold(self.records, config or StationConfig())
