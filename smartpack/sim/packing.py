"""Simulated packing: plan, place with the operator's error, re-sense, until the container closes."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from smartpack.domain import Item, Placement
from smartpack.geometry import make_T
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.planning import get_planner
from smartpack.planning.knowledge import Knowledge
from smartpack.sim.world import PlacedBox, SimulatedOperator, World
from smartpack.station import ContainerCameraConfig, ContainerConfig, StationConfig

if TYPE_CHECKING:  # the simulated camera is imported only for rendered sensing (below)
    from smartpack.sim.d435 import D435Model

SENSING = ("rendered", "ideal")
SET_ASIDE_IN_A_ROW = 10  # Analysis.set_aside: this many items in a row set aside close the container
TOP_RULES = ("item", "paper")  # Analysis.top_rule
FACES = ("held", "any")  # Analysis.faces
NOTHING = Knowledge()  # pack_container(knowledge=...): the planner is told nothing
CATALOG_ORDER_ITEMS = 120  # an order of catalog goods (simulate --knowledge order): about two crates' volume


def on_each_face(item: Item) -> list[Item]:
    """``item`` as held, then resting on each of its other distinct faces (``w_m >= h_m`` kept)."""
    sides = (item.w_m, item.h_m, item.d_m)
    out: list[Item] = []
    for k in (2, 0, 1):  # the held vertical first
        w, h = sorted((sides[j] for j in range(3) if j != k), reverse=True)
        if not any(math.isclose(o.d_m, sides[k]) and math.isclose(o.w_m, w) for o in out):
            out.append(dataclasses.replace(item, w_m=w, h_m=h, d_m=sides[k]))
    return out


@dataclass(frozen=True)
class ContainerResult:
    """One packed container."""

    seq: str
    occupancy: float
    """Placed item volume / (L x W x H_max)."""
    items_placed: int
    decision_s: tuple[float, ...]
    """Planner time of every decision, including the one that closed the container."""
    heightmap_s: tuple[float, ...]
    """Time to build each height map (rendered sensing: from the frame; ideal: exact)."""
    closed_reason: str
    boxes: tuple[PlacedBox, ...]
    unstable: int = 0
    """Placed boxes whose centre is not over what they rest on: in reality they would tip."""
    decision_cpu_s: tuple[float, ...] = ()
    """CPU time of the calling thread for each decision (unaffected by other processes' load)."""
    set_aside: int = 0
    """Items set aside instead of closing the container (only with ``Analysis.set_aside``)."""
    standing_occupancy: float = math.nan
    """Occupancy of the boxes that stand (``World.standing``): without those that would tip and what rests on them."""


def station_for(config: StationConfig, container_size_m=None, margin_m=None) -> StationConfig:
    """``config`` with another container (camera 1.0 m above its floor centre, looking down) or margin."""
    if container_size_m is not None and tuple(container_size_m) != tuple(config.container.inner_size_m):
        L, W, _ = container_size_m
        R = np.diag([1.0, -1.0, -1.0])
        T = make_T(R, np.array([L / 2, W / 2, 1.0]))
        cam = dataclasses.replace(
            config.container_camera, T_container_camera=tuple(tuple(row) for row in T.tolist())
        )
        config = dataclasses.replace(
            config, container=ContainerConfig(tuple(float(v) for v in container_size_m)), container_camera=cam
        )
    if margin_m is not None:
        config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, margin_m=margin_m))
    return config


