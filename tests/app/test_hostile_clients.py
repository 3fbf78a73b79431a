"""Many and hostile clients against a real dashboard on loopback: each bad request or message is
refused or dropped with one log line, and the operator's session goes on (a confirm works after).

Bounded: every client thread stops after a fixed number of connections or a deadline.
"""

from __future__ import annotations

import contextlib
import http.client
import logging
import random
import socket
import threading
import time
from pathlib import Path

import msgspec
import pytest
import viser
import websockets.sync.client
from websockets.exceptions import ConnectionClosed, InvalidStatus

import app.security
from app.dashboard import Dashboard
from app.review import Review
from app.security import MAX_MESSAGE_BYTES
from smartpack.recording import read_journal
from smartpack.review_states import load_session
from smartpack.session import PLANNED
from tests.helpers import free_port, make_station, wait_for

TOKEN = "hostile-test-token"
SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample"
SUBPROTOCOL = f"viser-v{viser.__version__}"


def access_lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "smartpack.access"]


@pytest.fixture()
def dash(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="smartpack.access")
    station, recorder = make_station(tmp_path)
    d = Dashboard(station, port=free_port(), token=TOKEN)
    d.start()
    yield d
    d.stop()
    recorder.close()


CAMERA = msgspec.msgpack.encode({
    "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, -1.0, 1.0], "fov": 1.0,
    "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640, "look_at": [0.0, 0.0, 0.0],
    "up_direction": [0.0, 0.0, 1.0]})
"""What a browser sends first: viser counts a client as connected (runs its GUI callbacks) from its
first camera pose on."""


def connect(port: int, origin: str | None = None, token: str | None = TOKEN, timeout_s: float = 10):
    """A browser's websocket to the dashboard, connected as the viser client is (its camera sent)."""
    ws = raw_connect(port, origin, token, timeout_s)
    ws.send(CAMERA)
    return ws


def raw_connect(port: int, origin: str | None = None, token: str | None = TOKEN, timeout_s: float = 10):
    query = f"?token={token}" if token else ""
    return websockets.sync.client.connect(f"ws://127.0.0.1:{port}/{query}", origin=origin or f"http://127.0.0.1:{port}",
                                          subprotocols=[SUBPROTOCOL], open_timeout=timeout_s, max_size=None,
                                          max_queue=None)


def gui_update(uuid: str, updates) -> bytes:
    return msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})


def press(ws, button) -> None:
    ws.send(gui_update(button._impl.uuid, {"value": True}))


def confirm_through(ws, dash: Dashboard) -> int:
    """Press "Confirm placed" on ``ws`` for the step the station is on; returns the new step."""
    state = wait_for(lambda: (s := dash.station.state()).phase == PLANNED and s, what="a planned step")
    wait_for(lambda: dash._confirm_key == (state.step, True), what="the confirm button of the step")
    press(ws, dash.confirm_btn)
    wait_for(lambda: dash.station.state().step == state.step + 1, what=f"step {state.step} confirmed")
    return state.step + 1


def journal_events(dash: Dashboard, event: str) -> list[dict]:
    records, _ = read_journal(Path(dash.station.recorder.path) / "journal.jsonl")
    return [r for r in records if r["event"] == event]


def drain(ws, seconds: float) -> None:
    """Read what the server sends for ``seconds`` (a browser that keeps up)."""
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        try:
            ws.recv(timeout=0.05)
        except TimeoutError:
            pass


def test_twenty_browsers_come_and_go_while_the_operator_confirms(dash):
    """20 browsers' connections, opened and dropped at random (cleanly, or the socket cut without a
    close frame) while the operator confirms three steps: every confirm lands once, and the server
    holds no connection of a browser that left."""
    stop = threading.Event()
    errors: list[str] = []
    opened = [0]

    def browser(k: int) -> None:
        rng = random.Random(k)
        for _ in range(4):
            if stop.is_set():
                return
            try:
                ws = connect(dash.port)
                opened[0] += 1
                drain(ws, rng.uniform(0.0, 0.8))
                if rng.random() < 0.5:
                    ws.close()
                else:  # a tab killed: the TCP connection goes without a close frame
                    ws.socket.shutdown(socket.SHUT_RDWR)
                    ws.socket.close()
            except (OSError, ConnectionClosed, TimeoutError) as exc:
                errors.append(f"browser {k}: {type(exc).__name__}: {exc}")

    threads = [threading.Thread(target=browser, args=(k,), daemon=True) for k in range(20)]
    with connect(dash.port) as operator:
        for t in threads:
            t.start()
        step0 = dash.station.state().step
        for _ in range(3):
            confirm_through(operator, dash)
        stop.set()
        for t in threads:
            t.join(timeout=60)
        assert not any(t.is_alive() for t in threads)
        assert not errors, errors
        assert opened[0] >= 20
        confirms = [r["step"] for r in journal_events(dash, "confirm")]
        assert confirms == list(range(step0, step0 + 3))  # each confirmed once, none lost
        wait_for(lambda: len(dash.server.get_clients()) == 1, timeout_s=30, what="only the operator connected")
        confirm_through(operator, dash)  # and the operator's session goes on


