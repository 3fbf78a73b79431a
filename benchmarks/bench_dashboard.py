"""Dashboard cost per scene update: server-side draw time and bytes sent to one browser.

    .venv/bin/python benchmarks/bench_dashboard.py [--steps 10] [--max-points 150000]

Runs the simulated station for ``--steps`` confirmations with the dashboard attached; for every
update, the time ``StationView.draw`` takes on the server (clouds, height map, boxes, panel images)
and the bytes a connected websocket client (speaking viser's protocol, same origin) receives for it.
The station's own work (rendering, measuring, planning) is outside both figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import threading
import time

import numpy as np
import viser
import websockets.sync.client

from app import scene
from app.dashboard import Dashboard
from smartpack.session import PLANNED, Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--max-points", type=int, default=scene.MAX_POINTS)
    ap.add_argument("--port", type=int, default=8099)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    scene.MAX_POINTS = args.max_points
    cfg = StationConfig()
    station = Station(cfg, SimSource(cfg, rng=4))
    st = station.start()
    dash = Dashboard(station, port=args.port)
    draw_s: list[float] = []
    original = dash.view.draw

    def timed(state, prev, title=None):
        t0 = time.perf_counter()
        original(state, prev, title)
        draw_s.append(time.perf_counter() - t0)

    dash.view.draw = timed
    received = [0]
    stop = threading.Event()

    def listen():
        with websockets.sync.client.connect(
            f"ws://127.0.0.1:{dash.port}/", origin=f"http://127.0.0.1:{dash.port}",
            subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=10,
        ) as ws:
            while not stop.is_set():
                try:
                    received[0] += len(ws.recv(timeout=0.2))
                except TimeoutError:
                    continue

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    time.sleep(2.0)
    dash._on_state(station.state())  # the first full scene
    time.sleep(2.0)
    bytes_per_update, points = [], []
    draw_s.clear()
    for _ in range(args.steps):
        if st.phase != PLANNED:
            break
        st = station.confirm(st.step)  # station work; the dashboard draws on its callback
        time.sleep(1.5)  # let the messages drain to the client
        before = received[0]
        # Redraw the same state from scratch (the cost of one full update: both clouds change).
        dash.view.draw(st, None)
        time.sleep(1.5)
        bytes_per_update.append(received[0] - before)
        points.append((len(dash.nodes["picker_cloud"].points), len(dash.nodes["container_cloud"].points)))
    stop.set()
    listener.join(timeout=5)
    dash.stop()
    full = np.array(draw_s[1::2]) * 1e3  # the from-scratch redraws (odd entries follow each confirm's draw)
    result = {
        "updates": len(bytes_per_update),
        "max_points_per_camera": args.max_points,
        "points_picker_container_median": [int(np.median([p[0] for p in points])),
                                           int(np.median([p[1] for p in points]))],
        "draw_ms_median": float(np.median(full)), "draw_ms_max": float(full.max()),
        "bytes_per_update_median": int(np.median(bytes_per_update)),
        "bytes_per_update_max": int(np.max(bytes_per_update)),
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
    }
    print(json.dumps(result, indent=1) if args.json else
          "\n".join(f"{k}: {v}" for k, v in result.items()))


if __name__ == "__main__":
    main()
