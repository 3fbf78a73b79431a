"""The live dashboard: a viser server that draws the Station's state and sends operator commands.

It holds no packing logic: buttons call ``Station`` methods on one worker thread (so planning and
capture never block viser's event loop, and commands run in the order they were pressed), and
every new ``StationState`` is drawn for all connected browsers at once.
"""

from __future__ import annotations

import asyncio
import errno
import math
import os
import socket
import sys
import threading
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import viser

from app import view
from app.calibration_panel import add_calibration_panel
from app.security import AccessPolicy, MessageGuard, access_token, guarded_viser, url_hosts
from app.view import PROPOSAL_RGB, StationView, planner_text
from smartpack.journal.fold import MISPLACED
from smartpack.session import (
    AWAIT_ITEM,
    CAMERA_LOST,
    NO_PLACEMENT,
    PLANNED,
    PLAYBACK_ENDED,
    SHELVE,
    Station,
    StationState,
)
from smartpack.sources.base import preview_frame
from smartpack.station import write_config

__all__ = ["Dashboard", "PROPOSAL_RGB", "check_listen", "start_guarded_server"]

POLL_S = 0.5  # how often to look for an item while waiting for one
STREAM_HZ = 12.0  # the live view asks each camera for a frame at most this often (the D435s deliver 30)
STREAM_PHASES = (AWAIT_ITEM, PLANNED, NO_PLACEMENT)  # the station waits for the operator: the view streams
AUTO_CONFIRM_PERIOD_S = 0.25  # auto-confirm looks at a streamed container frame at most this often


def check_listen(host: str, port: int) -> int:
    """The port a server can listen on at ``host`` now: ``port``, or for 0 the one the system chose.
    Raises ValueError (one line) when none can.

    viser binds in its own thread and never reports failing: a bad port kills that thread, a host
    it cannot bind (or a taken port) sends it through the next 1000 ports, and ``ViserServer()``
    waits for it forever. So bind first as viser will (asyncio's ``create_server``, which websockets
    calls: the same name resolution, every address of the host, the same socket options).
    """

    async def bind_and_close() -> int:
        server = await asyncio.get_running_loop().create_server(asyncio.Protocol, host, port)
        bound = server.sockets[0].getsockname()[1]
        server.close()
        await server.wait_closed()
        return bound

    try:
        with ThreadPoolExecutor(max_workers=1) as pool:  # a thread of its own: the caller may run an event loop
            return pool.submit(lambda: asyncio.run(bind_and_close())).result()
    except socket.gaierror as exc:
        raise ValueError(f"cannot listen on {host}:{port}: unknown host ({exc.strerror})") from None
    except (OSError, OverflowError) as exc:
        code = getattr(exc, "errno", None)
        reason = {
            errno.EADDRINUSE: "port in use (another dashboard running? --port 0 takes any free port)",
            errno.EADDRNOTAVAIL: "not an address of this machine",
        }.get(code) or (os.strerror(code) if code else str(exc))
        raise ValueError(f"cannot listen on {host}:{port}: {reason}") from None


def start_guarded_server(host: str, port: int, token: str, allowed_origins: tuple[str, ...]):
    """A viser server behind the access guard (``app.security``); ValueError when it cannot listen."""
    # A concrete port for 0: the guard allows the Host header of the port it is given.
    port = check_listen(host, port)
    policies: list[AccessPolicy] = []

    def policy_for_port(p: int) -> AccessPolicy:
        policies.append(AccessPolicy.for_server(host, p, allowed_origins, token))
        return policies[-1]

    messages = MessageGuard()
    with guarded_viser(policy_for_port, messages):
        server = viser.ViserServer(host=host, port=port, label="Smart Pack", verbose=False)
    messages.attach(server.gui)
    view.configure(server)
    return server


def dashboard_urls(host: str, port: int, token: str) -> list[str]:
    """URLs that open the dashboard bound to ``host``, the one to print first (see ``url_hosts``)."""
    return [f"http://{name}:{port}/" + (f"?token={token}" if token else "") for name in url_hosts(host)]


