"""``smartpack demo``: the simulated picker station measuring a stream of random beverages."""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from smartpack.measure import measure_object
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.picker import BEVERAGES, random_held_object
from smartpack.station import load_config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="measure simulated held objects and print each result")
    p.add_argument("--items", type=int, default=12, help="how many objects to present")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--config", default=None, help="station.toml")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.items < 1:
        raise ValueError(f"--items must be at least 1, got {args.items}")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    config = load_config(args.config)
    rng = np.random.default_rng(args.seed)
    camera = SimulatedD435(config.picker_camera.intrinsics.to_intrinsics(), np.eye(4), rng=rng)
    kinds = list(BEVERAGES)
    columns = "".join(f"{c:>{n}}" for c, n in (("w mm", 8), ("h mm", 8), ("d mm", 8), ("phi deg", 9), ("px mm", 8),
                                                ("py mm", 8)))
    print(f"{'object':<22}{columns}{'ms':>7}  truth w x h x d")
    for _ in range(args.items):
        obj = random_held_object(kinds[rng.integers(len(kinds))], rng)
        frame = camera.render(obj.shapes(config.picker.z_picker_m))
        t0 = time.perf_counter()
        m = measure_object(frame, config)
        dt_ms = (time.perf_counter() - t0) * 1000
        if not m:
            print(f"{obj.kind:<22}  error {m.code}: {m.reason}")
            continue
        t = obj.truth(m.phi_rad)
        print(
            f"{obj.kind:<22}{m.w_m * 1e3:8.1f}{m.h_m * 1e3:8.1f}{m.d_m * 1e3:8.1f}{math.degrees(m.phi_rad):9.1f}"
            f"{m.px_m * 1e3:8.1f}{m.py_m * 1e3:8.1f}{dt_ms:7.1f}  {t['w_m'] * 1e3:.0f} x {t['h_m'] * 1e3:.0f} x "
            f"{t['d_m'] * 1e3:.0f}"
        )
    return 0
