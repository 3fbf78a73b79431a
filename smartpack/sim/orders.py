"""Simulated orders: a whole order packed crate after crate, with the staging shelf.

``pack_order`` steps the order's ``OrderProgress`` (``smartpack.orders``) with the shelf's decisions
(``smartpack.planning.shelf``): for each arriving item, place it, shelve it, or close the crate
(the item is then the first of the next crate); after every placement, take the shelf items whose
placement is good; when the order's last item has arrived, empty the shelf, opening crates as
needed. The crate is sensed, and the operator places with his error, exactly as in
``pack_container`` (``sense``, ``operator_put``). No good is lost or packed twice: every item ends
in exactly one crate.

``catalog_orders`` and ``assortment_orders`` draw simulated orders of 1-6 crates' worth of goods.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from smartpack.domain import Item
from smartpack.heightmap import HeightMap
from smartpack.items import catalog_stream, fits_container
from smartpack.orders import Order, OrderProgress, ShelfConfig, lower_bound_crates
from smartpack.planning import get_planner
from smartpack.planning.cost import orientations
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.shelf import ShelfRule, decide_held, decide_take
from smartpack.sim.packing import NOT_PUT_IN, container_camera, operator_put, pack_container, sense
from smartpack.sim.world import PlacedBox, SimulatedOperator, World
from smartpack.station import StationConfig

ORDER_CRATES = (1, 6)  # a simulated order holds 1-6 crates' worth of goods (issue 19)
NOT_PUT_IN_TRIES = 10  # an item the operator failed to put in this often in a row is reported, not retried


@dataclass(frozen=True)
class OrderResult:
    """One packed order."""

    order: str
    items: int
    items_placed: int
    crate_occupancy: tuple[float, ...]
    """Placed volume / crate volume of each crate, in packing order (the last the order's last crate)."""
    crate_items: tuple[int, ...]
    lower_bound_crates: int
    """The order's volume over the crate's, rounded up."""
    shelf_moves: int
    """Items put on the shelf plus items taken from it."""
    decision_s: tuple[float, ...]
    """Planning time for each arriving item: its own decision and the shelf decisions after it (sensing
    and the operator's placing not included)."""
    boxes: tuple[tuple[PlacedBox, ...], ...]
    """Each crate's boxes as they ended up."""
    unstable: int = 0
    """Placed boxes whose centre is not over what they rest on."""
    progress: OrderProgress | None = None
    """The order's final state (closed, its shelf empty)."""
    decision_cpu_s: tuple[float, ...] = ()
    """``decision_s`` as CPU time of the calling thread (unaffected by other processes' load)."""
    moves: tuple[ShelfMove, ...] = ()
    """Every decision other than placing the arriving item, in order: what the shelf did and why crates closed."""

    @property
    def crates(self) -> int:
        return len(self.crate_occupancy)


@dataclass(frozen=True)
class ShelfMove:
    """One of ``pack_order``'s decisions other than placing the arriving item where it was planned."""

    item: int
    """Index (from 0) of the arriving item the decision was made for, or after."""
    name: str
    """The good it concerns: the held item (``shelve``, ``new_crate``), or the shelf item taken (``take``)."""
    action: str
    """``shelve``, ``take`` or ``new_crate`` (``smartpack.planning.shelf.ACTIONS``)."""
    slot: int | None
    """The slot put on or taken from; for a ``new_crate`` the slot of a taken item that closed the crate
    (it came to rest above ``H_max``: it stays on the slot, taken again in the next crate), else None."""
    crate: int
    """The crate (from 0) open when the decision was made."""
    reason: str


def order_volume_m3(items: Sequence[Item]) -> float:
    return sum(it.w_m * it.h_m * it.d_m for it in items)


EMPTY_FRAMES = 3  # rendered frames of the empty crate whose highest reading per cell check_fits_empty_crate uses


def empty_crate_map(config: StationConfig, sensing: str, camera_model=None) -> HeightMap:
    """The empty crate's height map as ``sensing`` builds it: for ``"rendered"`` the highest reading per
    cell of ``EMPTY_FRAMES`` frames of a camera with its own fixed seed (so no run's draws change);
    for ``"ideal"`` the exact map, 0 everywhere."""
    world = World(tuple(config.container.inner_size_m))
    if sensing == "ideal":
        return sense(world, None, config)
    camera = container_camera(config, sensing, np.random.default_rng(0), camera_model)
    maps = [sense(world, camera, config) for _ in range(EMPTY_FRAMES)]
    return dataclasses.replace(maps[0], heights_m=np.max([m.heights_m for m in maps], axis=0))


def check_fits_empty_crate(items: Sequence[Item], config: StationConfig, empty_map: HeightMap | None = None) -> None:
    """ValueError naming the first item that fits no empty crate with the planning margin on every side, or
    (given ``empty_map``, ``empty_crate_map``'s) no window of that map: its footprint with the margin
    needs more cells than the grid has, or its top would pass H_max wherever it rests on the floor as
    the map reads it (a rendered floor reads a few mm high). A frame that reads the floor higher still
    than the frames checked can stop a run at such a good, with the same kind of message."""
    L, W, H = config.container.inner_size_m
    m = config.planning.margin_m
    crate = f"an empty {L * 1e3:g} x {W * 1e3:g} x {H * 1e3:g} mm crate"
    seen: set[tuple[float, float, float]] = set()
    for n, it in enumerate(items):
        what = f"item {n + 1} ({it.name or 'unnamed'}, {it.w_m * 1e3:g} x {it.h_m * 1e3:g} x {it.d_m * 1e3:g} mm)"
        if not fits_container(it.w_m + 2 * m, it.h_m + 2 * m, it.d_m, (L, W, H)):
            raise ValueError(f"{what} does not fit {crate} with a {m * 1e3:g} mm margin on every side")
        if empty_map is None or (it.w_m, it.h_m, it.d_m) in seen:
            continue
        seen.add((it.w_m, it.h_m, it.d_m))
        windows = [o.M for o in orientations(empty_map, it, m, config.planning.yaws) if o.M.size]
        if not windows:
            raise ValueError(f"{what} with its {m * 1e3:g} mm margin needs more cells than the height map's "
                             f"{empty_map.resolution_m * 1e3:g} mm grid of {crate} has")
        lowest = min(float(w.min()) for w in windows)
        if lowest + it.d_m > H + 1e-9:
            raise ValueError(f"{what} fits nowhere in {crate} as its camera sees it: the floor reads at least "
                             f"{lowest * 1e3:.1f} mm under its footprint, so its top would pass H_max")


def check_orders_fit_empty_crate(orders: Sequence[Order], config: StationConfig,
                                 empty_map: HeightMap | None = None) -> None:
    """``check_fits_empty_crate`` for every order, before any is packed; the ValueError names the order."""
    for order in orders:
        try:
            check_fits_empty_crate(order.items, config, empty_map)
        except ValueError as exc:
            raise ValueError(f"order {order.name}: {exc}") from None


def pack_order(
    order: Order,
    config: StationConfig,
    planner: str | None = None,
    *,
    shelf: ShelfConfig | None = None,
    operator: SimulatedOperator | None = None,
    sensing: str = "rendered",
    rng: np.random.Generator | int | None = None,
    knowledge: Knowledge | str = "order",
    rule: ShelfRule | None = None,
    camera_model=None,
    swap: bool = True,
    empty_map: HeightMap | None = None,
) -> OrderResult:
    """Pack every item of ``order`` (module docstring).

    Args:
        order: the goods in arrival order.
        config: the station; ``container.inner_size_m``, ``planning`` and the container camera.
        planner: a name from ``smartpack.planning.PLANNERS``; default ``config.planning.planner``.
        shelf: the staging shelf (default none); 0 slots: an item that fits nowhere opens the next crate.
        operator, sensing, rng, camera_model: as ``pack_container``. ``rng`` seeds one stream per crate,
            each seeding the operator, the camera's noise and the planner of its crate in that order, as
            ``pack_crate_at_a_time`` seeds its ``pack_container`` calls: with 0 slots both make the same draws.
        knowledge: ``"order"``: the planner is told the order's goods not yet arrived (and the shelf's
            items); a ``Knowledge``: that, at every decision (nothing, or an assortment).
        rule: when a placement is poor enough to wait on the shelf (default ``ShelfRule()``).
        swap: when the held item fits nowhere and the shelf is full, a shelf item that fits goes in
            first (``decide_held(swap=True)``); False: the crate closes then.
        empty_map: ``empty_crate_map(config, sensing, camera_model)``, when the caller has it already.

    Raises:
        ValueError: an item fits no empty crate (``check_fits_empty_crate``), or bad arguments.
    """
    told_order = knowledge == "order"
    if not told_order and not isinstance(knowledge, Knowledge):
        raise ValueError(f"knowledge must be a Knowledge or 'order', got {knowledge!r}")
    if empty_map is None:
        empty_map = empty_crate_map(config, sensing, camera_model)
    check_fits_empty_crate(order.items, config, empty_map)
    shelf = shelf or ShelfConfig()
    rule = rule or ShelfRule()
    plan = get_planner(planner or config.planning.planner)
    operator = operator or SimulatedOperator(0.0, 0.0)
    size = tuple(config.container.inner_size_m)
    planning = config.planning
    state = _Packing(OrderProgress.start(order.name, shelf.slots, order.items if told_order else None),
                     World(size), [], 0, np.random.default_rng(rng).spawn(max(len(order.items), 1)),
                     lambda r: container_camera(config, sensing, r, camera_model))
    state.open_crate()
    decisions: list[float] = []
    decisions_cpu: list[float] = []
    moves: list[ShelfMove] = []
    arrived = [0]  # the index of the item arriving now

    def log(action: str, name: str, slot: int | None, reason: str) -> None:
        moves.append(ShelfMove(arrived[0], name, action, slot, len(state.closed), reason))

    sensing_s = [0.0, 0.0]  # wall and CPU time spent sensing during the current item's decisions

    def sensed():
        t, c = time.perf_counter(), time.thread_time()
        hm = sense(state.world, state.camera, config)
        sensing_s[0] += time.perf_counter() - t
        sensing_s[1] += time.thread_time() - c
        return hm

    def told(held: Item | None = None) -> Knowledge:
        if not told_order:
            return knowledge
        rest = Knowledge.order(state.progress.remaining())
        return rest.without([held]) if held is not None else rest

    def put(item: Item, p, slot: int | None = None) -> PlacedBox | None:
        """The box added to the open crate (``item`` taken from ``slot``, if given); None: not put in (retry)
        or above H_max (next crate)."""
        box, why = operator_put(state.world, operator, p, state.op_rng, item.name)
        if box is None and why != NOT_PUT_IN:
            log("new_crate", item.name, slot, f"placed: {why}")
            state.close_crate(f"{item.name or 'item'} {why}")
            return None
        if box is not None:
            state.unstable += not state.world.is_stable(box)
            state.world.add(box)
        return box

    def empty_shelf_moves(ending: bool) -> None:
        tries = 0
        while state.progress.on_shelf():  # an empty shelf needs no frame (and draws no camera noise)
            hm = sensed()
            d = decide_take(hm, state.progress.shelf, plan, planning, told(), ending, state.plan_rng, rule,
                            told_order=told_order, keep=shelf.keep)
            if d is None:
                return
            log(d.action, "" if d.action == "new_crate" else state.progress.shelf[d.slot].name, d.slot, d.reason)
            if d.action == "new_crate":
                state.close_crate(d.reason)
                continue
            item = state.progress.shelf[d.slot]
            if put(item, d.placement, d.slot) is not None:
                state.progress = state.progress.taken(d.slot)
                tries = 0
            elif (tries := tries + 1) >= NOT_PUT_IN_TRIES:
                raise RuntimeError(f"order {order.name!r}: shelf item {item.name!r} not put in {tries} times")

    for n, item in enumerate(order.items):
        arrived[0] = n
        t0, c0 = time.perf_counter(), time.thread_time()
        sensing_s[:] = [0.0, 0.0]
        tries = 0
        placed = False
        while True:
            hm = sensed()
            d = decide_held(hm, item, state.progress.shelf, plan, planning, shelf, told(item), state.plan_rng, rule,
                            told_order=told_order, swap=swap)
            if d.action != "place":
                log(d.action, state.progress.shelf[d.slot].name if d.action == "take" else item.name, d.slot, d.reason)
            if d.action == "shelve":
                state.progress = state.progress.shelved(item, d.slot)
                if shelf.keep:  # a kept shelf item may go in now (the live station asks after every shelve too)
                    empty_shelf_moves(False)
                break
            if d.action == "new_crate":
                state.close_crate(d.reason)
                continue
            if d.action == "take":  # the shelf is full and the held item fits nowhere: a shelf item goes in first
                if put(state.progress.shelf[d.slot], d.placement, d.slot) is not None:
                    state.progress = state.progress.taken(d.slot)
                elif (tries := tries + 1) >= NOT_PUT_IN_TRIES:
                    raise RuntimeError(f"order {order.name!r}: a shelf item not put in {tries} times")
                continue
            if put(item, d.placement) is not None:
                state.progress = state.progress.placed(item)
                placed = True
                break
            if (tries := tries + 1) >= NOT_PUT_IN_TRIES:
                raise RuntimeError(f"order {order.name!r}: item {n + 1} not put in {tries} times")
        ending = n == len(order.items) - 1
        if placed or ending:
            empty_shelf_moves(ending)
        decisions.append(time.perf_counter() - t0 - sensing_s[0])  # planning only, as pack_container's
        decisions_cpu.append(time.thread_time() - c0 - sensing_s[1])
    state.progress = state.progress.closed()
    crates = [*state.closed, state.world] if state.world.boxes or not state.closed else state.closed
    return OrderResult(
        order.name, len(order.items), state.progress.items_placed,
        tuple(w.occupancy() for w in crates), tuple(len(w.boxes) for w in crates),
        lower_bound_crates(order.items, size), state.progress.shelf_moves, tuple(decisions),
        tuple(tuple(w.boxes) for w in crates), state.unstable, state.progress, tuple(decisions_cpu), tuple(moves),
    )


@dataclass
class _Packing:
    """``pack_order``'s mutable state: the order's progress, the open crate, the closed crates."""

    progress: OrderProgress
    world: World
    closed: list[World]
    unstable: int
    streams: list[np.random.Generator]
    """One per crate (the order's items are enough: a crate holds at least one)."""
    make_camera: Callable
    op_rng: np.random.Generator | None = None
    plan_rng: np.random.Generator | None = None
    camera: object = None

    def open_crate(self) -> None:
        """The open crate's operator, camera and planner draws, from its own stream."""
        op, cam, plan = np.random.default_rng(self.streams[len(self.closed)]).spawn(3)
        self.op_rng, self.plan_rng, self.camera = op, plan, self.make_camera(cam)

    def close_crate(self, reason: str) -> None:
        if not self.world.boxes:  # check_fits_empty_crate leaves a frame that reads the floor higher than it did
            raise ValueError(f"order {self.progress.order!r}: an empty crate cannot take the next item ({reason})")
        self.progress = self.progress.crate_closed()
        self.closed.append(self.world)
        self.world = World(self.world.container_size_m)
        self.open_crate()


def pack_crate_at_a_time(
    order: Order, config: StationConfig, planner: str | None = None, *, operator: SimulatedOperator | None = None,
    sensing: str = "rendered", rng: np.random.Generator | int | None = None, knowledge: Knowledge | str = "order",
) -> list:
    """The order packed as before the shelf: ``pack_container`` crate after crate, each crate closed by the
    first item with no feasible placement, which then opens the next. Each crate's ``ContainerResult``.

    A gross error "not put in" loses the item here (as ``pack_container`` does); use no gross errors
    to compare with ``pack_order``.
    """
    check_fits_empty_crate(order.items, config, empty_crate_map(config, sensing))
    streams = np.random.default_rng(rng).spawn(len(order.items))
    out, start = [], 0
    while start < len(order.items):
        r = pack_container(order.items[start:], config, planner, operator=operator, sensing=sensing,
                           rng=streams[len(out)], seq=f"{order.name}/{len(out) + 1}", knowledge=knowledge)
        if not r.items_placed:  # check_fits_empty_crate leaves a frame that reads the floor higher than it did
            raise ValueError(f"order {order.name!r}: an empty crate cannot take item {start + 1} ({r.closed_reason})")
        out.append(r)
        start += r.items_placed
    return out


def _draw_order(name: str, stream, volume_m3: float) -> Order:
    """Items from ``stream`` until their volume reaches ``volume_m3`` (the last one crosses it)."""
    items: list[Item] = []
    total = 0.0
    for it in stream:
        items.append(it)
        total += it.w_m * it.h_m * it.d_m
        if total >= volume_m3:
            break
    return Order(name, tuple(items))


def order_sizes(n: int, rng: np.random.Generator, crates: tuple[int, int] = ORDER_CRATES) -> np.ndarray:
    """``n`` order volumes in crates' worth, uniform in ``crates`` (inclusive ends, continuous)."""
    return rng.uniform(crates[0], crates[1], n)


def catalog_orders(n: int, rng: np.random.Generator | int, container_size_m, crates=ORDER_CRATES,
                   prefix: str = "catalog") -> list[Order]:
    """``n`` orders of catalog goods (each good equally often), each of a volume drawn uniformly
    between ``crates`` crates' worth: the items are drawn until their volume reaches it."""
    rng = np.random.default_rng(rng)
    L, W, H = container_size_m
    sizes = order_sizes(n, rng, crates)
    streams = rng.spawn(n)
    return [_draw_order(f"{prefix}-{k + 1}", catalog_stream(s, container_size_m), v * L * W * H)
            for k, (v, s) in enumerate(zip(sizes, streams))]


def assortment_orders(assortment, n: int, rng: np.random.Generator | int, container_size_m,
                      crates=ORDER_CRATES) -> list[Order]:
    """``n`` orders drawn from an ``Assortment`` (``smartpack.sim.assortments``, goods by frequency), each
    of a volume drawn uniformly between ``crates`` crates' worth."""
    rng = np.random.default_rng(rng)
    L, W, H = container_size_m
    sizes = order_sizes(n, rng, crates)
    streams = rng.spawn(n)
    return [_draw_order(f"{assortment.name}-{k + 1}", assortment.stream(s), v * L * W * H)
            for k, (v, s) in enumerate(zip(sizes, streams))]


def summarise_orders(results: Sequence[OrderResult]) -> dict:
    """The summary keys of ``smartpack simulate --orders --json``."""
    closed = [occ for r in results for occ in r.crate_occupancy[:-1]]
    dec = [d * 1e3 for r in results for d in r.decision_s]

    def mean(values) -> float:
        return float(np.mean(values)) if len(values) else math.nan

    return {
        "orders": len(results),
        "items": sum(r.items for r in results),
        "items_placed": sum(r.items_placed for r in results),
        "crates_mean": mean([r.crates for r in results]),
        "lower_bound_mean": mean([r.lower_bound_crates for r in results]),
        "occupancy_closed_mean": mean(closed),
        "decision_ms_median": float(np.median(dec)) if dec else math.nan,
    }
