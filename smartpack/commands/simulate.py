"""``smartpack simulate``: pack simulated containers with a planner and report occupancy and time."""

from __future__ import annotations

import json
import math
import sys
from itertools import islice

import numpy as np

from smartpack.cli import CliError
from smartpack.items import NUMBER_GROUP, catalog_goods, catalog_stream, fits_container, load_catalog, read_items_csv
from smartpack.orders import MAX_SHELF_SLOTS, read_orders_csv
from smartpack.planning import PLANNERS
from smartpack.planning.knowledge import KNOWLEDGE, Knowledge
from smartpack.sim.orders import check_orders_fit_empty_crate, empty_crate_map, pack_order, summarise_orders
from smartpack.sim.packing import (
    CATALOG_ORDER_ITEMS,
    SENSING,
    TOP_RULES,
    Analysis,
    pack_container,
    station_for,
    summarise,
)
from smartpack.sim.world import SimulatedOperator
from smartpack.station import MAX_ROLLOUTS, load_config


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="pack simulated containers and report occupancy and decision time",
        description=(
            "Pack containers in simulation: each item is planned on the container's height map, put "
            "down by a simulated operator with a uniform placement error, and the container is "
            "re-sensed. A container closes at the first item with no feasible placement."
        ),
    )
    add = p.add_argument
    add("--items", metavar="FILE.csv", help="items CSV (seq,name,w_mm,h_mm,d_mm); default: random catalog items")
    add("--orders", metavar="FILE.csv",
        help="orders CSV (order,name,w_mm,h_mm,d_mm, one row per good in arrival order): pack each order crate "
             "after crate with the staging shelf and report crates per order")
    add("--shelf-slots", metavar="K", default=None,
        help="with --orders: staging shelf slots (default: the config's shelf.slots; 0: an item that does not "
             "fit opens the next crate)")
    add("--shelf-keep", metavar="N", default=None,
        help="with --orders: goods kept on the shelf to choose from, below the slots (default: the config's "
             "shelf.keep; 0: an item waits only when it fits nowhere)")
    add("--containers", metavar="N", default=None, help="containers to pack (default 10; with --items: all)")
    add("--seed", metavar="S", default="0", help="seed of items, placement errors and sensor noise (default 0)")
    add("--planner", metavar="NAME", default=None, help=f"one of {', '.join(PLANNERS)} (default: the config's)")
    add("--container", metavar="LxWxH", default=None, help="inner size in mm (default: the config's, 600x400x300)")
    add("--margin-mm", metavar="M", default=None, help="object boundary margin in mm (default: the config's, 5)")
    add("--error-mm", metavar="E", default="3", help="placement error, uniform in +-E mm (default 3, the paper)")
    add("--error-deg", metavar="A", default="3", help="placement error, uniform in +-A deg (default 3, the paper)")
    add("--gross-error-share", metavar="F", default="0",
        help="share of placements the operator gets badly wrong: 20-80 mm off, turned 90 deg, elsewhere, "
             "not put in (default 0)")
    add("--sensing", metavar="rendered|ideal", default="rendered",
        help="rendered: D435-simulated container frames (default); ideal: the exact height map")
    add("--resolution-mm", metavar="R", default=None, help="height-map cell in mm, 1-5 (default: the config's, 2)")
    add("--knowledge", metavar="order|assortment|none", default=None,
        help="what the planner is told of the goods to come: order (the container's or order's items still to "
             "come, not "
             f"their order; for catalog runs an order of the first {CATALOG_ORDER_ITEMS} items of each container's "
             "stream), assortment (the goods with their counts in --items, or the catalog), none "
             "(default: order with --items, assortment for catalog runs)")
    add("--top-rule", metavar="item|paper", default="item",
        help="item: every item's top stays under H_max (default); paper: the paper's section 5.2 rule, an item "
             "may stick out of the top while it rests below H_max (analysis)")
    add("--rollouts", metavar="N", default=None,
        help="sampled futures per candidate position when smart looks ahead (default: the config's, "
             "planning.rollouts; 0: greedy)")
    p.add_argument("--config", metavar="station.toml", default=None, help="station configuration (default: built-in)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def _number(text: str, flag: str, minimum: float = 0.0, strict: bool = False) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise CliError(f"{flag} expects a number, got {text!r}") from None
    if not math.isfinite(v) or v < minimum or (strict and v <= minimum):
        raise CliError(f"{flag} expects a {'positive' if strict else 'non-negative'} number, got {text!r}")
    return v


def _integer(text: str, flag: str, minimum: int) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise CliError(f"{flag} expects an integer, got {text!r}") from None
    if v < minimum:
        raise CliError(f"{flag} expects an integer >= {minimum}, got {text!r}")
    return v


def parse_container(text: str) -> tuple[float, float, float]:
    """``"600x400x300"`` (mm) -> (0.6, 0.4, 0.3) metres."""
    parts = text.lower().replace("*", "x").split("x")
    if len(parts) != 3:
        raise CliError(f"--container expects LxWxH in mm (e.g. 600x400x300), got {text!r}")
    size = tuple(_number(p, "--container", strict=True) / 1000.0 for p in parts)
    return size  # type: ignore[return-value]


def run(args) -> int:
    config = load_config(args.config)
    planner = config.planning.planner if args.planner is None else args.planner
    if planner not in PLANNERS:
        raise CliError(f"--planner: unknown planner {planner!r} (expected one of: {', '.join(PLANNERS)})")
    if args.sensing not in SENSING:
        raise CliError(f"--sensing expects one of {', '.join(SENSING)}, got {args.sensing!r}")
    size = parse_container(args.container) if args.container else tuple(config.container.inner_size_m)
    margin = None if args.margin_mm is None else _number(args.margin_mm, "--margin-mm") / 1000.0
    error_m = _number(args.error_mm, "--error-mm") / 1000.0
    error_rad = math.radians(_number(args.error_deg, "--error-deg"))
    seed = _integer(args.seed, "--seed", 0)
    knowledge = args.knowledge or ("order" if args.items or args.orders else "assortment")
    if knowledge not in KNOWLEDGE:
        raise CliError(f"--knowledge expects one of {', '.join(KNOWLEDGE)}, got {args.knowledge!r}")
    if args.top_rule not in TOP_RULES:
        raise CliError(f"--top-rule expects one of {', '.join(TOP_RULES)}, got {args.top_rule!r}")
    config = station_for(config, size, margin)
    if args.rollouts is not None:
        import dataclasses

        rollouts = _integer(args.rollouts, "--rollouts", 0)
        if rollouts > MAX_ROLLOUTS:
            raise CliError(f"--rollouts expects at most {MAX_ROLLOUTS}, got {args.rollouts!r}")
        config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, rollouts=rollouts))
    if args.resolution_mm is not None:
        import dataclasses

        res = _number(args.resolution_mm, "--resolution-mm", strict=True) / 1000.0
        if not 0.001 <= res <= 0.005:
            raise CliError(f"--resolution-mm expects 1-5, got {args.resolution_mm!r}")
        config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, resolution_m=res))

    if args.orders:
        return _run_orders(args, config, planner, knowledge, seed, error_m, error_rad)
    for flag, value in (("--shelf-slots", args.shelf_slots), ("--shelf-keep", args.shelf_keep)):
        if value is not None:
            raise CliError(f"{flag} needs --orders")
    root = np.random.SeedSequence(seed)
    if args.items:
        rows = read_items_csv(args.items, size)
        seqs = [int(s) if NUMBER_GROUP.fullmatch(s) else s for s, _ in rows]  # as read_items_csv normalised them
        containers = [items for _, items in rows]
        if args.containers is not None:
            n = _integer(args.containers, "--containers", 1)
            containers, seqs = containers[:n], seqs[:n]
    else:
        n = 10 if args.containers is None else _integer(args.containers, "--containers", 1)
        if not any(fits_container(w, h, d, size) for _, w, h, d in load_catalog()):
            raise CliError("no catalog item fits the container")
        containers, seqs = None, list(range(n))
    if containers is not None:  # the file's goods with their counts
        assortment = Knowledge.assortment([it for items in containers for it in items])
    else:  # catalog_stream draws every catalog good equally often
        assortment = Knowledge.assortment(catalog_goods(size))
    told = {"order": "order", "assortment": assortment, "none": Knowledge()}[knowledge]
    streams = root.spawn(len(seqs))
    share = _number(args.gross_error_share, "--gross-error-share")
    if share > 1:
        raise CliError(f"--gross-error-share expects a share from 0 to 1, got {args.gross_error_share!r}")
    operator = SimulatedOperator(error_m, error_rad, gross_error_share=share)
    results = []
    for c, (seq, ss) in enumerate(zip(seqs, streams)):
        items_ss, run_ss = ss.spawn(2)
        if containers is not None:
            items = containers[c]
        else:
            items = catalog_stream(np.random.default_rng(items_ss), size)
            if knowledge == "order":  # a finite order, known to the planner
                items = list(islice(items, CATALOG_ORDER_ITEMS))
        r = pack_container(
            items, config, planner, operator=operator, sensing=args.sensing, knowledge=told,
            rng=np.random.default_rng(run_ss), seq=str(seq), analysis=Analysis(top_rule=args.top_rule),
        )
        results.append((seq, r))
        if not args.quiet:
            print(
                f"simulate: container {c + 1}/{len(seqs)} (seq {seq}): {r.items_placed} items, "
                f"occupancy {100 * r.occupancy:.1f}%, closed: {r.closed_reason}",
                file=sys.stderr, flush=True,
            )
    summary = summarise([r for _, r in results])
    out = {
        "planner": planner,
        "containers": [
            {
                "seq": seq,
                "occupancy": r.occupancy,
                "items_placed": r.items_placed,
                "decision_ms": [1e3 * d for d in r.decision_s],
            }
            for seq, r in results
        ],
        "summary": summary,
    }
    if args.json:
        print(json.dumps(out))
    else:
        for seq, r in results:
            print(f"seq {seq}: {r.items_placed} items, occupancy {100 * r.occupancy:.1f}%")
        s = summary
        print(
            f"{planner}: occupancy {100 * s['occupancy_mean']:.1f}% (std {100 * s['occupancy_std']:.1f}, "
            f"min {100 * s['occupancy_min']:.1f}, max {100 * s['occupancy_max']:.1f}); decision "
            f"{s['decision_ms_mean']:.1f} ms mean, {s['decision_ms_median']:.1f} median, "
            f"{s['decision_ms_max']:.1f} max"
        )
    return 0



