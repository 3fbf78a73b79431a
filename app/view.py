"""Drawing a ``StationState`` in a viser server: the 3D scene and the information panels.

Shared by the live dashboard (``app.dashboard``) and the review of recorded sessions
(``app.review``); neither the view nor its callers hold packing logic.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
import viser

from app import scene
from smartpack.domain import Item
from smartpack.journal.fold import MISPLACED
from smartpack.session import AWAIT_ITEM, CAMERA_LOST, NO_PLACEMENT, PLANNED, PLAYBACK_ENDED, SHELVE, StationState
from smartpack.station import StationConfig

PROPOSAL_RGB = (255, 0, 255)  # magenta: nothing else in the scene has it
PLACED_RGB = (150, 160, 175)
PLACED_EDGE_RGB = (40, 40, 40)
RECT_RGB = (255, 255, 255)
PROPOSAL_NODES = ("proposal", "proposal_edges", "proposal_front", "proposal_label", "proposal_front_label")
CLOUD_PATHS = {"picker": "/picker/cloud", "container": "/container/cloud"}
CLOUD_POINT_M = 0.0045  # clouds are built from frames decimated to scene.CLOUD_WIDTH_PX: points that close the gaps
PHASE_TEXT = {
    AWAIT_ITEM: "waiting for an item",
    PLANNED: "place the item and confirm",
    NO_PLACEMENT: "no feasible placement",
    CAMERA_LOST: "camera lost",
    PLAYBACK_ENDED: "playback ended",
    MISPLACED: "⚠ not placed as proposed",
    SHELVE: "put the item on the shelf and confirm",
}


def order_text(st: StationState) -> str:
    """The Order panel: the order, its crate, what is left of it where known, and every shelf slot."""
    o = st.order
    p = o.progress
    head = f"**Order {o.number}**" + (f" ({p.order})" if o.known and p.order != str(o.number) else "")
    head += f" · crate {st.container - o.first_container + 1} · {p.items_placed} packed"
    if o.known:
        head += f" · {len(p.remaining())} of {len(p.known)} still to come"
        if p.short:
            head += f" · **{len(p.short)} short** (not packed)"
    else:
        head += " · not given: press **Order complete** after its last good"
    if o.closing:
        head += " · **ending**: the shelf is emptied, then the crate closes"
    if not o.slots:
        return head + "\n\nno staging shelf (`[shelf] slots` in station.toml)"
    rows = []
    for k, it in enumerate(p.shelf):
        size = "" if it is None else f"{it.w_m * 1e3:.0f} x {it.h_m * 1e3:.0f} x {it.d_m * 1e3:.0f} mm"
        what = "–" if it is None else f"**{it.name or 'item'}** {size}"
        if k == o.taking:
            what += " · **take it now**"
        elif st.phase == SHELVE and k == o.decision_slot:
            what = "**put the held item here**"
        rows.append(f"| {k + 1} | {what} |")
    return head + "\n\n| slot | on it |\n|---|---|\n" + "\n".join(rows)



def planner_text(planner: str, goods: int | None, live: bool = True, rollouts: int = 1) -> str:
    """The Plan panel's planner line: which planner, and what ``smart`` is configured to know. What each
    decision was told (the order, the assortment or nothing) and its rollouts are said with its plan.

    ``goods``: how many goods the station knows (its source's, else ``planning.goods_m``; in review, the
    session's); 0: none; None: not recorded.
    ``live``: a running station (the line says how to set the assortment), not a review.
    ``rollouts``: ``planning.rollouts``; 0 keeps ``smart`` greedy whatever it was told.
    """
    if planner != "smart":
        return f"planner **{planner}**" if planner else ""
    if goods is None:
        return "planner **smart** (whether it knew the assortment was not recorded)"
    look = (f"looks ahead with {rollouts} rollouts when told what may come" if rollouts
            else "greedy, no lookahead (`planning.rollouts` 0)")
    if goods:
        return f"planner **smart** · assortment of {goods} known good{'s' * (goods != 1)} · {look}"
    text = f"planner **smart** · no assortment known · {look}"
    if live:
        text += " (`smartpack assortment ITEMS.csv --config station.toml --write` sets one; then restart)"
    return text


def observed_footprint(st: StationState) -> scene.Footprint | None:
    """The footprint the placement check saw, while a misplaced item waits (None: none to show)."""
    obs, p = st.observed, st.placement
    if obs is None or not obs.found or p is None:
        return None
    return scene.Footprint(obs.x_m, obs.y_m, p.w_m, p.h_m, obs.yaw_rad, obs.top_m)


def observed_text(st: StationState) -> str:
    """The Plan panel's lines on a misplaced item: what the check saw, beside the proposal above them."""
    obs = st.observed
    if obs is None:
        return ""
    if not obs.found:
        return "\n\n**⚠ not found in the container**: put it in as the magenta box shows, then Re-check"
    return (f"\n\n**⚠ seen** at x {obs.x_m * 1e3:.0f} mm · y {obs.y_m * 1e3:.0f} mm · yaw "
            f"{round(math.degrees(obs.yaw_rad)) + 0}° (yellow): {obs.offset_m * 1e3:.0f} mm and "  # + 0: no "-0"
            f"{abs(math.degrees(obs.yaw_error_rad)):.0f}° from the proposal")


def configure(server: viser.ViserServer) -> None:
    # No share button: viser's share tunnel would expose the station beyond this network.
    server.gui.configure_theme(control_width="large", dark_mode=False, brand_color=(40, 110, 190),
                               show_share_button=False)


class StationView:
    """The scene nodes and panels for one station configuration; ``draw`` updates them."""

    def __init__(self, server: viser.ViserServer, config: StationConfig, planner: str = ""):
        """``planner``: the Plan panel's planner line (``planner_text``)."""
        self.server, self.config = server, config
        self.nodes: dict[str, object] = {}
        self._heightmap = self._placement = self._observed = None  # what the height-map image shows
        self._shelf: dict[str, scene.ShelfNode] = {}  # the shelf's nodes as drawn (``_draw_shelf``)
        gui = server.gui
        self.status_md = gui.add_markdown("**Step 0** · starting…", order=0)
        self.controls = gui.add_folder("Operator", order=1)  # callers fill it
        # The top view first, right under the buttons: the clearest picture of where the item goes,
        # above the fold at 1280 x 800.
        with gui.add_folder("Plan", order=2):
            self.hm_img = gui.add_image(np.zeros((200, 300, 3), np.uint8), label="height map (top view)")
            self.plan_md = gui.add_markdown("–")
            self.planner_md = gui.add_markdown(planner or "–")
        with gui.add_folder("Order and shelf", order=2.5):
            self.order_md = gui.add_markdown("–")
        with gui.add_folder("Measurement", order=3):
            self.measure_md = gui.add_markdown("–")
            self.picker_img = gui.add_image(np.zeros((270, 480, 3), np.uint8), label="picker camera (depth band)")
        with gui.add_folder("History", order=4):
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
        gui.add_markdown("[Operator help](/static/help.html)", order=10)
        self._draw_static()

    def _set_initial_camera(self) -> None:
        """New clients start here, and "Reset view" returns here (``scene.default_camera_pose``)."""
        position, look_at = scene.default_camera_pose(self.config)
        camera = self.server.initial_camera
        camera.position, camera.look_at, camera.up = position, look_at, (0.0, 0.0, 1.0)

    def _draw_static(self) -> None:
        s, cfg = self.server.scene, self.config
        s.set_up_direction("+z")
        self._set_initial_camera()
        s.add_grid("/ground", width=3.0, height=2.0, position=(0.6, 0.2, -0.001), cell_size=0.1)
        self.nodes["outline"] = s.add_line_segments(
            "/container/outline", scene.container_outline_segments(cfg), (40, 40, 40), thickness=0.004
        )
        cc = cfg.container_camera
        T, K = cc.T, cc.intrinsics
        s.add_camera_frustum(
            "/container_camera", 2 * math.atan(K.height / 2 / K.fy), K.width / K.height, scale=0.06,
            wxyz=viser.transforms.SO3.from_matrix(T[:3, :3]).wxyz, position=T[:3, 3], color=(60, 60, 60),
            thickness=0.003,
        )
        Tp, Kp = scene.T_world_picker(cfg), cfg.picker_camera.intrinsics
        s.add_camera_frustum(
            "/picker_camera", 2 * math.atan(Kp.height / 2 / Kp.fy), Kp.width / Kp.height, scale=0.06,
            position=Tp[:3, 3], color=(60, 60, 60), thickness=0.003,
        )
        s.add_label("/picker_camera/label", "picker camera", position=(0, 0.06, 0))
        s.add_label("/container_camera/label", "container camera", position=(0, 0.06, 0))
        # The container frame, where the plan's x and y are measured from: the front-left floor corner.
        s.add_frame("/container/origin", axes_length=0.08, axes_radius=0.004, origin_radius=0.008)
        s.add_label("/container/origin/x", "x", position=(0.1, 0.0, 0.0))
        s.add_label("/container/origin/y", "y", position=(0.0, 0.1, 0.0))
        s.add_label("/container/origin/label", "origin (x 0, y 0)", position=(-0.02, -0.04, 0.0))

    def set_config(self, config: StationConfig) -> None:
        """A new configuration (after calibration): redraw what depends on it."""
        self.config = config
        self._remove("outline")
        self._draw_static()

    def _remove(self, *keys: str) -> None:
        for key in keys:
            node = self.nodes.pop(key, None)
            if node is not None:
                node.remove()

    def draw(self, st: StationState, prev: StationState | None, title: str | None = None) -> None:
        """Update everything that changed from ``prev`` to ``st``."""
        s, cfg = self.server.scene, self.config
        self.status_md.content = title or (
            f"**Step {st.step}** · container {st.container} · occupancy {100 * st.occupancy:.1f}%\n\n"
            f"**{PHASE_TEXT.get(st.phase, st.phase)}** — {st.message}"
        )
        m = st.measurement
        if st.picker_frame is not None and (prev is None or st.picker_frame is not prev.picker_frame):
            pts, rgb = scene.picker_cloud(scene.decimated(st.picker_frame, scene.CLOUD_WIDTH_PX), cfg)
            self.nodes["picker_cloud"] = s.add_point_cloud(CLOUD_PATHS["picker"], pts, rgb, point_size=CLOUD_POINT_M)
            self.picker_img.image = scene.picker_image(st.picker_frame, cfg, m)
        elif st.picker_frame is None and prev is not None and prev.picker_frame is not None:
            # No frame for this step (review of a recording that lacks it): blank, never the last object's view.
            self._remove("picker_cloud")
            self.picker_img.image = np.zeros((200, 300, 3), np.uint8)
        if m and math.isfinite(m.z_bottom_m):
            world = scene.rectangle_corners_camera(m) + scene.T_world_picker(cfg)[:3, 3]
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
            self._remove("rectangle", "rectangle_label")
            self.measure_md.content = f"code {m.code}: {m.reason}" if m is not None else "–"
        if prev is None or st.container_frame is not prev.container_frame:
            if st.container_frame is not None:
                pts, rgb = scene.container_cloud(scene.decimated(st.container_frame, scene.CLOUD_WIDTH_PX), cfg)
                self.nodes["container_cloud"] = s.add_point_cloud(CLOUD_PATHS["container"], pts, rgb,
                                                                     point_size=CLOUD_POINT_M)
            else:  # no frame for this step (review): no cloud of another step's container
                self._remove("container_cloud")
            if st.heightmap is not None:
                v, f, c = scene.heightmap_surface(st.heightmap)
                rgba = np.c_[c, np.full(len(c), 255, np.uint8)]
                self.nodes["heightmap"] = s.add_mesh_trimesh(
                    "/container/heightmap", trimesh.Trimesh(v, f, vertex_colors=rgba, process=False)
                )
        self._heightmap, self._placement = st.heightmap, st.placement
        self._observed = observed_footprint(st)
        self._draw_observed()
        if st.heightmap is not None:
            self.hm_img.image = scene.heightmap_image(st.heightmap, st.placement, observed=self._observed)
        elif prev is not None and prev.heightmap is not None:  # the container camera was lost: its view is stale
            self._remove("heightmap")
            self.hm_img.image = np.zeros((200, 300, 3), np.uint8)
        self._draw_placed(st)
        self._draw_shelf(st)
        p = st.placement
        if p:
            self._draw_proposal(p)
            self.plan_md.content = (
                f"x {p.x_m * 1e3:.0f} mm · y {p.y_m * 1e3:.0f} mm from the origin (front-left corner) · "
                f"yaw {math.degrees(p.yaw_rad):.0f}°\n\n"
                f"h_thres {p.h_thres_m * 1e3:.0f} mm · cost {round(p.cost, 1) + 0.0:.1f} "  # + 0.0: no "-0.0"
                f"· decision {p.decision_s * 1e3:.1f} ms "
                f"({p.planner})\n\noccupancy so far {100 * st.occupancy:.1f}%"
                f"\n\ntold {'nothing' if p.knowledge == 'none' else 'the ' + p.knowledge} · {p.rollouts} rollouts"
            ) + observed_text(st)
        else:
            self._remove(*PROPOSAL_NODES)
            timed = p is not None and p.planner and math.isfinite(p.decision_s)  # the planner ran and found nothing
            self.plan_md.content = "–" if p is None else f"no placement: {p.reason}" + (
                f"\n\ndecision {p.decision_s * 1e3:.1f} ms ({p.planner}) · occupancy {100 * st.occupancy:.1f}%"
                if timed else "")
        if prev is None or st.history != prev.history:
            if st.history:
                steps = np.array([h.step for h in st.history], float)  # as the status line numbers them
                self.plot.data = (steps, np.array([100 * h.occupancy for h in st.history]),
                                  np.array([1e3 * h.decision_s for h in st.history]))
            else:
                self.plot.data = (np.zeros(1), np.zeros(1), np.zeros(1))
        self.order_md.content = order_text(st)

    def _draw_proposal(self, p) -> None:
        """The proposed box: solid magenta (lit by the scene's lights) with black edges, its size on
        a label above it and a thick white bar along its front side (``scene.front_edge``)."""
        s = self.server.scene
        z_mid = p.h_thres_m + p.d_m / 2
        pose = {"wxyz": scene.yaw_quaternion(p.yaw_rad), "position": (p.x_m, p.y_m, z_mid)}
        dims = (p.w_m, p.h_m, p.d_m)
        self.nodes["proposal"] = s.add_box("/container/proposal", PROPOSAL_RGB, dims, opacity=0.8, cast_shadow=False,
                                           **pose)
        edges = scene.box_outline_segments(dims) - np.array(dims) / 2
        self.nodes["proposal_edges"] = s.add_line_segments("/container/proposal_edges", edges, (0, 0, 0),
                                                           thickness=0.004, **pose)
        top = p.h_thres_m + p.d_m + 0.003
        front = np.c_[scene.front_edge(p), np.full(2, top)][None]
        self.nodes["proposal_front"] = s.add_line_segments("/container/proposal_front", front, (255, 255, 255),
                                                           thickness=0.012)
        self.nodes["proposal_label"] = s.add_label(
            "/container/proposal_label", f"{p.w_m * 1e3:.0f} x {p.h_m * 1e3:.0f} x {p.d_m * 1e3:.0f} mm",
            position=(p.x_m, p.y_m, top + 0.03), font_screen_scale=1.3, anchor="bottom-center")
        self.nodes["proposal_front_label"] = s.add_label(
            "/container/proposal_front_label", "front", position=(*front[0].mean(axis=0)[:2], top + 0.01))

    def show_observed(self, footprint) -> None:
        """An observed footprint (``scene.Footprint``, e.g. the placement check's) beside the proposal:
        a yellow outline at its top height in the scene and on the height map; None removes it."""
        self._observed = footprint
        self._draw_observed()
        if self._heightmap is not None:
            self.hm_img.image = scene.heightmap_image(self._heightmap, self._placement, observed=footprint)

    def _draw_observed(self) -> None:
        footprint = self._observed
        if footprint is None:
            self._remove("observed", "observed_label")
            return
        self.nodes["observed"] = self.server.scene.add_line_segments(
            "/container/observed", scene.footprint_segments(footprint), scene.OBSERVED_RGB, thickness=0.008)
        self.nodes["observed_label"] = self.server.scene.add_label(
            "/container/observed_label", "seen here", position=(footprint.x_m, footprint.y_m, footprint.top_m + 0.02))

    def show_planning(self, what: str) -> None:
        """Between a press and the next proposal: say so at once, and take the old proposal away."""
        self.status_md.content = f"{self.status_md.content.split(chr(10))[0]}\n\n**planning…** ({what})"
        self._remove(*PROPOSAL_NODES)
        self.plan_md.content = "**planning…**"

    def stream_cloud(self, camera: str, frame) -> None:
        """The live view: ``camera``'s cloud ("picker" or "container") from ``frame``, updated in place.

        Only the points and colours are sent (viser sends the props that changed), in one message
        batch so a browser never draws new points with old colours."""
        cfg = self.config
        cloud = scene.picker_cloud if camera == "picker" else scene.container_cloud
        pts, rgb = cloud(scene.decimated(frame, scene.CLOUD_WIDTH_PX), cfg, max_points=scene.STREAM_POINTS)
        key = f"{camera}_cloud"
        node = self.nodes.get(key)
        if node is None:
            self.nodes[key] = self.server.scene.add_point_cloud(CLOUD_PATHS[camera], pts, rgb,
                                                                point_size=CLOUD_POINT_M)
            return
        with self.server.atomic():
            node.points, node.colors = pts, rgb

    def _draw_shelf(self, st: StationState) -> None:
        """The staging shelf beside the crate (``scene.shelf_nodes``), its slot named by the instruction
        (shelve the held item, or take) in magenta. A node is sent only when it differs from the one drawn:
        most states change nothing on the shelf."""
        o, m = st.order, st.measurement
        shelving = st.phase == SHELVE and o.decision_slot is not None
        target = o.taking if o.taking is not None else o.decision_slot if shelving else None
        held = Item(m.w_m, m.h_m, m.d_m) if shelving and m else None
        wanted = scene.shelf_nodes(self.config, o.progress.shelf, target, held)
        for name in [n for n in self._shelf if n not in wanted]:
            self._remove(name)
            del self._shelf[name]
        s = self.server.scene
        for name, node in wanted.items():
            if self._shelf.get(name) == node:
                continue
            if node.kind == "slot":
                self.nodes[name] = s.add_line_segments(name, scene.shelf_slot_segments(node.size_m), node.rgb,
                                                       thickness=0.006, position=node.position)
            elif node.kind == "label":
                self.nodes[name] = s.add_label(name, node.text, position=node.position)
            else:
                self.nodes[name] = s.add_box(name, node.rgb, node.size_m, opacity=node.opacity, cast_shadow=False,
                                             position=node.position, wxyz=scene.yaw_quaternion(node.yaw_rad))
            self._shelf[name] = node

    def _draw_placed(self, st: StationState) -> None:
        s = self.server.scene
        wanted = {f"/container/placed/{p.step}": p for p in st.placed}
        for name in [n for n in self.nodes if n.startswith("/container/placed/") and n not in wanted]:
            self._remove(name, name.replace("/placed/", "/placed_edges/"))
        for name, p in wanted.items():
            if name not in self.nodes:
                # Grey with dark edges: an item put in, not the crate's wall or floor.
                dims = (p.w_m, p.h_m, p.d_m)
                pose = {"wxyz": scene.yaw_quaternion(p.yaw_rad), "position": (p.x_m, p.y_m, p.z_bottom_m + p.d_m / 2)}
                self.nodes[name] = s.add_box(name, PLACED_RGB, dims, opacity=0.55, **pose)
                edges = name.replace("/placed/", "/placed_edges/")
                self.nodes[edges] = s.add_line_segments(edges, scene.box_outline_segments(dims) - np.array(dims) / 2,
                                                        PLACED_EDGE_RGB, thickness=0.003, **pose)
