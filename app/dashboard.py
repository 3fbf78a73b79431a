"""The live dashboard: a viser server that draws the Station's state and sends operator commands.

It holds no packing logic: buttons call ``Station`` methods on one worker thread (so planning and
capture never block viser's event loop, and commands run in the order they were pressed), and
every new ``StationState`` is drawn for all connected browsers at once.
"""

from __future__ import annotations

import secrets
import sys
import threading
from concurrent.futures import Future, ThreadPoolExecutor

import viser

from app import view
from app.security import AccessPolicy, guarded_viser
from app.view import PROPOSAL_RGB, StationView
from smartpack.session import AWAIT_ITEM, CAMERA_LOST, NO_PLACEMENT, PLANNED, Station, StationState

__all__ = ["Dashboard", "PROPOSAL_RGB", "start_guarded_server"]

LOOPBACK = ("127.0.0.1", "localhost", "::1")
POLL_S = 0.5  # how often to look for an item while waiting for one


def start_guarded_server(host: str, port: int, token: str, allowed_origins: tuple[str, ...]):
    """A viser server behind the access guard (``app.security``); returns (server, policy)."""
    policies: list[AccessPolicy] = []

    def policy_for_port(p: int) -> AccessPolicy:
        policies.append(AccessPolicy.for_server(host, p, allowed_origins, token))
        return policies[-1]

    with guarded_viser(policy_for_port):
        server = viser.ViserServer(host=host, port=port, label="Smart Pack", verbose=False)
    view.configure(server)
    return server


def dashboard_url(port: int, token: str) -> str:
    return f"http://127.0.0.1:{port}/" + (f"?token={token}" if token else "")


class Dashboard:
    """Serve ``station`` on ``host:port`` (see module docstring)."""

    def __init__(self, station: Station, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 allowed_origins: tuple[str, ...] = ()):
        self.station = station
        if host not in LOOPBACK and token is None:
            token = secrets.token_urlsafe(16)  # remote use always needs a token
        self.token = token or ""
        self.server = start_guarded_server(host, port, self.token, allowed_origins)
        self.port = self.server.get_port()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="station")
        self._draw_lock = threading.Lock()
        self._shown: StationState | None = None
        self._stop = threading.Event()
        self.view = StationView(self.server, station.config)
        self._build_controls()
        station.subscribe(self._on_state)
        self._poller = threading.Thread(target=self._poll_loop, daemon=True, name="station-poll")

    @property
    def nodes(self) -> dict:
        return self.view.nodes

    @property
    def url(self) -> str:
        return dashboard_url(self.port, self.token)

    # -- life cycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Start the station (capture, first item) off the event loop, then keep polling."""
        self._run(self.station.start)
        self._poller.start()

    def stop(self) -> None:
        self._stop.set()
        self._executor.shutdown(wait=True, cancel_futures=True)
        self.server.stop()

    def _run(self, command, *args) -> Future:
        """Queue a station command on the worker; errors reach the operator, not a traceback."""

        def job():
            try:
                return command(*args)
            except Exception as exc:  # noqa: BLE001 - the page must stay up; the message says what failed
                self._notify("Station error", f"{type(exc).__name__}: {exc}", "red")
                print(f"smartpack serve: {command.__name__} failed: {exc}", file=sys.stderr)
                return None

        return self._executor.submit(job)

    def _poll_loop(self) -> None:
        while not self._stop.wait(POLL_S):
            shown = self._shown
            if shown is not None and shown.phase == AWAIT_ITEM and self.station.source.name != "sim":
                self._run(self.station.poll).result()

    # -- controls ------------------------------------------------------------------------------
    def _build_controls(self) -> None:
        gui = self.server.gui
        with self.view.controls:
            self.confirm_btn = gui.add_button("Confirm placed", color="green", icon=viser.Icon.CHECK,
                                              hint="The item sits where the magenta box shows")
            self.skip_btn = gui.add_button("Skip item", icon=viser.Icon.PLAYER_SKIP_FORWARD)
            self.new_btn = gui.add_button("New container", icon=viser.Icon.BOX)
            self.undo_btn = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP)
            self.retry_btn = gui.add_button("Retry", icon=viser.Icon.REFRESH, hint="Measure and plan again")
        self.confirm_btn.on_click(lambda _: self._confirm_clicked())
        self.skip_btn.on_click(lambda _: self._run(self.station.skip))
        self.new_btn.on_click(lambda _: self._run(self.station.new_container))
        self.undo_btn.on_click(lambda _: self._run(self.station.undo))
        self.retry_btn.on_click(lambda _: self._run(self.station.retry))

    def _confirm_clicked(self) -> None:
        shown = self._shown
        # Confirm the step this page showed when it was pressed: a second press (or a second
        # browser pressing at the same moment) finds the step already confirmed.
        if shown is not None:
            self._run(self.station.confirm, shown.step)

    def _notify(self, title: str, body: str, color: str) -> None:
        for client in self.server.get_clients().values():
            client.add_notification(title, body, color=color, auto_close_seconds=6.0)

    def _on_state(self, state: StationState) -> None:
        with self._draw_lock:
            previous, self._shown = self._shown, state
            with self.server.atomic():
                self.view.draw(state, previous)
                self.confirm_btn.disabled = state.phase != PLANNED
        fresh_error = previous is None or previous.phase != state.phase or previous.message != state.message
        if fresh_error and state.phase in (NO_PLACEMENT, CAMERA_LOST, AWAIT_ITEM) and state.message:
            if state.phase != AWAIT_ITEM or (state.measurement is not None and state.measurement.code != 0):
                title = {NO_PLACEMENT: "No feasible placement", CAMERA_LOST: "Camera lost"}.get(
                    state.phase, "No measurement")
                self._notify(title, state.message, "red")
