"""``smartpack devices``: the RealSense cameras connected to this machine (or in recordings), by serial."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("devices", help="list connected RealSense cameras (serials for station.toml)")
    p.add_argument("--config", type=Path, default=None, help="station.toml: mark the cameras it names")
    p.add_argument("--recording", type=Path, action="append", default=[], metavar="FILE",
                   help="list the camera recorded in FILE (.db3/.bag) instead; repeatable")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from smartpack.realsense_sdk import rs
    from smartpack.sources.playback import check_recording_file, load_recording
    from smartpack.sources.realsense import list_devices
    from smartpack.station import load_config

    config = load_config(args.config)
    ctx = rs().context()
    handles = []  # a loaded recording stays listed while its handle lives
    for path in args.recording:
        check_recording_file(path)
        handles.append(load_recording(ctx, path))
    devices = list_devices(ctx)
    if args.recording:
        devices = [d for d in devices if d.file]
    if not devices:
        print("smartpack devices: no RealSense camera connected", file=sys.stderr)
        return 1
    roles = {config.picker_camera.serial: "picker", config.container_camera.serial: "container"}
    print(f"{'serial':<16} {'name':<24} {'firmware':<12} {'usb':<5} role       file")
    for d in devices:
        role = roles.get(d.serial, "") if d.serial else ""
        print(f"{d.serial:<16} {d.name:<24} {d.firmware:<12} {d.usb:<5} {role:<10} {d.file}")
    for role, serial in (("picker", config.picker_camera.serial), ("container", config.container_camera.serial)):
        if serial and serial not in {d.serial for d in devices}:
            print(f"smartpack devices: note: the {role} camera {serial} of the configuration is not listed",
                  file=sys.stderr)
    return 0
