"""The simulated station: two simulated D435s, a world of placed items and a simulated operator.

The picker camera renders the item currently held (drawn from the catalog or an items list, at a
random yaw and pick offset, as in the paper's section 5.2); the container camera renders the crate
and what the operator has put in it. The operator places the item's true box at the proposed pose
plus a uniform manipulation error, so real placement errors reach the next decision.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from smartpack.domain import Item, Placement
from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.items import load_catalog
from smartpack.sim.d435 import DepthRenderer, SimulatedD435, apply_d435_artefacts
from smartpack.sim.picker import HeldObject, picker_station_shapes
from smartpack.sim.world import PlacedBox, SimulatedOperator, World, crate_shapes
from smartpack.station import StationConfig

PREVIEW_SCALE = 0.5  # preview frames: half the width and height, a quarter of the pixels to add noise to
PREVIEW_PICKER_RANGE_M = 0.3  # the picker camera's preview sees this far beyond the picker's lowest point
# Catalog kinds that are round: held upright they show a disc to the picker camera.
ROUND_KINDS = ("bottle", "can", "cup", "tub")


@dataclass(frozen=True)
class CatalogItem:
    name: str
    w_m: float
    h_m: float
    d_m: float
    round: bool = False


def catalog_items(config: StationConfig) -> list[CatalogItem]:
    """The simulator's catalog (smartpack/sim/catalog.csv), the goods that fit this container."""
    import csv
    from importlib import resources

    kinds = {
        row["name"]: row["kind"]
        for row in csv.DictReader(resources.files("smartpack.sim").joinpath("catalog.csv").read_text().splitlines())
    }
    return [
        CatalogItem(name, w, h, d, kinds.get(name, "") in ROUND_KINDS and math.isclose(w, h))
        for name, w, h, d in load_catalog(config.container.inner_size_m)
    ]


