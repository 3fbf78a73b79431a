"""``smartpack check-placement AFTER.db3 --before BEFORE.db3 --item WxHxD --planned X,Y,YAW``: did the item
go where it was proposed? The placement check (smartpack/placement_check.py) on two container recordings."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import deque
from pathlib import Path

from smartpack.cli import CliError
from smartpack.domain import Item, Placement
from smartpack.geometry import DepthFrame
from smartpack.heightmap import build_heightmap
from smartpack.placement_check import PlacementObservation, check_placement, imager_positions
from smartpack.replay import recorded_role
from smartpack.sources.playback import read_depth_frames
from smartpack.station import StationConfig, load_config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check-placement", help="compare where an item was placed with its proposal (two container recordings)",
        description="Find the item that appeared between two container-camera recordings and compare its pose "
                    "with the proposal. Exit 0 when the check ran, whatever it found; 2 on bad input.",
    )
    p.add_argument("after", type=Path, metavar="AFTER.db3", help="container camera recording after the placement")
    p.add_argument("--before", type=Path, required=True, metavar="BEFORE.db3",
                   help="container camera recording the plan was made on")
    p.add_argument("--item", required=True, metavar="WxHxD", help="item size in mm as held: W x H footprint, D height")
    p.add_argument("--planned", required=True, metavar="X,Y,YAW",
                   help="proposed footprint centre in mm (container frame) and yaw of the W side in degrees")
    p.add_argument("--before-frame", type=int, default=-1, metavar="K",
                   help="frame of BEFORE.db3 to use, from 0; negative from the end (default -1, the last)")
    p.add_argument("--after-frame", type=int, default=-1, metavar="K", help="frame of AFTER.db3 to use (default -1)")
    p.add_argument("--config", type=Path, default=None, help="station.toml (default: the built-in station)")
    p.add_argument("--json", action="store_true", help="print one JSON object (docs/architecture.md contract)")
    p.set_defaults(handler=run)


def parse_numbers(text: str, flag: str, sep: str, names: tuple[str, ...]) -> tuple[float, ...]:
    """``text`` split at ``sep`` into as many finite numbers as ``names``; CliError saying what was expected."""
    parts = text.lower().replace("*", "x").split(sep) if sep == "x" else text.split(sep)
    expected = sep.join(names)
    if len(parts) != len(names):
        raise CliError(f"{flag} expects {expected}, got {text!r}")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise CliError(f"{flag} expects {expected} as numbers, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise CliError(f"{flag} expects finite numbers, got {text!r}")
    return values


def parse_item(text: str, config: StationConfig) -> Item:
    """``"195x95x63"`` (mm, as held) -> Item in metres, ``w_m`` the side the yaw refers to."""
    w, h, d = parse_numbers(text, "--item", "x", ("W", "H", "D"))
    if min(w, h, d) <= 0:
        raise CliError(f"--item expects positive sizes in mm, got {text!r}")
    L, W, H = (1000.0 * v for v in config.container.inner_size_m)
    if max(w, h) > L or min(w, h) > W or d > H:
        raise CliError(f"--item {text} does not fit the {L:g} x {W:g} x {H:g} mm container")
    return Item(w / 1000.0, h / 1000.0, d / 1000.0)


def parse_planned(text: str, item: Item, config: StationConfig) -> Placement:
    """``"120,80,90"`` (mm, mm, degrees) -> the proposed Placement in metres and radians."""
    x, y, yaw = parse_numbers(text, "--planned", ",", ("X", "Y", "YAW"))
    L, W, _ = (1000.0 * v for v in config.container.inner_size_m)
    if not (0 <= x <= L and 0 <= y <= W):
        raise CliError(f"--planned: the footprint centre ({x:g}, {y:g}) mm is outside the {L:g} x {W:g} mm container")
    return Placement(x / 1000.0, y / 1000.0, math.radians(yaw), w_m=item.w_m, h_m=item.h_m, d_m=item.d_m)


def container_frame(path: Path, index: int, config: StationConfig) -> DepthFrame:
    """Frame ``index`` (negative: from the end) of a container camera's recording."""
    kept: deque[DepthFrame] = deque(maxlen=max(-index, 1))
    count, role, serial = 0, None, ""
    for frame in read_depth_frames(path):  # read to the end: the teardown that never crashed (recordings.md)
        if count == 0:
            role, serial = recorded_role(frame, config), frame.serial
        if role != "picker" and (index < 0 or count == index):
            kept.append(frame)
        count += 1
    if role == "picker":  # its "height map" would be the picker's view of a held object
        raise ValueError(f"{path}: holds the picker camera's frames (serial {serial}); check-placement reads "
                         "the container camera's recordings")
    if count == 0:
        raise ValueError(f"{path}: the recording holds no depth frame")
    if (index >= 0 and index >= count) or (index < 0 and -index > count):
        raise CliError(f"{path}: frame {index} asked for, the recording holds {count} (0 to {count - 1})")
    return kept[0]


def _mm(value_m: float) -> float | None:
    return None if math.isnan(value_m) else round(1000.0 * value_m, 1)


def _deg(value_rad: float) -> float | None:
    return None if math.isnan(value_rad) else round(math.degrees(value_rad), 2)


def observation_json(obs: PlacementObservation) -> dict:
    """The ``--json`` object (docs/architecture.md): millimetres and degrees, null where not found."""
    return {
        "found": obs.found, "ok": obs.ok, "x_mm": _mm(obs.x_m), "y_mm": _mm(obs.y_m), "yaw_deg": _deg(obs.yaw_rad),
        "top_mm": _mm(obs.top_m), "offset_mm": _mm(obs.offset_m), "yaw_error_deg": _deg(obs.yaw_error_rad),
        "reason": obs.reason or None,
    }


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    item = parse_item(args.item, config)
    planned = parse_planned(args.planned, item, config)
    same = args.before.resolve() == args.after.resolve()
    if same and args.before_frame == args.after_frame:
        raise CliError(f"{args.after}: the same frame for before and after (give --before-frame and --after-frame)")
    before = container_frame(args.before, args.before_frame, config)
    after = container_frame(args.after, args.after_frame, config)
    if before.serial != after.serial or before.intrinsics != after.intrinsics:
        raise CliError(f"{args.before} and {args.after}: taken by two cameras (serial {before.serial or '-'}, "
                       f"{after.serial or '-'}); both must be the container camera's")
    cam = config.container_camera
    obs = check_placement(build_heightmap(before, config), build_heightmap(after, config), item, planned,
                          config.placement_check, imager_positions(cam.T, cam.baseline_m))
    if args.json:
        json.dump(observation_json(obs), sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(obs.reason)
    if obs.found:
        print(f"seen: x {1e3 * obs.x_m:.1f} mm, y {1e3 * obs.y_m:.1f} mm, yaw {math.degrees(obs.yaw_rad):.1f} deg, "
              f"top {1e3 * obs.top_m:.1f} mm; proposed: x {1e3 * planned.x_m:.1f} mm, y {1e3 * planned.y_m:.1f} mm, "
              f"yaw {math.degrees(planned.yaw_rad):.1f} deg (offset {1e3 * obs.offset_m:.1f} mm, "
              f"yaw error {math.degrees(obs.yaw_error_rad):.1f} deg)")
    return 0
