"""Screenshot of the dashboard on the simulated station after a few confirmed steps.

    .venv/bin/python scripts/screenshot.py docs/img/dashboard.png [--steps 6] [--size 1600x1000]

The dashboard runs as ``smartpack serve`` runs it (the live view streaming); the steps are
confirmed through it. Uses Debian's chromium (headless, software WebGL) through Playwright.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

from playwright.sync_api import sync_playwright

from app.dashboard import Dashboard
from smartpack.recording import SessionRecorder
from smartpack.session import PLANNED, Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--port", type=int, default=8097)
    ap.add_argument("--size", default="1600x1000", help="browser viewport, WIDTHxHEIGHT (default 1600x1000)")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    cfg = StationConfig()
    with tempfile.TemporaryDirectory() as d, SessionRecorder(d, "screenshot", cfg) as rec:
        station = Station(cfg, SimSource(cfg, rng=args.seed), rec)
        dash = Dashboard(station, port=args.port, live_view_hz=2.0)  # a software-WebGL page keeps up
        st = dash.start()
        for _ in range(args.steps):
            if st.phase != PLANNED:
                break
            st = dash._run(station.confirm, st.step).result()
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=ARGS)
                page = browser.new_page(viewport={"width": width, "height": height})
                page.set_default_timeout(120_000)
                page.goto(dash.url)
                page.get_by_text(f"Step {st.step}").first.wait_for()
                time.sleep(6)  # software WebGL: let the streamed clouds render
                # Close viser's "software WebGL" notice so it does not cover the scene.
                page.evaluate("document.querySelectorAll('.mantine-Notification-closeButton').forEach(b => b.click())")
                time.sleep(1)
                page.screenshot(path=args.out)
                browser.close()
        finally:
            dash.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