@dataclass(frozen=True)
class Analysis:
    """Settings of ``pack_container`` for analysis only (``benchmarks/bench_plan.py``), never the station's.

    The defaults are the issue's setting: every item packed as held, its top under H_max, the
    container closed by the first item with no feasible placement.
    """

    set_aside: Callable[[Item], bool] | None = None
    """An item with no feasible placement for which this is true is set aside, not counted, and
    packing goes on (``bench_plan.py --set-aside``)."""
    set_aside_in_a_row: int = SET_ASIDE_IN_A_ROW
    """This many items set aside in a row close the container."""
    top_rule: str = "item"
    """``"item"``: the item's top must stay under H_max. ``"paper"`` (``bench_plan.py --top-rule
    paper``): the paper's section 5.2, "packed until h_thres >= H_max": an item is feasible while it
    rests below H_max, its top may stick out, and occupancy counts its whole volume."""
    faces: str = "held"
    """``"held"``: the item goes down as it was held. ``"any"`` (``bench_plan.py --faces any``): the
    operator may lay it on any face; the planner plans each and the placement with its lowest cost is kept."""
    lays_down: Callable[[Item], bool] | None = None
    """With ``faces="any"``: the items that may rest on any face; the others (a good that must stay this
    side up, ``Assortment.is_upright``) go down as held. None: every item."""

    def __post_init__(self) -> None:
        if self.top_rule not in TOP_RULES:
            raise ValueError(f"top_rule must be one of {', '.join(TOP_RULES)}, got {self.top_rule!r}")
        if self.faces not in FACES:
            raise ValueError(f"faces must be one of {', '.join(FACES)}, got {self.faces!r}")
        if self.faces == "any" and self.top_rule == "paper":  # each face would be planned in a crate of another
            raise ValueError("faces='any' and top_rule='paper' cannot be combined")  # height: costs differ in scale


NOT_PUT_IN = "was not put in"  # operator_put: a gross error on request (SimulatedOperator.gross_error_share)


def container_camera(
    config: StationConfig, sensing: str, rng: np.random.Generator, camera_model: D435Model | None = None
):
    """The simulated container camera for ``sensing="rendered"`` (a ``SimulatedD435``), None for ``"ideal"``."""
    if sensing not in SENSING:
        raise ValueError(f"sensing must be one of {', '.join(SENSING)}, got {sensing!r}")
    if sensing != "rendered":
        return None
    from smartpack.sim.d435 import SimulatedD435

    cc: ContainerCameraConfig = config.container_camera
    return SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, model=camera_model, serial="SIMCONTAINER", rng=rng)


def sense(world: World, camera, config: StationConfig) -> HeightMap:
    """The height map the planner sees: built from the camera's frame, or exact without a camera."""
    if camera is None:
        return world.heightmap(config.planning.resolution_m)
    return build_heightmap(camera.render(world.shapes()), config)


def operator_put(
    world: World, operator: SimulatedOperator, p: Placement, rng: np.random.Generator, name: str = "",
    check_top: bool = True,
) -> tuple[PlacedBox | None, str]:
    """(box, "") where the operator puts the item planned at ``p``, not yet added to ``world``; (None, why)
    when it was not put in (``NOT_PUT_IN``) or (``check_top``) came to rest above H_max."""
    box = operator.place(world, p.w_m, p.h_m, p.d_m, p.x_m, p.y_m, p.yaw_rad, rng, name)
    if box is None:
        return None, NOT_PUT_IN
    H = world.container_size_m[2]
    if check_top and box.z_top_m > H + 1e-6:
        return None, f"came to rest {1e3 * (box.z_top_m - H):.1f} mm above H_max"
    return box, ""


