"""``smartpack assortment ITEMS.csv``: the station's assortment, for ``planning.goods_m``.

Reads an items CSV (``seq,name,w_mm,h_mm,d_mm``, as ``simulate --items`` does; ``seq`` is not
used), keeps each shape once with its count (its arrival frequency) and prints them as
``station.toml``'s ``planning.goods_m`` (``[w, h, d, count]``, metres).
``--write`` sets them in ``--config`` (the previous file is kept as ``<name>.bak-<UTC time>``).
A good that fits the configured container in no orientation is bad input (exit 2).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import tomli_w

from smartpack.items import read_items_csv
from smartpack.station import load_config, write_config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("assortment", help="set planning.goods_m (the goods smart looks ahead with) from an items CSV")
    p.add_argument("items", type=Path, metavar="ITEMS.csv", help="items CSV: seq,name,w_mm,h_mm,d_mm")
    p.add_argument("--config", type=Path, default=None, help="station.toml to read (default: the built-in station)")
    p.add_argument("--write", action="store_true", help="set planning.goods_m in --config (keeps a backup)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.write and args.config is None:
        raise ValueError("--write needs --config FILE (the station.toml to update)")
    config = load_config(args.config)
    rows = read_items_csv(args.items, config.container.inner_size_m)
    counts: dict[tuple[float, float, float], int] = {}
    for _, items in rows:
        for it in items:  # w_m >= h_m already
            counts[(it.w_m, it.h_m, it.d_m)] = counts.get((it.w_m, it.h_m, it.d_m), 0) + 1
    shapes = tuple((*s, float(n)) for s, n in counts.items())
    config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, goods_m=shapes))
    toml = tomli_w.dumps({"goods_m": [list(s) for s in shapes]})
    print(f"# {len(shapes)} goods from {args.items}\n[planning]\n{toml}", end="")
    if args.write:
        backup = write_config(args.config, config)
        kept = f" (previous file kept as {backup})" if backup else ""
        print(f"written to {args.config}{kept}", file=sys.stderr)
    return 0
