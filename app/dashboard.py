"""The live dashboard: a viser server that draws the Station's state and sends operator commands.

It holds no packing logic: buttons call ``Station`` methods on one worker thread (so planning and
capture never block viser's event loop, and commands run in the order they were pressed), and
every new ``StationState`` is drawn for all connected browsers at once.
"""

from __future__ import annotations

import math
import secrets
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh
import viser

from app import scene
from app.security import AccessPolicy, guarded_viser
from smartpack.session import AWAIT_ITEM, CAMERA_LOST, NO_PLACEMENT, PLANNED, Station, StationState

PROPOSAL_RGB = (255, 0, 255)  # magenta: nothing else in the scene has it
PLACED_RGB = (150, 160, 175)
RECT_RGB = (255, 255, 255)
LOOPBACK = ("127.0.0.1", "localhost", "::1")
POLL_S = 0.5  # how often to look for an item while waiting for one


class Dashboard:
    """Serve ``station`` on ``host:port`` (see module docstring)."""

    def __init__(self, station: Station, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 allowed_origins: tuple[str, ...] = (), verbose: bool = False):
        self.station = station
        self.config = station.config
        if host not in LOOPBACK and token is None:
            token = secrets.token_urlsafe(16)  # remote use always needs a token
        self.token = token or ""
        self.policies: list[AccessPolicy] = []

        def policy_for_port(p: int) -> AccessPolicy:
            policy = AccessPolicy.for_server(host, p, allowed_origins, self.token)
            self.policies.append(policy)
            return policy

        with guarded_viser(policy_for_port):
            self.server = viser.ViserServer(host=host, port=port, label="Smart Pack", verbose=verbose)
        self.port = self.server.get_port()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="station")
        self._draw_lock = threading.Lock()
        self._shown: StationState | None = None
        self._stop = threading.Event()
        self.nodes: dict[str, object] = {}
        self._build_gui()
        self._draw_static()
        station.subscribe(self._on_state)
        self.server.on_client_connect(self._on_connect)
        self._poller = threading.Thread(target=self._poll_loop, daemon=True, name="station-poll")

    @property
    def url(self) -> str:
        host = "127.0.0.1"
        suffix = f"/?token={self.token}" if self.token else "/"
        return f"http://{host}:{self.port}{suffix}"

    # -- life cycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Start the station (capture, first item) off the event loop, then keep polling."""
        self._run(self.station.start)
        self._poller.start()

    def stop(self) -> None:
        self._stop.set()
        self._executor.shutdown(wait=True, cancel_futures=True)
        self.server.stop()

    def _run(self, command, *args):
        """Queue a station command on the worker; errors reach the operator, not a traceback."""

        def job():
            try:
                return command(*args)
            except Exception as exc:  # noqa: BLE001 - the page must stay up; the message says what failed
                self._notify("Station error", f"{type(exc).__name__}: {exc}", "red")
                print(f"smartpack serve: {command.__name__} failed: {exc}", file=sys.stderr)
                return None

        return self._executor.submit(job)

    def _poll_loop(self) -> None:
        while not self._stop.wait(POLL_S):
            shown = self._shown
            if shown is not None and shown.phase == AWAIT_ITEM and self.station.source.name != "sim":
                self._run(self.station.poll).result()

    # -- GUI ---------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        # No share button: viser's share tunnel would expose the station beyond this network.
        gui.configure_theme(control_width="large", dark_mode=False, brand_color=(40, 110, 190), show_share_button=False)
        self.status_md = gui.add_markdown("**Step 0** · starting…")
        with gui.add_folder("Operator"):
            self.confirm_btn = gui.add_button("Confirm placed", color="green", icon=viser.Icon.CHECK,
                                              hint="The item sits where the magenta box shows")
            self.skip_btn = gui.add_button("Skip item", icon=viser.Icon.PLAYER_SKIP_FORWARD)
            self.new_btn = gui.add_button("New container", icon=viser.Icon.BOX)
            self.undo_btn = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP)
            self.retry_btn = gui.add_button("Retry", icon=viser.Icon.REFRESH, hint="Measure and plan again")
        self.confirm_btn.on_click(lambda event: self._confirm_clicked())
        self.skip_btn.on_click(lambda _: self._run(self.station.skip))
        self.new_btn.on_click(lambda _: self._run(self.station.new_container))
        self.undo_btn.on_click(lambda _: self._run(self.station.undo))
        self.retry_btn.on_click(lambda _: self._run(self.station.retry))
        with gui.add_folder("Measurement"):
            self.measure_md = gui.add_markdown("–")
            self.picker_img = gui.add_image(np.zeros((270, 480, 3), np.uint8), label="picker camera (depth band)")
        with gui.add_folder("Plan"):
            self.plan_md = gui.add_markdown("–")
            self.hm_img = gui.add_image(np.zeros((200, 300, 3), np.uint8), label="height map (top view)")
        with gui.add_folder("History"):
            self.plot = gui.add_uplot(
                data=(np.zeros(1), np.zeros(1), np.zeros(1)),
                series=(
                    {"label": "step"},
                    {"label": "occupancy %", "stroke": "#2a6fbe", "scale": "pct"},
                    {"label": "decision ms", "stroke": "#d0309a", "scale": "ms"},
                ),
                scales={"x": {"time": False}, "pct": {"auto": True}, "ms": {"auto": True}},
                axes=({}, {"scale": "pct", "label": "occupancy %"}, {"scale": "ms", "side": 1, "label": "ms"}),
                aspect=1.6,
            )
        gui.add_markdown("[Operator help](/static/help.html) · session recorded under `recordings/`")

    def _confirm_clicked(self) -> None:
        shown = self._shown
        # Confirm the step this page showed when it was pressed: a second press (or a second
        # browser pressing at the same moment) finds the step already confirmed.
        if shown is not None:
            self._run(self.station.confirm, shown.step)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        L, W, H = self.config.container.inner_size_m
        # From the operator's side, high enough to see into the crate and the held item beside it.
        client.camera.position = (L / 2 + 0.25, -0.75, 1.75)
        client.camera.look_at = (L / 2 + 0.25, W / 2, 0.25)
        client.camera.up_direction = (0.0, 0.0, 1.0)

    def _notify(self, title: str, body: str, color: str) -> None:
        for client in self.server.get_clients().values():
            client.add_notification(title, body, color=color, auto_close_seconds=6.0)

    # -- scene ------------------------------------------------------------------------------
    def _draw_static(self) -> None:
        s = self.server.scene
        s.set_up_direction("+z")
        s.add_grid("/ground", width=3.0, height=2.0, position=(0.6, 0.2, -0.001), cell_size=0.1)
        self.nodes["outline"] = s.add_line_segments(
            "/container/outline", scene.container_outline_segments(self.config), (40, 40, 40), thickness=0.004
        )
        cc = self.config.container_camera
        K = cc.intrinsics
        T = cc.T
        wxyz = viser.transforms.SO3.from_matrix(T[:3, :3]).wxyz
        fov = 2 * math.atan(K.height / 2 / K.fy)
        s.add_camera_frustum("/container_camera", fov, K.width / K.height, scale=0.06, wxyz=wxyz,
                             position=T[:3, 3], color=(60, 60, 60), thickness=0.003)
        Tp = scene.T_world_picker(self.config)
        Kp = self.config.picker_camera.intrinsics
        s.add_camera_frustum("/picker_camera", 2 * math.atan(Kp.height / 2 / Kp.fy), Kp.width / Kp.height,
                             scale=0.06, position=Tp[:3, 3], color=(60, 60, 60), thickness=0.003)
        s.add_label("/picker_camera/label", "picker camera", position=(0, 0.06, 0))
        s.add_label("/container_camera/label", "container camera", position=(0, 0.06, 0))

    def _on_state(self, state: StationState) -> None:
        with self._draw_lock:
            previous, self._shown = self._shown, state
            with self.server.atomic():
                self._draw(state, previous)
        if state.phase in (NO_PLACEMENT, CAMERA_LOST) or (
            state.phase == AWAIT_ITEM and state.measurement is not None and state.measurement.code != 0
            and (previous is None or previous.phase != AWAIT_ITEM)
        ):
            self._notify({NO_PLACEMENT: "No feasible placement", CAMERA_LOST: "Camera lost"}.get(
                state.phase, "No measurement"), state.message, "red")

    def _draw(self, st: StationState, prev: StationState | None) -> None:
        s, cfg = self.server.scene, self.config
        phase_text = {AWAIT_ITEM: "waiting for an item", PLANNED: "place the item and confirm",
                      NO_PLACEMENT: "no feasible placement", CAMERA_LOST: "camera lost"}.get(st.phase, st.phase)
        self.status_md.content = (
            f"**Step {st.step}** · container {st.container} · occupancy {100 * st.occupancy:.1f}%\n\n"
            f"**{phase_text}** — {st.message}"
        )
        self.confirm_btn.disabled = st.phase != PLANNED
        if prev is None or st.picker_frame is not prev.picker_frame:
            if st.picker_frame is not None:
                pts, rgb = scene.picker_cloud(st.picker_frame, cfg)
                self.nodes["picker_cloud"] = s.add_point_cloud("/picker/cloud", pts, rgb, point_size=0.003)
                self.picker_img.image = scene.picker_image(st.picker_frame, cfg, st.measurement)
        m = st.measurement
        if m:
            corners = scene.rectangle_corners_camera(m)
            world = corners + scene.T_world_picker(cfg)[:3, 3]
            self.nodes["rectangle"] = s.add_line_segments(
                "/picker/rectangle", scene.closed_polyline_segments(world), RECT_RGB, thickness=0.004
            )
            self.nodes["rectangle_label"] = s.add_label(
                "/picker/rectangle/label", f"{m.w_m * 1e3:.0f} x {m.h_m * 1e3:.0f} x {m.d_m * 1e3:.0f} mm",
                position=tuple(world.mean(axis=0) - [0, 0, 0.02]),
            )
            self.measure_md.content = (
                f"**{st.item_name or 'item'}**\n\n"
                f"w {m.w_m * 1e3:.1f} mm · h {m.h_m * 1e3:.1f} mm · d {m.d_m * 1e3:.1f} mm\n\n"
                f"φ {math.degrees(m.phi_rad):.1f}° · px {m.px_m * 1e3:.1f} mm · py {m.py_m * 1e3:.1f} mm"
                + (" · round" if m.round else "")
            )
        else:
            for key in ("rectangle", "rectangle_label"):
                node = self.nodes.pop(key, None)
                if node is not None:
                    node.remove()
            self.measure_md.content = f"code {m.code}: {m.reason}" if m is not None else "–"
        if prev is None or st.container_frame is not prev.container_frame:
            if st.container_frame is not None:
                pts, rgb = scene.container_cloud(st.container_frame, cfg)
                self.nodes["container_cloud"] = s.add_point_cloud("/container/cloud", pts, rgb, point_size=0.003)
            if st.heightmap is not None:
                v, f, c = scene.heightmap_surface(st.heightmap)
                mesh = trimesh.Trimesh(v, f, vertex_colors=np.c_[c, np.full(len(c), 255, np.uint8)], process=False)
                self.nodes["heightmap"] = s.add_mesh_trimesh("/container/heightmap", mesh)
        if st.heightmap is not None:
            self.hm_img.image = scene.heightmap_image(st.heightmap, st.placement)
        self._draw_placed(st)
        p = st.placement
        if p:
            dims = (p.w_m, p.h_m, p.d_m)
            self.nodes["proposal"] = s.add_box(
                "/container/proposal", PROPOSAL_RGB, dims, wireframe=True, wxyz=scene.yaw_quaternion(p.yaw_rad),
                position=(p.x_m, p.y_m, p.h_thres_m + p.d_m / 2),
            )
            self.nodes["proposal_fill"] = s.add_box(
                "/container/proposal_fill", PROPOSAL_RGB, dims, opacity=0.25, wxyz=scene.yaw_quaternion(p.yaw_rad),
                position=(p.x_m, p.y_m, p.h_thres_m + p.d_m / 2), cast_shadow=False,
            )
            self.plan_md.content = (
                f"x {p.x_m * 1e3:.0f} mm · y {p.y_m * 1e3:.0f} mm · yaw {math.degrees(p.yaw_rad):.0f}°\n\n"
                f"h_thres {p.h_thres_m * 1e3:.0f} mm · cost {p.cost:.1f} · decision {p.decision_s * 1e3:.1f} ms "
                f"({p.planner})\n\noccupancy so far {100 * st.occupancy:.1f}%"
            )
        else:
            for key in ("proposal", "proposal_fill"):
                node = self.nodes.pop(key, None)
                if node is not None:
                    node.remove()
            self.plan_md.content = f"no placement: {p.reason}" if p is not None else "–"
        if st.history and (prev is None or st.history != prev.history):
            steps = np.array([h.step + 1 for h in st.history], float)
            self.plot.data = (steps, np.array([100 * h.occupancy for h in st.history]),
                              np.array([1e3 * h.decision_s for h in st.history]))

    def _draw_placed(self, st: StationState) -> None:
        s = self.server.scene
        wanted = {f"/container/placed/{p.step}": p for p in st.placed}
        for name in [n for n in self.nodes if n.startswith("/container/placed/") and n not in wanted]:
            self.nodes.pop(name).remove()
        for name, p in wanted.items():
            if name not in self.nodes:
                self.nodes[name] = s.add_box(
                    name, PLACED_RGB, (p.w_m, p.h_m, p.d_m), opacity=0.55, wxyz=scene.yaw_quaternion(p.yaw_rad),
                    position=(p.x_m, p.y_m, p.z_bottom_m + p.d_m / 2),
                )