def pack_container(
    items: Iterable[Item],
    config: StationConfig,
    planner: str | Callable[..., Placement] | None = None,
    *,
    operator: SimulatedOperator | None = None,
    sensing: str = "rendered",
    rng: np.random.Generator | int | None = None,
    seq: str = "0",
    knowledge: Knowledge | str = NOTHING,
    max_items: int = 10_000,
    on_heightmap: Callable[[HeightMap, Placement | None], None] | None = None,
    camera_model: D435Model | None = None,
    analysis: Analysis = Analysis(),
) -> ContainerResult:
    """Pack ``items`` in arrival order until one has no feasible placement (no skipping, unless set aside).

    An item whose resting pose would rise above H_max (the operator's error put it on a
    neighbour's edge) also closes the container and is not counted. The simulated world does not
    tip items over; ``ContainerResult.unstable`` counts the placements that would tip.

    Args:
        items: the arrival sequence (an iterable may be longer than what fits).
        config: the station; ``container.inner_size_m``, ``planning`` and the container camera.
        planner: a name from ``smartpack.planning.PLANNERS``, or a planner function (called as they are);
            default ``config.planning.planner``.
        operator: placement error model; default no error.
        sensing: ``"rendered"`` (the D435 simulator renders the container and the planner sees the
            height map built from that frame) or ``"ideal"`` (the exact height map).
        rng: seeds the operator, the camera's noise and the planner (DE, smart's rollouts), in that order.
        knowledge: what the planner is told at every decision: a ``Knowledge`` (the assortment the
            items come from, or nothing), or ``"order"``: ``items`` is a whole order whose goods are
            known but not their arrival order (``smartpack simulate --items``), and the planner is
            told the items still to come.
        camera_model: the rendered camera's artefacts; default ``D435Model()``, a D435's
            (``D435Model().ideal``: visibility only, to tell the artefacts' cost from the view's).
        analysis: settings for analysis only (``Analysis``).
    """
    order_known = knowledge == "order"
    if not order_known and not isinstance(knowledge, Knowledge):
        raise ValueError(f"knowledge must be a Knowledge or 'order', got {knowledge!r}")
    set_aside, top_rule, faces = analysis.set_aside, analysis.top_rule, analysis.faces
    lays_down = analysis.lays_down or (lambda item: True)
    plan = planner if callable(planner) else get_planner(planner or config.planning.planner)
    operator = operator or SimulatedOperator(0.0, 0.0)
    op_rng, cam_rng, plan_rng = np.random.default_rng(rng).spawn(3)
    size = tuple(config.container.inner_size_m)
    H = size[2]
    world = World(size)
    camera = container_camera(config, sensing, cam_rng, camera_model)
    decisions: list[float] = []
    decisions_cpu: list[float] = []
    hm_times: list[float] = []
    reason = "no more items"
    unstable = skipped = in_a_row = 0
    if order_known:
        items = list(items)
    for n, item in enumerate(items):
        if n >= max_items:
            reason = f"stopped after {max_items} items"
            break
        t0 = time.perf_counter()
        hm = sense(world, camera, config)
        t1, c1 = time.perf_counter(), time.thread_time()
        told = Knowledge.order(items[n + 1 :]) if order_known else knowledge
        plan_hm = hm
        if top_rule == "paper":  # the planners test the item's top against H_max: raise it by the item's height
            plan_hm = dataclasses.replace(hm, container_size_m=(size[0], size[1], H + item.d_m))
        plans = [plan(plan_hm, it, config.planning, rng=plan_rng, goods=told)
                 for it in (on_each_face(item) if faces == "any" and lays_down(item) else [item])]
        # The lowest cost of the feasible ones, the held face first on a tie; none: the held face's reason.
        p = min((q for q in plans if q), key=lambda q: q.cost, default=plans[0])
        t2, c2 = time.perf_counter(), time.thread_time()
        hm_times.append(t1 - t0)
        decisions.append(t2 - t1)
        decisions_cpu.append(c2 - c1)
        if on_heightmap is not None:
            on_heightmap(hm, p)
        if not p and set_aside is not None and set_aside(item) and in_a_row + 1 < analysis.set_aside_in_a_row:
            skipped, in_a_row = skipped + 1, in_a_row + 1
            continue
        if not p:
            reason = f"item {n + 1} ({item.name or 'unnamed'}): {p.reason}"
            break
        in_a_row = 0
        box, why = operator_put(world, operator, p, op_rng, item.name, check_top=top_rule == "item")
        if box is None and why == NOT_PUT_IN:  # a gross error on request (SimulatedOperator.gross_error_share)
            continue
        if box is None:
            reason = f"item {n + 1} ({item.name or 'unnamed'}) {why}"
            break
        unstable += not world.is_stable(box)
        world.add(box)
    return ContainerResult(
        seq, world.occupancy(), len(world.boxes), tuple(decisions), tuple(hm_times), reason, tuple(world.boxes),
        unstable, tuple(decisions_cpu), skipped, world.standing().occupancy(),
    )


def summarise(results: list[ContainerResult]) -> dict:
    """The summary keys of ``smartpack simulate --json``."""
    occ = np.array([r.occupancy for r in results], dtype=np.float64)
    dec = np.array([d for r in results for d in r.decision_s], dtype=np.float64) * 1e3

    def stat(f, a: np.ndarray) -> float:
        return float(f(a)) if a.size else math.nan

    return {
        "occupancy_mean": stat(np.mean, occ),
        "occupancy_std": stat(np.std, occ),
        "occupancy_min": stat(np.min, occ),
        "occupancy_max": stat(np.max, occ),
        "decision_ms_mean": stat(np.mean, dec),
        "decision_ms_median": stat(np.median, dec),
        "decision_ms_max": stat(np.max, dec),
    }