def test_malformed_and_out_of_order_messages_are_dropped_with_one_line_each(dash, caplog):
    with connect(dash.port) as ws:
        wait_for(lambda: dash.station.state().phase == PLANNED, what="a planned step")
        old_confirm = dash.confirm_btn
        confirm_through(ws, dash)  # the step's button is removed once it is confirmed
        wait_for(lambda: dash.confirm_btn is not old_confirm, what="a new confirm button")
        caplog.clear()
        uuid = dash.confirm_btn._impl.uuid
        bad = [
            ("text frame", "hello"),
            ("random bytes", bytes(random.Random(1).randbytes(64))),
            ("msgpack list", msgspec.msgpack.encode([1, 2, 3])),
            ("no type", msgspec.msgpack.encode({"uuid": uuid})),
            ("unknown type", msgspec.msgpack.encode({"type": "NoSuchMessage"})),
            ("missing field", msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid})),
            ("relabel the button", gui_update(uuid, {"label": "pwned"})),
            ("enable it", gui_update(uuid, {"disabled": False, "value": True})),
            ("updates not a dict", gui_update(uuid, [1])),
            ("wrong value type", gui_update(uuid, {"value": "yes"})),
            ("no such control", gui_update("no-such-uuid", {"value": True})),
            ("a removed (earlier step's) button", gui_update(old_confirm._impl.uuid, {"value": True})),
        ]
        for _, message in bad:
            ws.send(message)
        step = dash.station.state().step
        assert confirm_through(ws, dash) == step + 1  # the same connection still works, in order
        lines = access_lines(caplog)
        assert len(lines) == len(bad), "\n".join(lines)
        assert all("refused websocket message" in line for line in lines)
        assert dash.confirm_btn.label == "Confirm placed"
        assert [r["step"] for r in journal_events(dash, "confirm")] == [step - 1, step]


def test_a_press_before_the_browsers_first_camera_pose_is_dropped(dash, caplog):
    """Out of order on the protocol: viser's client sends its camera pose on connecting, and viser
    ignores a client's presses until then (silently); the guard drops them with a line."""
    state = wait_for(lambda: (s := dash.station.state()).phase == PLANNED and s, what="a planned step")
    wait_for(lambda: dash._confirm_key == (state.step, True), what="the confirm button of the step")
    with raw_connect(dash.port) as ws:
        caplog.clear()
        press(ws, dash.confirm_btn)
        wait_for(lambda: access_lines(caplog), what="the log line")
        ws.send(CAMERA)  # now in order: the same connection confirms
        assert confirm_through(ws, dash) == state.step + 1
    lines = access_lines(caplog)
    assert len(lines) == 1 and "before the browser's first camera pose" in lines[0], lines
    assert [r["step"] for r in journal_events(dash, "confirm")] == [state.step]


def test_a_press_on_a_disabled_button_is_dropped(dash, caplog):
    apply = dash.calibration.apply_button
    assert apply.disabled  # until a calibration was made
    with connect(dash.port) as ws:
        caplog.clear()
        press(ws, apply)
        confirm_through(ws, dash)
    lines = access_lines(caplog)
    assert len(lines) == 1 and "disabled control" in lines[0], lines
    assert dash.last_notice is None or "Calibration" not in dash.last_notice[0]


def test_an_oversized_message_closes_that_connection_only(dash, caplog):
    with connect(dash.port) as operator, connect(dash.port) as hostile:
        caplog.clear()
        hostile.send(b"\x00" * (MAX_MESSAGE_BYTES + 1))
        with pytest.raises(ConnectionClosed) as info:
            for _ in range(10_000):
                hostile.recv(timeout=10)
        assert info.value.rcvd is not None and info.value.rcvd.code == 1009
        confirm_through(operator, dash)
        wait_for(lambda: access_lines(caplog), what="the log line")
    lines = access_lines(caplog)
    assert len(lines) == 1 and f"over {MAX_MESSAGE_BYTES} bytes" in lines[0], lines