class Dashboard:
    """Serve ``station`` on ``host:port`` (see module docstring)."""

    def __init__(self, station: Station, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 allowed_origins: tuple[str, ...] = (), config_path: Path | None = None,
                 live_view_hz: float | None = None):
        self.station = station
        self.host = host
        self.token = access_token(host, token)
        self.server = start_guarded_server(host, port, self.token, allowed_origins)
        self.port = self.server.get_port()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="station")
        self._draw_lock = threading.Lock()
        self._shown: StationState | None = None
        self._stop = threading.Event()
        planner = planner_text(station.planner_name, len(station.goods), rollouts=station.config.planning.rollouts)
        self.view = StationView(self.server, station.config, planner)
        self._build_controls()
        self.config_path = config_path
        self.last_notice: tuple[str, str, str] | None = None  # (title, body, color) of the last notification
        self.calibration = add_calibration_panel(self.server, station.config, self._capture_container,
                                                 self._apply_config)
        station.subscribe(self._on_state)
        self._poller = threading.Thread(target=self._poll_loop, daemon=True, name="station-poll")
        self._pending = 0  # station commands queued or running: the live view pauses for them
        self._pending_lock = threading.Lock()
        self.stream_updates: dict[str, deque] = {c: deque(maxlen=1000) for c in ("picker", "container")}
        """Per camera, (monotonic time, server seconds) of the latest live-view updates (frame, cloud, send)."""
        self.live_view_hz = STREAM_HZ if live_view_hz is None else live_view_hz
        """The live view's cloud updates a second at most (0: off)."""
        self._streamer = threading.Thread(target=self._stream_loop, daemon=True, name="live-view")
        self._auto_confirm_t = -math.inf

    @property
    def nodes(self) -> dict:
        return self.view.nodes

    @property
    def url(self) -> str:
        """The URL to open the dashboard by (from another PC too when bound to all interfaces)."""
        return self.urls[0]

    @property
    def urls(self) -> list[str]:
        return dashboard_urls(self.host, self.port, self.token)

    # -- life cycle --------------------------------------------------------------------------
    def start(self) -> StationState:
        """Start the station (capture, first item) on the worker, then keep polling.

        Raises what ``Station.start`` raised: a station that cannot start has no state to show or
        act on, so the caller stops rather than serve a page whose every button fails.
        """
        state = self._executor.submit(self.station.start).result()
        self._poller.start()
        if self.live_view_hz > 0:
            self._streamer.start()
        return state

    def stop(self) -> None:
        """Stop polling and serving; the session's recording is closed by the thread that wrote it."""
        self._stop.set()
        if self._streamer.is_alive():
            self._streamer.join(timeout=5.0)
        self._executor.submit(self.station.close)
        self._executor.shutdown(wait=True, cancel_futures=False)
        self.server.stop()

    def _run(self, command, *args) -> Future:
        """Queue a station command on the worker; errors reach the operator, not a traceback."""

        def job():
            try:
                return command(*args)
            except Exception as exc:  # noqa: BLE001 - the page must stay up; the message says what failed
                self._notify("Station error", f"{type(exc).__name__}: {exc}", "red")
                print(f"smartpack serve: {command.__name__} failed: {exc}", file=sys.stderr)
                self._on_state(self.station.state())  # what the failed command left (a frame not recorded)
                return None
            finally:
                with self._pending_lock:
                    self._pending -= 1

        with self._pending_lock:
            self._pending += 1
        return self._executor.submit(job)

    def _poll_loop(self) -> None:
        while not self._stop.wait(POLL_S):
            shown = self._shown
            if shown is not None and shown.phase == AWAIT_ITEM and self.station.source.name != "sim":
                self._run(self.station.poll).result()

    def _press(self, what: str, command, *args) -> Future:
        """An operator's press: "planning…" on every screen at once (the next proposal takes a while
        to reach a software-WebGL page), then the command; a press the station refused (stale, a
        double-click) changes no state, so the state shown is drawn again."""
        with self._draw_lock:
            shown = self._shown
            self.view.show_planning(what)

        def redraw_if_unchanged(_) -> None:
            with self._draw_lock:
                if self._shown is shown and shown is not None:
                    with self.server.atomic():
                        self.view.draw(shown, None)

        future = self._run(command, *args)
        future.add_done_callback(redraw_if_unchanged)
        return future

    def _stream_loop(self) -> None:
        """The live view: while the station waits for the operator, both clouds follow the cameras.

        Frames come from the source's preview path (``preview_frame``), never from the decision
        path; at most ``live_view_hz`` a second per camera, only while a browser is connected, and
        not while a station command is queued or running, so a press gets the CPU at once.
        """
        period_s = 1.0 / self.live_view_hz
        next_s = time.monotonic()
        while not self._stop.wait(max(0.0, next_s - time.monotonic())):
            next_s = max(next_s + period_s, time.monotonic() - period_s)  # no burst after a pause
            shown = self._shown
            if self._pending or shown is None or shown.phase not in STREAM_PHASES or not self.server.get_clients():
                continue
            for camera in ("picker", "container"):
                t0 = time.perf_counter()
                try:
                    frame = preview_frame(self.station.source, camera)
                except Exception as exc:  # noqa: BLE001 - a view that fails must not stop the station
                    print(f"smartpack serve: live view of the {camera} camera: {exc}", file=sys.stderr)
                    frame = None
                if frame is None or self._pending:
                    continue
                with self._draw_lock:
                    self.view.stream_cloud(camera, frame)
                self.stream_updates[camera].append((time.monotonic(), time.perf_counter() - t0))
                if camera == "container":
                    self._auto_confirm(shown, frame)

    def _auto_confirm(self, shown: StationState, frame) -> None:
        """Hand a streamed container frame to the station's auto-confirm (station.toml), on its worker."""
        now = time.monotonic()
        if (not self.station.config.placement_check.auto_confirm or shown.phase != PLANNED or self._pending
                or now - self._auto_confirm_t < AUTO_CONFIRM_PERIOD_S):
            return
        self._auto_confirm_t = now
        self._run(self.station.watch_placement, frame, now)

    # -- controls ------------------------------------------------------------------------------
    def _build_controls(self) -> None:
        gui = self.server.gui
        self.confirm_btn = None
        self._confirm_key: tuple[int, bool] | None = None
        self._actions: list = []
        self._actions_version: int | None = None
        self._order_buttons: list = []
        self._order_key: tuple[int, bool, bool] | None = None
        with self.view.controls:
            self.retry_btn = gui.add_button("Retry", icon=viser.Icon.REFRESH, hint="Measure and plan again", order=5)
        self._check_key: int | None = None
        self._check_buttons: list = []
        self._arm_confirm(0, False)
        self._arm_actions(-1, True)
        self._arm_order(-1, False, True)
        self.retry_btn.on_click(lambda _: self._press("measuring again", self.station.retry))

    def _arm_actions(self, version: int, enabled: bool) -> None:
        """New Skip, New container and Undo buttons for every state, bound to its version (as "Confirm
        placed" is to its step): a double-click, or a second browser pressing at the same moment, acts
        once; the press on the state that is gone is ignored (by viser, or refused by the Station).

        ``enabled``: False once the playback ended (with Retry): each needs a frame the recording lacks; and
        while a misplaced item awaits "Accept as placed" or "Re-check" (the next item waits too)."""
        self.retry_btn.disabled = not enabled
        if self._actions_version == version:
            return
        self._actions_version = version
        for button in self._actions:
            button.remove()
        gui, seen = self.server.gui, None if version < 0 else version
        with self.view.controls:
            self.skip_btn = gui.add_button("Skip item", icon=viser.Icon.PLAYER_SKIP_FORWARD, order=2,
                                           disabled=not enabled)
            self.new_btn = gui.add_button("New container", icon=viser.Icon.BOX, order=3, disabled=not enabled)
            self.undo_btn = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP, order=4, disabled=not enabled)
        self._actions = [self.skip_btn, self.new_btn, self.undo_btn]
        commands = (self.station.skip, self.station.new_container, self.station.undo)
        for button, command, what in zip(self._actions, commands, ("next item", "new container", "taking one out")):
            button.on_click(lambda _, command=command, what=what: self._press(what, command, seen))

    def _arm_order(self, version: int, shelve: bool, enabled: bool) -> None:
        """New "Confirm on shelf" and "Order complete" buttons for every state, bound to its version (as
        Skip is): "Confirm on shelf" only while the station proposes a shelf slot for the held item."""
        if self._order_key == (version, shelve, enabled):
            return
        self._order_key = (version, shelve, enabled)
        for button in self._order_buttons:
            button.remove()
        gui, seen = self.server.gui, None if version < 0 else version
        with self.view.controls:
            self.shelve_btn = gui.add_button("Confirm on shelf", color="green", icon=viser.Icon.CHECK, order=1.5,
                                             disabled=not (shelve and enabled),
                                             visible=self.station.config.shelf.slots > 0,
                                             hint="The held item sits on the shelf slot the instruction names")
            self.order_btn = gui.add_button("Order complete", icon=viser.Icon.CIRCLE_CHECK, order=4.5,
                                            disabled=not enabled,
                                            hint="No more goods of this order: pack the shelf, close the crate")
        self._order_buttons = [self.shelve_btn, self.order_btn]
        self.shelve_btn.on_click(lambda _: self._press("putting it on the shelf", self.station.shelve, seen))
        self.order_btn.on_click(lambda _: self._press("ending the order", self.station.order_complete, seen))

    def _capture_container(self):
        # On the station's worker, so the capture never races the station for the camera.
        return self._executor.submit(self.station.source.container_frame).result()

    def _apply_config(self, config) -> None:
        """The calibration panel's Apply: save station.toml (with a backup), then use it; ValueError (nothing
        changed) when it cannot be saved."""
        if self.config_path is not None:
            try:
                backup = write_config(self.config_path, config)
            except (ValueError, OSError) as exc:  # a recorded session's station.toml, a read-only or full disk
                self._notify("Calibration not applied", f"{exc}", "red")
                raise ValueError(str(exc)) from None  # the panel says so too, and keeps Apply
            self._notify("Calibration applied", f"saved {self.config_path}" + (f" (previous: {backup.name})"
                                                                               if backup else ""), "green")
        else:  # the built-in station: nothing to save to, and a silent loss at the next start
            self._notify("Calibration applied, not saved",
                         "in use until the dashboard stops: it was started without --config, so there is no "
                         "station.toml to save it to (start it with --config station.toml to keep a calibration)",
                         "orange")
        with self._draw_lock:
            self.view.set_config(config)
        self._run(self.station.reconfigure, config)

    def _arm_confirm(self, step: int, enabled: bool) -> None:
        """A new "Confirm placed" button for every step, bound to that step.

        A click carries the step of the button that was pressed, not whatever step the server is on
        when the click arrives: two browsers pressing at the same moment, or one press arriving after
        the step moved on, confirm the step they saw once (the others are refused and journalled).
        """
        if self._confirm_key == (step, enabled):
            return
        self._confirm_key = (step, enabled)
        if self.confirm_btn is not None:
            self.confirm_btn.remove()  # viser ignores clicks that still arrive for a removed button
        with self.view.controls:
            self.confirm_btn = self.server.gui.add_button(
                "Confirm placed", color="green", icon=viser.Icon.CHECK, disabled=not enabled, order=1,
                hint="The item sits where the magenta box shows",
            )
        self.confirm_btn.on_click(lambda _: self._press("capturing the container", self.station.confirm, step))

    def _arm_check(self, step: int | None) -> None:
        """"Accept as placed" and "Re-check" while the item of ``step`` was not seen as proposed (None: no
        such item, no buttons); bound to that step, as "Confirm placed" is."""
        if self._check_key == step:
            return
        self._check_key = step
        for button in self._check_buttons:
            button.remove()
        self._check_buttons = []
        if step is None:
            return
        gui = self.server.gui
        with self.view.controls:
            accept = gui.add_button("Accept as placed", color="orange", icon=viser.Icon.CHECKS, order=0.1,
                                    hint="Leave it where it is: the journal records the pose seen as its placement")
            recheck = gui.add_button("Re-check", color="green", icon=viser.Icon.REFRESH, order=0.2,
                                     hint="I put it where the magenta box shows: capture and check again")
        accept.on_click(lambda _: self._press("accepting as placed", self.station.accept_placement, step))
        recheck.on_click(lambda _: self._press("checking again", self.station.recheck_placement, step))
        self.accept_btn, self.recheck_btn = accept, recheck
        self._check_buttons = [accept, recheck]

    def _notify(self, title: str, body: str, color: str) -> None:
        self.last_notice = (title, body, color)
        for client in self.server.get_clients().values():
            client.add_notification(title, body, color=color, auto_close_seconds=6.0)

    def _on_state(self, state: StationState) -> None:
        with self._draw_lock:
            previous, self._shown = self._shown, state
            with self.server.atomic():
                self.view.draw(state, previous)
                self._arm_confirm(state.step, state.phase == PLANNED)
                self._arm_actions(state.version, state.phase not in (PLAYBACK_ENDED, MISPLACED))
                self._arm_check(state.step if state.phase == MISPLACED else None)
                self._arm_order(state.version, state.phase == SHELVE, state.phase not in (PLAYBACK_ENDED, MISPLACED))
        fresh_error = previous is None or previous.phase != state.phase or previous.message != state.message
        if fresh_error and state.phase == MISPLACED:
            self._notify("Not placed as proposed", state.message, "orange")
        elif fresh_error and state.phase == PLAYBACK_ENDED:
            self._notify("Playback ended", state.message, "blue")  # the end of a recording is no fault
        elif fresh_error and state.phase in (NO_PLACEMENT, CAMERA_LOST, AWAIT_ITEM) and state.message:
            if state.phase != AWAIT_ITEM or (state.measurement is not None and state.measurement.code != 0):
                title = {NO_PLACEMENT: "No feasible placement", CAMERA_LOST: "Camera lost"}.get(
                    state.phase, "No measurement")
                self._notify(title, state.message, "red")
