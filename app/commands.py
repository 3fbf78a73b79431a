"""The dashboard's subcommands of ``smartpack``: ``serve`` (live station), ``review`` (recorded
session) and ``export`` (a session's review page, in ``app.export_command``).

They live in ``app/`` because they start viser or render the page; ``smartpack.cli`` finds
``register`` through the ``smartpack.commands`` entry point (pyproject.toml) and imports viser only
when one of them runs.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from app import export_command
from smartpack.sources import SOURCES, open_source_from_args


def port_number(text: str) -> int:
    """argparse type of ``--port``: a TCP port 0-65535 (0: any free port)."""
    try:
        port = int(text)
    except ValueError:
        port = None
    if port is None or not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0-65535, got {text!r}")
    return port


def live_view_rate(text: str) -> float:
    try:
        hz = float(text)
    except ValueError:
        hz = -1.0
    if not 0 <= hz <= 30:
        raise argparse.ArgumentTypeError(f"expected updates a second from 0 to 30 (the D435 rate), got {text!r}")
    return hz


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="start the station dashboard (viser) in the browser")
    p.add_argument("--source", choices=SOURCES, default="sim", help="sim (default), playback or realsense")
    p.add_argument("--config", type=Path, default=None, help="station.toml (default: the built-in station)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1: this PC only)")
    p.add_argument("--port", type=port_number, default=8080, help="TCP port (default 8080; 0: any free port)")
    p.add_argument("--token", default=None, help="access token (generated when --host is not loopback)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL",
                   help="another origin allowed to open the websocket, e.g. https://cell-pc.example:8443")
    p.add_argument("--planner", default=None, help="planner name (default: the configuration's)")
    p.add_argument("--picker-recording", type=Path, help="--source playback: the picker camera's recording")
    p.add_argument("--container-recording", type=Path, help="--source playback: the container camera's recording")
    p.add_argument("--recordings", type=Path, default=Path("recordings"), help="where sessions are recorded")
    p.add_argument("--session", default=None, help="session name (default: the start time)")
    p.add_argument("--seed", type=int, default=None, help="--source sim: seed of the simulated station")
    p.add_argument("--no-record", action="store_true", help="do not record this session")
    p.add_argument("--orders", type=Path, default=None, metavar="FILE.csv",
                   help="the orders to pack, in turn (header order,name,w_mm,h_mm,d_mm; default: planning.order_m; "
                        "after them each order ends with Order complete)")
    p.add_argument("--live-view-hz", type=live_view_rate, default=None, metavar="HZ",
                   help="cloud updates a second while the station waits (default 12; 0: off, for a PC whose "
                        "browser draws in software)")
    p.set_defaults(handler=run_serve)

    r = sub.add_parser("review", help="review a recorded session in the browser (read-only)")
    r.add_argument("session", help="a session name under --recordings, or a session directory")
    r.add_argument("--recordings", type=Path, default=Path("recordings"))
    r.add_argument("--host", default="127.0.0.1")
    r.add_argument("--port", type=port_number, default=8080, help="TCP port (default 8080; 0: any free port)")
    r.add_argument("--token", default=None, help="access token (generated when --host is not loopback)")
    r.add_argument("--allow-origin", action="append", default=[], metavar="URL")
    r.set_defaults(handler=run_review)

    export_command.register(sub)


def _open_recorder(args, config):
    if args.no_record:
        return None
    from smartpack.recording import SessionRecorder

    return SessionRecorder(args.recordings, args.session, config)


def _warn_remote(args) -> None:
    from app.security import is_loopback

    if not is_loopback(args.host):
        print(f"smartpack {args.command}: warning: listening on {args.host}: anyone who can reach this machine "
              "and holds the token can use it", file=sys.stderr)


def _print_other_urls(urls: list[str]) -> None:
    """Bound to every interface, the first URL is the LAN address; the others may suit better."""
    if len(urls) > 1:
        print(f"  also: {', '.join(urls[1:])}", flush=True)


def _wait_for_stop() -> None:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass


def run_review(args: argparse.Namespace) -> int:
    from app.memory import cap_malloc_arenas

    cap_malloc_arenas()  # before the SDK's player threads start: a review left open stays bounded too
    from app.dashboard import check_listen
    from app.review import Review
    from smartpack.review_states import load_session

    session = load_session(args.session, args.recordings)
    check_listen(args.host, args.port)
    for warning in session.warnings:
        print(f"smartpack review: warning: {warning}", file=sys.stderr)
    _warn_remote(args)

    review = Review(session, host=args.host, port=args.port, token=args.token,
                    allowed_origins=tuple(args.allow_origin))
    print(f"Smart Pack review of {session.path} ({len(session.states)} decisions): {review.url}", flush=True)
    _print_other_urls(review.urls)
    try:
        _wait_for_stop()
    finally:
        review.stop()
    return 0


def run_serve(args: argparse.Namespace) -> int:
    from app.memory import cap_malloc_arenas

    cap_malloc_arenas()  # before any thread starts: a shift's resident size stays bounded (app/memory.py)
    from app.dashboard import Dashboard, check_listen
    from smartpack.orders import read_orders_csv
    from smartpack.planning import get_planner
    from smartpack.session import Station
    from smartpack.sim.orders import check_orders_fit_empty_crate, empty_crate_map
    from smartpack.station import load_config

    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    config = load_config(args.config)
    # Bad input fails before the cameras open and the session folder exists ("" is no planner either).
    get_planner(config.planning.planner if args.planner is None else args.planner)
    orders = None if args.orders is None else tuple(read_orders_csv(args.orders, config.container.inner_size_m))
    # A good no empty crate takes would stop its order at its turn. With the margin on every side for any
    # station; on the simulated one then also on its camera's empty floor (real cameras are not open yet).
    try:
        check_orders_fit_empty_crate(orders or (), config)
        if orders and args.source == "sim":
            check_orders_fit_empty_crate(orders, config, empty_crate_map(config, "rendered"))
    except ValueError as exc:
        raise ValueError(f"{args.orders}: {exc}") from None
    check_listen(args.host, args.port)
    _warn_remote(args)
    source = open_source_from_args(args, config)
    recorder = dash = None
    try:
        recorder = _open_recorder(args, config)
        station = Station(config, source, recorder, planner=args.planner, orders=orders)
        dash = Dashboard(station, host=args.host, port=args.port, token=args.token,
                         allowed_origins=tuple(args.allow_origin), config_path=args.config,
                         live_view_hz=args.live_view_hz)  # None: the dashboard's default
        try:
            dash.start()
        except Exception as exc:  # noqa: BLE001 - whatever stopped it, nothing on the page could work
            message = f"the station did not start: {type(exc).__name__}: {exc}"
            print(f"smartpack serve: error: {message}", file=sys.stderr)
            if recorder is not None:  # the session folder says it is a failed start, not a session killed mid-way
                recorder.close(error=message)
            return 1
        configured = str(args.config) if args.config else "built-in configuration, no --config"
        print(f"Smart Pack dashboard ({source.name} station, {configured}): {dash.url}", flush=True)
        _print_other_urls(dash.urls)
        if args.port and dash.port != args.port:  # taken since check_listen: viser moved to the next one
            print(f"smartpack serve: note: port {args.port} was taken, using {dash.port}", file=sys.stderr)
        _wait_for_stop()
    except Exception as exc:  # the dashboard did not come up (the port taken since check_listen)
        if recorder is not None:
            recorder.close(error=exc)
        raise
    finally:
        if dash is not None:
            dash.stop()
        source.close()
        if recorder is not None:
            recorder.close()
    return 0
