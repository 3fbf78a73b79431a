"""Review mode: a recorded session in the dashboard's view, a step slider and play/pause, read-only."""

from __future__ import annotations

import threading

import viser

from app.dashboard import dashboard_urls, start_guarded_server
from app.security import access_token
from app.view import StationView, planner_text
from smartpack.review_states import RecordedSession

PLAY_PERIOD_S = 1.5


class Review:
    """Serve ``session`` for review on ``host:port``; no command reaches a station."""

    def __init__(self, session: RecordedSession, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 allowed_origins: tuple[str, ...] = ()):
        self.session = session
        self.host = host
        self.token = access_token(host, token)
        self.server = start_guarded_server(host, port, self.token, allowed_origins)
        self.port = self.server.get_port()
        goods = None if session.goods is None else len(session.goods)
        planner = planner_text(session.planner, goods, live=False, rollouts=session.config.planning.rollouts)
        self.view = StationView(self.server, session.config, planner)
        self._lock = threading.Lock()
        self._shown = None
        self._index = -1
        self._playing = threading.Event()
        self._stop = threading.Event()
        n = len(session.states)
        gui = self.server.gui
        with self.view.controls:
            self.summary_md = gui.add_markdown(f"Reviewing **{session.path.name}** (read-only): {n} decisions; "
                                               f"the session {session.ended}")
            self.slider = gui.add_slider("Decision", min=1, max=max(n, 2), step=1, initial_value=1, disabled=n < 2)
            self.prev_btn = gui.add_button("Previous", icon=viser.Icon.PLAYER_TRACK_PREV)
            self.next_btn = gui.add_button("Next", icon=viser.Icon.PLAYER_TRACK_NEXT)
            self.play_btn = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            for warning in session.warnings:
                gui.add_markdown(f"⚠ {warning}")
        self.slider.on_update(lambda _: self.show(int(self.slider.value) - 1))
        self.prev_btn.on_click(lambda _: self._step(-1))
        self.next_btn.on_click(lambda _: self._step(+1))
        self.play_btn.on_click(lambda _: self._toggle_play())
        self.show(0)
        self._player = threading.Thread(target=self._play_loop, daemon=True, name="review-play")
        self._player.start()

    @property
    def url(self) -> str:
        """The URL to open the review by (see ``Dashboard.url``)."""
        return self.urls[0]

    @property
    def urls(self) -> list[str]:
        return dashboard_urls(self.host, self.port, self.token)

    def show(self, index: int) -> None:
        """Draw decision ``index`` (0-based) of the session."""
        states = self.session.states
        index = max(0, min(index, len(states) - 1))
        with self._lock:
            if index == self._index:
                return
            state, self._index = states[index], index
            title = (f"**Review · decision {index + 1} of {len(states)}** · step {state.step} · "
                     f"container {state.container} · occupancy {100 * state.occupancy:.1f}%\n\n"
                     f"{state.message} (journal seq {self.session.seqs[index]})")
            with self.server.atomic():
                self.view.draw(state, self._shown, title=title)
            self._shown = state
        if int(self.slider.value) != index + 1:
            self.slider.value = index + 1

    def _step(self, delta: int) -> None:
        self.show(self._index + delta)

    def _toggle_play(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
            self.play_btn.label, self.play_btn.icon = "Play", viser.Icon.PLAYER_PLAY
        else:
            if self._index >= len(self.session.states) - 1:
                self.show(0)
            self._playing.set()
            self.play_btn.label, self.play_btn.icon = "Pause", viser.Icon.PLAYER_PAUSE

    def _play_loop(self) -> None:
        while not self._stop.wait(PLAY_PERIOD_S):
            if self._playing.is_set():
                if self._index >= len(self.session.states) - 1:
                    self._toggle_play()
                else:
                    self._step(+1)

    def stop(self) -> None:
        self._stop.set()
        self.server.stop()
