"""A recorded session as one self-contained HTML review page (no server needed to open it).

The 3D scene is built in a headless viser server and written with viser's scene serializer
(``server.get_scene_serializer()``); ``StateSerializer.as_html`` embeds it in viser's single-file
client build (``window.__VISER_EMBED_DATA__``), whose player steps through the session: one
placement per second, with the container as the container camera saw it after the last step.
A summary panel (items, occupancy over time, timings) is added as plain HTML.
"""

from __future__ import annotations

import contextlib
import html
import io
import json
import socket

import numpy as np

from app.scene import (
    colors_by_height,
    container_cloud,
    container_outline_segments,
    default_camera_pose,
    yaw_quaternion,
)
from smartpack.recording import session_end_text
from smartpack.station import StationConfig

STEP_S = 1.0  # player time per placement
MAX_CLOUD_POINTS = 60_000  # keeps the page a few MB


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _occupancy_svg(points: list[dict], width: int = 320, height: int = 90) -> str:
    """An inline SVG polyline of occupancy against time."""
    pts = [(p["t_s"], p["occupancy"]) for p in points if p.get("occupancy") is not None]
    if len(pts) < 2:
        return ""
    t_max = max(t for t, _ in pts) or 1.0
    o_max = max(max(o for _, o in pts), 0.01)
    xy = " ".join(f"{4 + (width - 8) * t / t_max:.1f},{height - 14 - (height - 24) * o / o_max:.1f}" for t, o in pts)
    return (
        f'<svg width="{width}" height="{height}" role="img" aria-label="occupancy over time">'
        f'<polyline fill="none" stroke="#2a7" stroke-width="2" points="{xy}"/>'
        f'<text x="4" y="{height - 2}" font-size="10">0 s</text>'
        f'<text x="{width - 60}" y="{height - 2}" font-size="10">{t_max:.0f} s</text>'
        f'<text x="4" y="10" font-size="10">occupancy {100 * o_max:.1f} %</text></svg>'
    )


def _outcome(it: dict) -> str:
    """The item's outcome, with the shelf slot it went on or came from."""
    outcome, slot = it.get("outcome") or "", it.get("shelf_slot")
    if slot is None:
        return outcome
    return f"on shelf slot {slot}" if outcome == "shelved" else f"{outcome} (from shelf slot {slot})"


def _orders_line(orders: list[dict]) -> str:
    """One line per order: its crates and items, its shelf moves."""
    lines = [f"order {o['order']}" + (f" ({html.escape(o['name'])})" if o["known"] else "")
             + f": {o['items_placed']} packed in {o['crates']} crate{'s' * (o['crates'] != 1)}"
             + (f", {o['skipped']} skipped" if o["skipped"] else "")
             + (f", {len(o['short'])} short" if o.get("short") else "")
             + (f", {o['shelf_moves']} shelf moves" if o["shelf_moves"] else "")
             + ("" if o["complete"] else " (open)") for o in orders]
    return "<br>".join(lines)


