"""Screenshot of the dashboard on the simulated station after a few confirmed steps.

    .venv/bin/python scripts/screenshot.py docs/img/dashboard.png [--steps 6]

Uses Debian's chromium (headless, software WebGL) through Playwright.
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
    args = ap.parse_args()
    cfg = StationConfig()
    with tempfile.TemporaryDirectory() as d, SessionRecorder(d, "screenshot", cfg) as rec:
        station = Station(cfg, SimSource(cfg, rng=args.seed), rec)
        st = station.start()
        for _ in range(args.steps):
            if st.phase != PLANNED:
                break
            st = station.confirm(st.step)
        dash = Dashboard(station, port=args.port)
        dash._on_state(station.state())
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=ARGS)
                page = browser.new_page(viewport={"width": 1400, "height": 860})
                page.set_default_timeout(120_000)
                page.goto(dash.url)
                page.get_by_text(f"Step {st.step}").first.wait_for()
                time.sleep(6)  # software WebGL: let the streamed clouds render
                # Close viser's "software WebGL" notice so it does not cover the scene.
                for button in page.locator(".mantine-Notification-closeButton").all():
                    button.click()
                time.sleep(1)
                page.screenshot(path=args.out)
                browser.close()
        finally:
            dash.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