def _run_orders(args, config, planner: str, knowledge: str, seed: int, error_m: float, error_rad: float) -> int:
    """``simulate --orders``: every order of the file packed crate after crate with the shelf."""
    import dataclasses

    for flag, value in (("--items", args.items), ("--containers", args.containers),
                        ("--top-rule", None if args.top_rule == "item" else args.top_rule)):
        if value is not None:
            raise CliError(f"{flag} does not apply to --orders")
    if knowledge not in ("order", "none"):
        raise CliError(f"--knowledge with --orders expects order or none, got {knowledge!r}")
    slots = config.shelf.slots if args.shelf_slots is None else _integer(args.shelf_slots, "--shelf-slots", 0)
    if slots > MAX_SHELF_SLOTS:
        raise CliError(f"--shelf-slots expects at most {MAX_SHELF_SLOTS}, got {args.shelf_slots!r}")
    keep = config.shelf.keep if args.shelf_keep is None else _integer(args.shelf_keep, "--shelf-keep", 0)
    if slots == 0 and args.shelf_keep is None:
        keep = 0  # --shelf-slots 0: no shelf, whatever the config keeps on one
    if keep and keep >= slots:
        given = "--shelf-keep" if args.shelf_keep is not None else "the config's shelf.keep"
        raise CliError(f"{given} {keep} needs more shelf slots than that (one stays free for the item in the "
                       f"picker), got {slots}")
    shelf = dataclasses.replace(config.shelf, slots=slots, keep=keep)
    size = tuple(config.container.inner_size_m)
    orders = read_orders_csv(args.orders, size)
    empty = empty_crate_map(config, args.sensing)
    try:  # before any packing: a bad file fails at once
        check_orders_fit_empty_crate(orders, config, empty)
    except ValueError as exc:
        raise CliError(f"{args.orders}: {exc}") from None
    share = _number(args.gross_error_share, "--gross-error-share")
    if share > 1:
        raise CliError(f"--gross-error-share expects a share from 0 to 1, got {args.gross_error_share!r}")
    operator = SimulatedOperator(error_m, error_rad, gross_error_share=share)
    told = "order" if knowledge == "order" else Knowledge()
    results = []
    for k, (order, ss) in enumerate(zip(orders, np.random.SeedSequence(seed).spawn(len(orders)))):
        r = pack_order(order, config, planner, shelf=shelf, operator=operator, sensing=args.sensing,
                       rng=np.random.default_rng(ss), knowledge=told, empty_map=empty)
        results.append(r)
        if not args.quiet:
            print(f"simulate: order {k + 1}/{len(orders)} ({order.name}): {r.items_placed}/{r.items} items in "
                  f"{r.crates} crates (lower bound {r.lower_bound_crates}), {r.shelf_moves} shelf moves",
                  file=sys.stderr, flush=True)
    summary = summarise_orders(results)
    out = {
        "planner": planner,
        "shelf_slots": slots,
        "orders": [
            {"order": r.order, "items": r.items, "items_placed": r.items_placed, "crates": r.crates,
             "lower_bound_crates": r.lower_bound_crates, "crate_occupancy": list(r.crate_occupancy)}
            for r in results
        ],
        "summary": {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in summary.items()},
    }  # null, not NaN: no crate closed before the last of its order, so no closed crate to average
    if args.json:
        print(json.dumps(out))
    else:
        for r in results:
            occ = ", ".join(f"{100 * o:.1f}%" for o in r.crate_occupancy)
            print(f"order {r.order}: {r.items_placed}/{r.items} items, {r.crates} crates (lower bound "
                  f"{r.lower_bound_crates}): {occ}")
        s = summary
        closed = ("no crate closed before its order's last" if math.isnan(s["occupancy_closed_mean"])
                  else f"closed crates {100 * s['occupancy_closed_mean']:.1f}% full")
        kept = f" ({keep} kept to choose from)" if keep else ""
        print(f"{planner}, {slots} shelf slots{kept}: {s['crates_mean']:.2f} crates per order (lower bound "
              f"{s['lower_bound_mean']:.2f}), {closed}; decision {s['decision_ms_median']:.1f} ms median per item")
    return 0
