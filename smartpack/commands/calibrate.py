"""``smartpack calibrate container|picker``: station calibration from a recording or a live D435.

``container RECORDING|--live``: the container camera's pose (T_container_camera) and the container's
inner size from frames of the empty container. ``picker RECORDING|--live --reference WxHxD``:
Z_picker and the edge bias from frames of a reference box held by the picker. ``--write`` updates
``--config`` (the previous file is kept as ``<name>.bak-<UTC time>``); a refused calibration
writes nothing. Exit codes: 0 calibrated, 1 refused (one line on stderr saying why), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from smartpack.calibration import (
    ContainerCalibration,
    PickerCalibration,
    calibrate_container,
    calibrate_picker,
    parse_reference,
)
from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.realsense_sdk import RealSenseUnavailable
from smartpack.station import load_config, write_config

LIVE_WARMUP_FRAMES = 30  # let the D435's auto exposure settle (1 s at 30 fps)
LIVE_TIMEOUT_MS = 5000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="calibrate the container camera's pose or the picker's geometry")
    which = p.add_subparsers(dest="target", required=True, metavar="TARGET")
    for name, help_ in (("container", "T_container_camera and the inner size from the empty container"),
                        ("picker", "Z_picker and the edge bias from a held reference box")):
        q = which.add_parser(name, help=help_)
        src = q.add_mutually_exclusive_group(required=True)
        src.add_argument("recording", nargs="?", type=Path, help="RealSense recording (.db3 or .bag) of that camera")
        src.add_argument("--live", action="store_true", help="capture from the live D435 (pyrealsense2)")
        q.add_argument("--config", type=Path, default=None, help="station.toml to read (default: the built-in station)")
        q.add_argument("--write", action="store_true", help="update --config with the result (keeps a backup)")
        q.add_argument("--json", action="store_true", help="print one JSON object")
        q.add_argument("--frames", type=int, default=10, help="frames to use (default 10; all of a short recording)")
        q.add_argument("--serial", default=None, help="--live: the camera's serial (default: the configured one)")
        if name == "picker":
            q.add_argument("--reference", required=True, metavar="WxHxD",
                           help="the reference box in mm, footprint W x H and height D as held, e.g. 100x100x100")
        q.set_defaults(handler=run)


class Refused(Exception):
    """The capture does not give a calibration: exit 1 with the reason."""


def _frames_from_recording(path: Path, count: int) -> list[DepthFrame]:
    from smartpack.sources.playback import read_depth_frames

    frames = []
    for frame in read_depth_frames(path):
        frames.append(frame)
        if len(frames) >= count:
            break
    if not frames:
        raise ValueError(f"{path}: the recording holds no depth frame")
    return frames


def capture_live(serial: str, count: int) -> list[DepthFrame]:
    """``count`` depth frames (1280x720 z16) from the live D435 ``serial`` (any D435 when empty)."""
    from smartpack.realsense_sdk import rs

    lib = rs()
    devices = lib.context().query_devices()
    serials = [d.get_info(lib.camera_info.serial_number) for d in devices]
    if not serials:
        raise Refused("no RealSense camera connected")
    if serial and serial not in serials:
        raise Refused(f"RealSense camera {serial} is not connected (connected: {', '.join(serials)})")
    pipeline, config = lib.pipeline(), lib.config()
    if serial:
        config.enable_device(serial)
    config.enable_stream(lib.stream.depth, 1280, 720, lib.format.z16, 30)
    try:
        profile = pipeline.start(config)
    except RuntimeError as exc:
        raise Refused(f"cannot start the D435 ({' '.join(str(exc).split())})") from None
    try:
        device = profile.get_device()
        scale = device.first_depth_sensor().get_depth_scale()
        got_serial = device.get_info(lib.camera_info.serial_number)
        i = profile.get_stream(lib.stream.depth).as_video_stream_profile().intrinsics
        intr = Intrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)
        frames = []
        for n in range(LIVE_WARMUP_FRAMES + count):
            fs = pipeline.wait_for_frames(LIVE_TIMEOUT_MS)
            depth = fs.get_depth_frame()
            if n < LIVE_WARMUP_FRAMES or not depth:
                continue
            frames.append(DepthFrame(np.asanyarray(depth.get_data()).copy(), intr, float(scale),
                                     depth.get_timestamp() / 1000.0, got_serial, int(depth.get_frame_number())))
        return frames
    except RuntimeError as exc:
        raise Refused(f"the D435 stopped delivering frames ({' '.join(str(exc).split())})") from None
    finally:
        pipeline.stop()


def _r(value: float, digits: int = 2) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def container_report(cal: ContainerCalibration) -> dict:
    """The JSON object of a container calibration (mm and degrees; T in metres)."""
    ok = bool(cal)
    T = cal.T_container_camera
    return {
        "camera": "container",
        "ok": ok,
        "reason": cal.reason or None,
        "T_container_camera": [[round(float(v), 6) for v in row] for row in T] if np.all(np.isfinite(T)) else None,
        "inner_size_mm": [_r(v * 1000) for v in cal.inner_size_m],
        "residuals": {
            "floor_points": cal.floor_points,
            "floor_rms_mm": _r(cal.floor_rms_m * 1000, 3),
            "sensor_rms_mm": _r(cal.expected_rms_m * 1000, 3),
            "floor_seen_share": _r(cal.floor_seen_share, 3),
            "rim_rms_mm": _r(cal.rim_rms_m * 1000, 3),
            "corner_error_deg": _r(math.degrees(cal.corner_error_rad), 3),
            "walls": [{"side": w.side, "source": w.source, "points": w.points, "rms_mm": _r(w.rms_m * 1000, 3),
                       "lean_deg": _r(math.degrees(w.tilt_rad), 3)} for w in cal.walls],
        },
        "corner": cal.corner_note or None,
    }


def picker_report(cal: PickerCalibration, reference_m) -> dict:
    return {
        "camera": "picker",
        "ok": bool(cal),
        "reason": cal.reason or None,
        "reference_mm": [_r(v * 1000) for v in reference_m],
        "z_picker_mm": _r(cal.z_picker_m * 1000, 3),
        "edge_bias_px": _r(cal.edge_bias_px, 4),
        "edge_bias_mm": _r(cal.edge_bias_m * 1000, 3),
        "residuals": {
            "frames_used": cal.frames_used,
            "frames_total": cal.frames_total,
            "z_picker_std_mm": _r(cal.z_std_m * 1000, 3),
            "edge_bias_std_px": _r(cal.bias_std_px, 4),
            "w_mm": _r(cal.residual_m[0] * 1000, 3),
            "h_mm": _r(cal.residual_m[1] * 1000, 3),
            "d_mm": _r(cal.residual_m[2] * 1000, 3),
        },
    }


def run(args: argparse.Namespace) -> int:
    if args.write and args.config is None:
        raise ValueError("--write needs --config FILE (the station.toml to update)")
    if args.frames < 1:
        raise ValueError(f"--frames: expected a positive count, got {args.frames}")
    config = load_config(args.config)
    try:
        reference = parse_reference(args.reference) if args.target == "picker" else None
    except ValueError as exc:
        raise ValueError(f"--reference: {exc}") from None
    camera = config.container_camera if args.target == "container" else config.picker_camera
    try:
        if args.live:
            frames = capture_live(args.serial if args.serial is not None else camera.serial, args.frames)
        else:
            frames = _frames_from_recording(args.recording, args.frames)
        if args.target == "container":
            cal = calibrate_container(frames, config)
            report = container_report(cal)
        else:
            cal = calibrate_picker(frames, config, reference)
            report = picker_report(cal, reference)
    except RealSenseUnavailable as exc:
        raise ValueError(str(exc)) from None
    except Refused as exc:
        if args.json:
            print(json.dumps({"camera": args.target, "ok": False, "reason": str(exc)}))
        print(f"smartpack calibrate {args.target}: {exc}", file=sys.stderr)
        return 1
    report["config"] = str(args.config) if args.config else None
    report["written"] = None
    report["backup"] = None
    if cal and args.write:
        backup = write_config(args.config, cal.apply(config))
        report["written"] = str(args.config)
        report["backup"] = str(backup) if backup else None
    if args.json:
        print(json.dumps(report))
    else:
        _print_text(report)
    if not cal:
        print(f"smartpack calibrate {args.target}: refused: {cal.reason}", file=sys.stderr)
        return 1
    return 0


def _print_text(report: dict) -> None:
    if report["ok"]:
        if report["camera"] == "container":
            print("T_container_camera (m):")
            for row in report["T_container_camera"]:
                print("  " + " ".join(f"{v:+.6f}" for v in row))
            print("inner size: {} x {} x {} mm".format(*report["inner_size_mm"]))
            print(report["corner"])
        else:
            print(f"Z_picker: {report['z_picker_mm']} mm; edge bias: {report['edge_bias_px']} px "
                  f"({report['edge_bias_mm']} mm per side)")
    res = report["residuals"]
    walls = res.pop("walls", [])
    print("residuals: " + ", ".join(f"{k} {'-' if v is None else v}" for k, v in res.items()))  # None: no frame used
    for w in walls:
        print(f"  wall {w['side']}: {w['source']}, {w['points']} points, rms {w['rms_mm']} mm, "
              f"lean {w['lean_deg']} deg")
    if report["written"]:
        print(f"written to {report['written']}" + (f" (previous file kept as {report['backup']})"
                                                    if report["backup"] else ""))
    elif report["ok"]:
        print("not written (use --config FILE --write to update the station's configuration)")