class SimSource:
    """Frame source of the simulated station (see module docstring)."""

    name = "sim"

    def __init__(
        self,
        config: StationConfig,
        rng: np.random.Generator | int | None = None,
        operator: SimulatedOperator | None = None,
        items: list[CatalogItem] | None = None,
        max_offset_m: float = 0.030,
    ):
        self.config = config
        cam_rng, self._item_rng, self._op_rng = np.random.default_rng(rng).spawn(3)
        pc, cc = config.picker_camera, config.container_camera
        self.picker_camera = SimulatedD435(pc.intrinsics.to_intrinsics(), np.eye(4),
                                           serial=config.camera_serial("picker"), rng=cam_rng)
        self.container_camera = SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T,
                                              serial=config.camera_serial("container"), rng=cam_rng)
        self.operator = operator or SimulatedOperator()
        self.world = World(tuple(config.container.inner_size_m))
        self._catalog = items or catalog_items(config)
        if not self._catalog:
            raise ValueError("simulated station: no catalog item fits the container")
        self.goods = tuple(Item(c.w_m, c.h_m, c.d_m, 0.0, c.name) for c in self._catalog)
        self._max_offset_m = max_offset_m
        self.held: HeldObject | None = None
        self._held_item: CatalogItem | None = None
        self._last_placed: tuple[CatalogItem, PlacedBox | None] | None = None  # for fix_last
        self._put_down = False  # the held item was put in before its Confirm (put_down)
        self._sequence: Iterator[CatalogItem] | None = None
        self._queue: list[CatalogItem] = []  # goods to present before drawing from the catalog (an order's)
        self.shelf: dict[int, CatalogItem] = {}  # the staging shelf: slot (from 0) -> the item on it
        self._placed: list[CatalogItem] = []  # the open crate's items, as the operator put them in
        self._removed: CatalogItem | None = None  # the item the last Undo took out, until ``unplace``
        self._preview: dict[str, tuple] = {}  # camera -> (renderer, T_world_camera, scene key, ideal depth, hidden)
        self._preview_rng = np.random.default_rng(cam_rng.integers(2**63))  # never the decision frames' noise
        self._preview_lock = threading.Lock()
        self._preview_frames = 0

    # -- the picker -------------------------------------------------------------------------
    def present_item(self) -> str:
        """The picker takes the next item and holds it over the camera; returns its name."""
        rng = self._item_rng
        item = self._queue.pop(0) if self._queue else self._catalog[int(rng.integers(len(self._catalog)))]
        r = self._max_offset_m * math.sqrt(rng.uniform())
        a = rng.uniform(-math.pi, math.pi)
        self._held_item = item
        self.held = HeldObject(
            kind=item.name, shape="cylinder" if item.round else "box", w_m=item.w_m, h_m=item.h_m, d_m=item.d_m,
            yaw_rad=float(rng.uniform(-math.pi / 2, math.pi / 2)),
            center_x_m=r * math.cos(a), center_y_m=r * math.sin(a),
        )
        return item.name

    def picker_frame(self) -> DepthFrame:
        return self.picker_camera.render(picker_station_shapes(self.held, self.config.picker.z_picker_m))

    # -- the container ----------------------------------------------------------------------
    def container_frame(self) -> DepthFrame:
        return self.container_camera.render(self.world.shapes())

    def place(self, placement: Placement) -> PlacedBox | None:
        """The operator puts the held item's true box where ``placement`` says (with error); None when
        they did not put it in (a gross error on request: ``SimulatedOperator.gross_error_share``).
        After ``put_down`` (the item is in already): the box put down."""
        if self._held_item is None and self._put_down:
            self._put_down = False
            return self._last_placed[1]
        if self._held_item is None:
            raise ValueError("simulated operator: no item is held")
        it = self._held_item
        # The plan's w side is the measured longer side; the true box's longer side goes there.
        box = self.operator.place(
            self.world, max(it.w_m, it.h_m), min(it.w_m, it.h_m), it.d_m, placement.x_m, placement.y_m,
            placement.yaw_rad, self._op_rng, it.name,
        )
        if box is not None:
            self.world.add(box)
        self._placed.append(it)
        self.held, self._held_item = None, None
        self._last_placed = (it, box)
        return box

    def put_down(self, placement: Placement) -> PlacedBox | None:
        """The operator puts the held item in without pressing Confirm (an auto-confirming station sees it):
        as ``place``; the Confirm that follows places nothing more."""
        box = self.place(placement)
        self._put_down = True
        return box

    def fix_last(self, placement: Placement) -> PlacedBox:
        """The operator puts the last placed item right (after the placement check saw it elsewhere, or
        not at all): where ``placement`` says, with the small error only, never a gross one."""
        if self._last_placed is None:
            raise ValueError("simulated operator: no item was placed")
        it, box = self._last_placed
        if box is not None and box in self.world.boxes:
            self.world.boxes.remove(box)
        careful = replace(self.operator, gross_error_share=0.0)
        box = careful.place(self.world, max(it.w_m, it.h_m), min(it.w_m, it.h_m), it.d_m, placement.x_m,
                            placement.y_m, placement.yaw_rad, self._op_rng, it.name)
        self.world.add(box)
        self._last_placed = (it, box)
        return box

    def remove_last(self) -> PlacedBox | None:
        """The operator takes the last placed item out again (undo); ``unplace`` says where it goes."""
        self._removed = self._placed.pop() if self._placed else None
        return self.world.boxes.pop() if self.world.boxes else None

    def new_container(self) -> None:
        """A fresh, empty crate."""
        self.world = World(tuple(self.config.container.inner_size_m))
        self._placed = []

    # -- orders and the staging shelf (smartpack.cycle.ShelfHooks) --------------------------------
    @property
    def queued(self) -> tuple[str, ...]:
        """Names of the goods to come before the catalog's (an order's, and goods given back)."""
        return tuple(c.name for c in self._queue)

    def feed(self, goods) -> None:
        """The goods of an order (``Item``s; a catalog name keeps the catalog's shape) come next, in order."""
        by_name = {c.name: c for c in self._catalog}
        for g in goods:
            known = by_name.get(g.name)
            self._queue.append(CatalogItem(g.name or "good", max(g.w_m, g.h_m), min(g.w_m, g.h_m), g.d_m,
                                           known.round if known is not None else False))

    def _let_go(self) -> CatalogItem:
        if self._held_item is None:
            raise ValueError("simulated operator: no item is held")
        item, self.held, self._held_item = self._held_item, None, None
        return item

    def shelve(self, slot: int) -> None:
        if slot in self.shelf:
            raise ValueError(f"simulated operator: shelf slot {slot + 1} is taken")
        self.shelf[slot] = self._let_go()

    def take(self, slot: int) -> None:
        """The operator takes the item of ``slot`` in hand (the picker holds nothing meanwhile)."""
        self.held, self._held_item = None, self.shelf.pop(slot)

    def untake(self, slot: int) -> None:
        self.shelf[slot] = self._let_go()

    def unshelve(self, slot: int) -> None:
        self._queue.insert(0, self.shelf.pop(slot))

    def unplace(self, slot: int | None) -> None:
        item, self._removed = self._removed, None
        if item is None:
            return
        if slot is None:
            self._queue.insert(0, item)
        else:
            self.shelf[slot] = item

    def give_back(self) -> None:
        if self._held_item is not None:
            self._queue.insert(0, self._let_go())

    def drop_rest(self) -> None:
        """The goods to come (a known order's, fed at its start) and the held item are dropped: short."""
        self._queue.clear()
        self.held, self._held_item = None, None

    # -- the live view ----------------------------------------------------------------------
    def preview_frame(self, camera: str) -> DepthFrame | None:
        """A display-only frame of ``camera`` ("picker" or "container") as the scene is now.

        At PREVIEW_SCALE of the camera's resolution, with fresh D435 noise on every call; the ideal
        depth is ray-cast again only when the scene changed (another item held, one placed), so a
        frame costs the noise, not the render (~0.15 s at full size), and the noise is drawn only
        in the window that sees the crate or the item (the picker camera's view ends
        PREVIEW_PICKER_RANGE_M beyond the picker, before the ceiling). Safe to call from a thread
        other than the station's: it reads the world and the held item and draws its own noise,
        so the decision frames stay as seeded.
        """
        if camera == "picker":
            held, sensor = self.held, self.picker_camera
            key, range_m = held, self.config.picker.z_picker_m + PREVIEW_PICKER_RANGE_M

            def shapes_of():
                return picker_station_shapes(held, self.config.picker.z_picker_m)
        elif camera == "container":
            world, sensor = self.world, self.container_camera
            key, range_m = (id(world), tuple(world.boxes)), math.inf  # a snapshot: the station may place one now

            def shapes_of():
                return crate_shapes(world.container_size_m) + [b.to_shape() for b in key[1]]
        else:
            raise ValueError(f"preview_frame: camera must be 'picker' or 'container', got {camera!r}")
        with self._preview_lock:
            renderer, cached_key, window, z, hidden = self._preview.get(camera) or (
                DepthRenderer(scaled_intrinsics(sensor.intrinsics, PREVIEW_SCALE)), None, None, None, None)
            if cached_key != key:
                z, scene = renderer.ideal_depth(shapes_of(), sensor.T_world_camera)
                hidden = renderer.right_imager_hidden(scene, z, sensor.model.baseline_m)
                rows, cols = np.nonzero(z < range_m)
                window = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1)) if len(rows) else None
                self._preview[camera] = (renderer, key, window, z, hidden)
            K = renderer.intrinsics
            raw = np.zeros((K.height, K.width), np.uint16)
            if window is not None:
                z_seen = np.where(z[window] < range_m, z[window], np.inf)
                raw[window] = apply_d435_artefacts(z_seen, hidden[window], K.fx, sensor.model, self._preview_rng)
            self._preview_frames += 1
            return DepthFrame(raw, K, sensor.model.depth_scale_m, time.monotonic(), sensor.serial, self._preview_frames)

    def close(self) -> None:
        pass


def scaled_intrinsics(K: Intrinsics, scale: float) -> Intrinsics:
    """``K`` for the same lens at ``scale`` times the resolution (pixel centres at integers)."""
    return Intrinsics(max(1, round(K.width * scale)), max(1, round(K.height * scale)), K.fx * scale, K.fy * scale,
                      (K.ppx + 0.5) * scale - 0.5, (K.ppy + 0.5) * scale - 0.5)