def _panel(summary: dict) -> str:
    rows = []
    for it in summary["items"]:
        cells = [it.get("step"), it.get("order"), it.get("container"), it.get("name"), it.get("code"), it.get("w_mm"),
                 it.get("h_mm"), it.get("d_mm"), it.get("x_mm"), it.get("y_mm"), it.get("yaw_deg"),
                 it.get("decision_ms"), _outcome(it), it.get("check"), it.get("seen_x_mm"), it.get("seen_y_mm"),
                 it.get("seen_yaw_deg")]
        rows.append("<tr>" + "".join(f"<td>{html.escape('' if c is None else str(c))}</td>" for c in cells) + "</tr>")
    t = summary["timings"]
    warn = "".join(f"<p class='w'>{html.escape(w)}</p>" for w in summary["warnings"])
    head = ["step", "order", "crate", "item", "code", "w mm", "h mm", "d mm", "x mm", "y mm", "yaw °", "plan ms",
            "outcome", "check", "seen x mm", "seen y mm", "seen yaw °"]
    return f"""
<div id="smartpack-review">
<style>
#smartpack-review {{ position: fixed; right: 8px; top: 8px; z-index: 10000; max-height: 60vh; overflow: auto;
  background: rgba(255,255,255,0.94); font: 12px system-ui, sans-serif; padding: 8px 10px; border-radius: 6px;
  box-shadow: 0 1px 6px rgba(0,0,0,0.3); max-width: 42vw; color: #111; }}
#smartpack-review table {{ border-collapse: collapse; }} #smartpack-review td, #smartpack-review th {{
  padding: 1px 5px; border-bottom: 1px solid #ddd; text-align: right; }}
#smartpack-review .w {{ color: #a40; }}
</style>
<details open><summary><b>Smart Pack session {html.escape(summary['session'])}</b></summary>
source {html.escape(str(summary['source']))},
planner {html.escape(str(summary['planner']))}, {summary['events']} events,
{html.escape(session_end_text(summary['ended_cleanly'], summary.get('end_error')))}<br>
measurement median {t['measurement']['median_ms']} ms, decision median {t['decision']['median_ms']} ms,
step median {t['step']['median_ms']} ms
{warn}
{_occupancy_svg(summary['occupancy'])}
{_orders_line(summary.get('orders') or [])}
<table><tr>{''.join(f'<th>{h}</th>' for h in head)}</tr>{''.join(rows)}</table></details>
<script type="application/json" id="smartpack-summary">{html.escape(json.dumps(summary), quote=False)}</script>
</div>"""


def review_html(summary: dict, config: StationConfig, last_container_frame=None) -> str:
    """The review page: viser's embedded player with the session's placements, and the summary panel.

    Args:
        summary: ``smartpack.summary.session_summary`` of the session.
        config: the session's configuration (container size, T_container_camera).
        last_container_frame: the container camera's last recorded ``DepthFrame``, drawn as a
            point cloud once every placement is shown (None: no cloud).
    """
    import viser

    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner with the (throwaway) URL
        server = viser.ViserServer(host="127.0.0.1", port=_free_port(), label="Smart Pack review", verbose=False)
    try:
        scene = server.scene
        scene.set_up_direction("+z")
        H = config.container.inner_size_m[2]
        # The dashboard's view: from in front of the front wall a low item near it was hidden behind it.
        server.initial_camera.position, server.initial_camera.look_at = default_camera_pose(config)
        scene.add_line_segments("/container/outline", container_outline_segments(config), colors=(80, 80, 80),
                                line_width=2.0)
        serializer = server.get_scene_serializer()
        boxes = [(c["container"], b) for c in summary["containers"] for b in c["boxes"]]
        for k, (container, b) in enumerate(boxes):
            color = tuple(int(v) for v in colors_by_height(np.array([b["z_bottom_m"] + b["d_m"]]), 0.0, H)[0])
            scene.add_box(
                f"/container{container}/step{b['step']:03d}", color=color, dimensions=(b["w_m"], b["h_m"], b["d_m"]),
                position=(b["x_m"], b["y_m"], b["z_bottom_m"] + b["d_m"] / 2), wxyz=yaw_quaternion(b["yaw_rad"]),
                opacity=0.85,
            )
            scene.add_label(f"/container{container}/step{b['step']:03d}/label", f"{b['step']}: {b['name']}",
                            position=(0.0, 0.0, b["d_m"] / 2 + 0.01))
            if k + 1 < len(boxes) and boxes[k + 1][0] != container:
                serializer.insert_sleep(STEP_S)
                scene.add_frame(f"/container{container}", visible=False, show_axes=False)
            serializer.insert_sleep(STEP_S)
        if last_container_frame is not None:
            pts, colors = container_cloud(last_container_frame, config, MAX_CLOUD_POINTS)
            scene.add_point_cloud("/cloud", pts, colors, point_size=0.003)
            serializer.insert_sleep(STEP_S)
        page = serializer.as_html()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    end = page.rindex("</body>")
    return page[:end] + _panel(summary) + page[end:]
