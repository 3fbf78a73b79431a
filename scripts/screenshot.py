"""Screenshot of the dashboard on the simulated station after a few confirmed steps.

    .venv/bin/python scripts/screenshot.py docs/img/dashboard.png [--steps 6] [--size 1600x1000] [--no-misplaced]

The dashboard runs as ``smartpack serve`` runs it (the live view streaming); the steps are
confirmed through it. With ``--misplaced`` (the default) the simulated operator then puts one item
grossly off, so the picture shows the placement check: its warning, the footprint seen beside the
proposal, Accept as placed and Re-check. Uses Debian's chromium (headless, software WebGL) through
Playwright.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time

import cv2
import numpy as np
from playwright.sync_api import sync_playwright

from app.dashboard import Dashboard
from smartpack.recording import SessionRecorder
from smartpack.session import MISPLACED, PLANNED, Station
from smartpack.sim.world import SimulatedOperator
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]


def coloured_pixels(png: bytes, canvas_width: int) -> int:
    """Strongly coloured pixels in the 3D canvas (left of the panel) of a screenshot."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :canvas_width]
    return int((cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[..., 1] > 120).sum())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--port", type=int, default=8097)
    ap.add_argument("--size", default="1600x1000", help="browser viewport, WIDTHxHEIGHT (default 1600x1000)")
    ap.add_argument("--misplaced", action=argparse.BooleanOptionalAction, default=True,
                    help="end on an item the check sees off its proposal (default); --no-misplaced: a proposal")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    cfg = StationConfig()
    with tempfile.TemporaryDirectory() as d, SessionRecorder(d, "screenshot", cfg) as rec:
        source = SimSource(cfg, rng=args.seed)
        station = Station(cfg, source, rec)
        dash = Dashboard(station, port=args.port, live_view_hz=2.0)  # a software-WebGL page keeps up
        st = dash.start()
        for _ in range(args.steps):
            if st.phase != PLANNED:
                break
            st = dash._run(station.confirm, st.step).result()
        if args.misplaced:
            # A gross error the check sees (put off or turned; one not put in shows no footprint).
            source.operator = SimulatedOperator(gross_error_share=1.0)
            for _ in range(8):
                if st.phase == PLANNED:
                    st = dash._run(station.confirm, st.step).result()
                if st.phase != MISPLACED or st.observed.found:
                    break
                st = dash._run(station.accept_placement, st.step).result()
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=ARGS)
                page = browser.new_page(viewport={"width": width, "height": height})
                page.set_default_timeout(120_000)
                page.goto(dash.url)
                page.get_by_text(f"Step {st.step}").first.wait_for()
                if st.phase == MISPLACED:
                    page.get_by_role("button", name="Accept as placed").wait_for()
                # Software WebGL on a busy machine: the page draws the scene pale until it has taken in
                # the scene's backlog; wait until the canvas shows the clouds' colours.
                t_end = time.monotonic() + 300
                while coloured_pixels(page.screenshot(), width * 2 // 3) < 20_000 and time.monotonic() < t_end:
                    time.sleep(3)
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
