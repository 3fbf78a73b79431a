"""Dashboard cost: full scene updates, and the live view's cloud stream.

    .venv/bin/python benchmarks/bench_dashboard.py [--steps 10] [--max-points 150000]
    .venv/bin/python benchmarks/bench_dashboard.py --stream 20 [--source sim|playback|both]

Without ``--stream``: runs the simulated station for ``--steps`` confirmations with the dashboard
attached; for every update, the time ``StationView.draw`` takes on the server (clouds, height map,
boxes, panel images) and the bytes a connected websocket client (speaking viser's protocol, same
origin) receives for it. The station's own work (rendering, measuring, planning) is outside both.

With ``--stream SECONDS``: the station waits for the operator (a proposal shown) while one client
is connected; for each source, the cloud updates per second of each camera, the server time per
update (building the cloud and handing it to viser), the bytes per second the client receives,
then how long presses (Retry, which measures and plans again) wait before the station acts on them
while the stream runs. ``playback`` is a continuous recording (30 fps, written here from the
simulator's frames, no session journal beside it), played as a live camera.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path

import msgspec
import numpy as np
import viser
import websockets.sync.client
from viser._messages import ViewerCameraMessage

from app import scene
from app.dashboard import STREAM_HZ, Dashboard
from smartpack.cli import run_script
from smartpack.session import PLANNED, Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig


class Client:
    """A websocket client of the dashboard speaking viser's protocol: counts the bytes it receives.

    It sends one camera message, as a browser does once it has drawn: viser counts a client as
    connected (``get_clients``) from then on, and the live view streams only to connected clients."""

    def __init__(self, port: int):
        self.port, self.received, self._stop = port, 0, threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()

    def _listen(self) -> None:
        camera = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.3, 0.2, 1.2), fov=1.0, near=0.01, far=100.0,
                                     image_height=1000, image_width=1200, look_at=(0.3, 0.2, 0.0),
                                     up_direction=(0.0, 0.0, 1.0))
        with websockets.sync.client.connect(
            f"ws://127.0.0.1:{self.port}/", origin=f"http://127.0.0.1:{self.port}",
            subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=10,
        ) as ws:
            ws.send(msgspec.msgpack.encode(camera.as_serializable_dict()))
            while not self._stop.is_set():
                try:
                    self.received += len(ws.recv(timeout=0.2))
                except TimeoutError:
                    continue

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def continuous_recordings(cfg: StationConfig, folder: Path, frames: int) -> tuple[Path, Path]:
    """A picker and a container recording of ``frames`` frames each at 30 fps: an item held over the
    picker camera and a crate with two items, each frame with its own simulated D435 noise."""
    from smartpack.geometry import DepthFrame
    from smartpack.recording import write_recording
    from smartpack.sim.d435 import apply_d435_artefacts
    from smartpack.sim.picker import picker_station_shapes
    from smartpack.sim.world import PlacedBox

    src = SimSource(cfg, rng=5)
    src.present_item()
    src.world.add(PlacedBox(0.2, 0.134, 0.122, 0.12, 0.09, 0.0))
    src.world.add(PlacedBox(0.095, 0.095, 0.26, 0.35, 0.06, 0.0))
    paths = []
    for role, sensor, shapes in (
        ("picker", src.picker_camera, picker_station_shapes(src.held, cfg.picker.z_picker_m)),
        ("container", src.container_camera, src.world.shapes()),
    ):
        renderer = sensor._renderer  # one ray cast; every frame draws the sensor's noise anew
        z, rc_scene = renderer.ideal_depth(shapes, sensor.T_world_camera)
        hidden = renderer.right_imager_hidden(rc_scene, z, sensor.model.baseline_m)
        recorded = [DepthFrame(apply_d435_artefacts(z, hidden, sensor.intrinsics.fx, sensor.model, sensor.rng),
                               sensor.intrinsics, sensor.model.depth_scale_m, k / 30.0, sensor.serial, k + 1)
                    for k in range(frames)]
        paths.append(write_recording(folder / f"{role}.db3", recorded))
    return paths[0], paths[1]


def stream_figures(dash: Dashboard, seconds: float, presses: int) -> dict:
    """Cloud updates per second and server ms per update over ``seconds`` of waiting, then the
    wait of ``presses`` Retry presses (press to the station acting on it) with the stream on."""
    client = Client(dash.port)
    wait_until = time.monotonic() + 60
    while not dash.server.get_clients() and time.monotonic() < wait_until:
        time.sleep(0.1)
    time.sleep(3.0)  # the first updates (a new cloud node each) are not the steady state
    for updates in dash.stream_updates.values():
        updates.clear()
    bytes0, t0 = client.received, time.monotonic()
    time.sleep(seconds)
    elapsed, sent = time.monotonic() - t0, client.received - bytes0
    result: dict = {"seconds": round(elapsed, 1), "bytes_per_s": int(sent / elapsed)}
    for camera, updates in dash.stream_updates.items():
        ms = np.array([u[1] for u in updates if u[0] >= t0]) * 1e3
        result[camera] = {"updates_per_s": round(len(ms) / elapsed, 1),
                          "server_ms_median": round(float(np.median(ms)), 1) if len(ms) else None,
                          "server_ms_p95": round(float(np.percentile(ms, 95)), 1) if len(ms) else None,
                          "points": len(dash.nodes[f"{camera}_cloud"].points)}
    def retry(started: list):
        started.append(time.perf_counter())
        return dash.station.retry()

    waits, done = [], []
    for _ in range(presses):
        time.sleep(1.0)  # the stream runs again between presses
        started = []
        t_press = time.perf_counter()
        dash._run(retry, started).result()
        waits.append(started[0] - t_press)
        done.append(time.perf_counter() - t_press)
    client.close()
    result["press_wait_ms_max"] = round(1e3 * max(waits), 1) if waits else None
    result["press_done_ms_median"] = round(1e3 * float(np.median(done)), 1) if done else None
    return result


def stream_main(args) -> None:
    import tempfile

    from smartpack.sources.playback import PlaybackSource

    cfg = StationConfig()
    results = {}
    for name in (["sim", "playback"] if args.source == "both" else [args.source]):
        with tempfile.TemporaryDirectory(prefix="bench-dashboard-") as tmp:
            if name == "sim":
                source = SimSource(cfg, rng=4)
            else:
                # Enough frames for the whole run at the view's rate, and the station's own reads.
                frames = int((args.stream + 6 + 2 * args.presses) * STREAM_HZ) + 30
                source = PlaybackSource(cfg, *continuous_recordings(cfg, Path(tmp), frames))
            station = Station(cfg, source)
            dash = Dashboard(station, port=args.port)
            dash.start()
            try:
                results[name] = stream_figures(dash, args.stream, args.presses)
            finally:
                dash.stop()
                source.close()
    results["machine"] = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    results["load_average"] = [round(x, 1) for x in os.getloadavg()]
    print(json.dumps(results, indent=1))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--max-points", type=int, default=scene.MAX_POINTS)
    ap.add_argument("--port", type=int, default=8099)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--stream", type=float, default=0.0, metavar="SECONDS",
                    help="measure the live view's cloud stream for SECONDS per source instead")
    ap.add_argument("--source", choices=("sim", "playback", "both"), default="both", help="--stream: which source")
    ap.add_argument("--presses", type=int, default=5, help="--stream: Retry presses to time with the stream on")
    args = ap.parse_args()
    if args.stream > 0:
        stream_main(args)
        return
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
    sys.exit(run_script(main))