def test_a_session_that_may_not_press_never_reaches_a_button(dash, caplog):
    """A page without the token, or from a foreign Origin, cannot open the websocket, so its GUI update
    for "Confirm placed" never arrives; each attempt is one log line."""
    wait_for(lambda: dash.station.state().phase == PLANNED, what="a planned step")
    step = dash.station.state().step
    caplog.clear()
    attempts = [dict(token=None), dict(token="wrong"), dict(origin="http://evil.example"),
                dict(origin=f"http://evil.example:{dash.port}"), dict(origin="null")]
    for kwargs in attempts:
        with pytest.raises(InvalidStatus) as info:
            raw_connect(dash.port, **kwargs)
        assert info.value.response.status_code in (401, 403), kwargs
    # a raw upgrade that sends the update regardless of the answer gets no further either
    with socket.create_connection(("127.0.0.1", dash.port), timeout=10) as s:
        s.sendall((f"GET /?token={TOKEN} HTTP/1.1\r\nHost: 127.0.0.1:{dash.port}\r\nUpgrade: websocket\r\n"
                   "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                   "Sec-WebSocket-Version: 13\r\nOrigin: http://evil.example\r\n\r\n").encode())
        assert s.recv(100).startswith(b"HTTP/1.1 403")
        with contextlib.suppress(OSError):
            s.sendall(gui_update(dash.confirm_btn._impl.uuid, {"value": True}))
    lines = access_lines(caplog)
    assert len(lines) == len(attempts) + 1, lines
    assert dash.station.state().step == step and not journal_events(dash, "confirm")
    with connect(dash.port) as ws:
        confirm_through(ws, dash)


LEAVING_PATHS = [
    "/../pyproject.toml",
    "/%2e%2e/pyproject.toml",
    "/%2e%2e%2fpyproject.toml",
    "/..%2fpyproject.toml",
    "/%2E%2E%2Fpyproject.toml",
    "/%252e%252e%252fpyproject.toml",
    "/..\\pyproject.toml",
    "/%2e%2e%5cpyproject.toml",
    "/static/../pyproject.toml",
    "/static/..%2fpyproject.toml",
    "/static/%2e%2e/%2e%2e/pyproject.toml",
    "/static/review/../../pyproject.toml",
    "/static/review/..%2f..%2fsecret.txt",
    "/static/review/%2e%2e%2f%2e%2e%2fsecret.txt",
    "/static/review/..\\..\\secret.txt",
    "/static/review/%2e%2e%5c%2e%2e%5csecret.txt",
    "/static/review/page.html%00.txt",
    "//etc/passwd",  # absolute paths inside the path: Path(root) / "/etc/passwd" is /etc/passwd
    "/%2fetc%2fpasswd",
    "/static//etc/passwd",
    "/static/%2fetc%2fpasswd",
    "/static/review/%2f%2fetc%2fpasswd",
    "/static/review/%5c%5cetc%5cpasswd",
]


def raw_get(port: int, path: str, token: str) -> tuple[int, bytes]:
    """GET ``path`` exactly as given (urllib would normalise it)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        sep = "&" if "?" in path else "?"
        conn.request("GET", f"{path}{sep}token={token}" if token else path)
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


@pytest.fixture()
def exported_folder(tmp_path, monkeypatch):
    """A served static/ folder with an exported page in review/, a file beside static/, and a
    symlink out of review/ (to the file beside)."""
    static = tmp_path / "static"
    (static / "review").mkdir(parents=True)
    (static / "review" / "page.html").write_text("<html>exported review</html>")
    (tmp_path / "secret.txt").write_text("SECRET")
    (static / "review" / "link.txt").symlink_to(tmp_path / "secret.txt")
    monkeypatch.setattr(app.security, "STATIC_DIR", static)
    return static


@pytest.mark.parametrize("kind", ["serve", "review"])
def test_paths_that_leave_the_served_folders_are_refused(kind, tmp_path, exported_folder, caplog):
    caplog.set_level(logging.WARNING, logger="smartpack.access")
    if kind == "serve":
        station, recorder = make_station(tmp_path)
        server = Dashboard(station, port=free_port(), token=TOKEN)
        server.start()
    else:
        recorder = None
        server = Review(load_session(SAMPLE), port=free_port(), token=TOKEN)
    try:
        status, body = raw_get(server.port, "/static/review/page.html", TOKEN)
        assert status == 200 and b"exported review" in body  # the exported page itself is served
        assert raw_get(server.port, "/", TOKEN)[0] == 200
        caplog.clear()
        for path in LEAVING_PATHS:
            status, body = raw_get(server.port, path, TOKEN)
            assert status == 404, path
            assert b"SECRET" not in body and b"[project]" not in body and b"root:" not in body, path
        lines = access_lines(caplog)
        assert len(lines) == len(LEAVING_PATHS), "\n".join(lines)
        status, body = raw_get(server.port, "/static/review/link.txt", TOKEN)
        assert status == 404 and b"SECRET" not in body  # a symlink out of the folder is not followed
        if kind == "serve":
            with connect(server.port) as ws:
                confirm_through(ws, server)
    finally:
        server.stop()
        if recorder is not None:
            recorder.close()
