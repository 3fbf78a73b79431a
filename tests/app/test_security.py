"""The dashboard's access guard against a real viser server: Host, Origin and the access token."""

import urllib.error
import urllib.request
from pathlib import Path

import pytest
import websockets.sync.client
from websockets.exceptions import InvalidStatus

from app.dashboard import Dashboard
from app.review import Review
from smartpack.review_states import load_session
from smartpack.session import Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig

from .conftest import free_port


@pytest.fixture(scope="module")
def guarded():
    cfg = StationConfig()
    dash = Dashboard(Station(cfg, SimSource(cfg, rng=0)), port=free_port(), token="s3cret-token",
                     allowed_origins=("https://cell-pc.example:8443",))
    yield dash
    dash.stop()


def get(url: str, headers: dict | None = None):
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def ws(dash, origin: str, query: str = "", cookie: str | None = None):
    headers = {"Cookie": cookie} if cookie else None
    return websockets.sync.client.connect(f"ws://127.0.0.1:{dash.port}/{query}", origin=origin,
                                          subprotocols=["viser-v1"], additional_headers=headers, open_timeout=10)


def test_page_needs_the_token(guarded):
    base = f"http://127.0.0.1:{guarded.port}/"
    assert get(base)[0] == 401
    assert get(base + "?token=wrong")[0] == 401
    status, headers, body = get(base + "?token=s3cret-token")
    assert status == 200 and b"<html" in body.lower()
    assert "smartpack_token=s3cret-token" in headers["Set-Cookie"] and "HttpOnly" in headers["Set-Cookie"]
    assert get(base, {"Cookie": "smartpack_token=s3cret-token"})[0] == 200


def test_websocket_needs_same_origin_and_the_token(guarded):
    own = f"http://127.0.0.1:{guarded.port}"
    with pytest.raises(InvalidStatus) as info:
        ws(guarded, own)
    assert info.value.response.status_code == 401
    with pytest.raises(InvalidStatus) as info:
        ws(guarded, "http://evil.example", "?token=s3cret-token")
    assert info.value.response.status_code == 403
    with ws(guarded, own, cookie="smartpack_token=s3cret-token"):
        pass
    with ws(guarded, "https://cell-pc.example:8443", "?token=s3cret-token"):
        pass  # an origin allowed by the configuration


def test_dns_rebinding_host_is_refused(guarded):
    status = get(f"http://127.0.0.1:{guarded.port}/?token=s3cret-token", {"Host": f"evil.example:{guarded.port}"})[0]
    assert status == 403


def test_static_help_page_is_served(guarded):
    status, headers, body = get(f"http://127.0.0.1:{guarded.port}/static/help.html?token=s3cret-token")
    assert status == 200 and b"Confirm placed" in body and headers["Content-Type"].startswith("text/html")
    assert get(f"http://127.0.0.1:{guarded.port}/static/../pyproject.toml?token=s3cret-token")[0] == 404


def test_remote_bind_generates_a_token():
    cfg = StationConfig()
    dash = Dashboard(Station(cfg, SimSource(cfg, rng=0)), host="0.0.0.0", port=free_port())
    try:
        assert len(dash.token) >= 16 and dash.token in dash.url
    finally:
        dash.stop()


def test_remote_review_requires_the_token_it_prints():
    session = load_session(Path(__file__).resolve().parents[2] / "recordings" / "sample")
    review = Review(session, host="0.0.0.0", port=free_port())
    try:
        base = f"http://127.0.0.1:{review.port}/"
        assert review.token and get(base)[0] == 401
        assert get(review.url)[0] == 200
    finally:
        review.stop()


def test_port_0_serves_on_the_port_the_system_chose():
    """``--port 0`` (any free port): the guard once allowed only "127.0.0.1:0" as Host, so every
    request was refused (403, unknown Host)."""
    from app.dashboard import start_guarded_server

    server = start_guarded_server("127.0.0.1", 0, "", ())
    try:
        port = server.get_port()
        assert port != 0
        status, _, body = get(f"http://127.0.0.1:{port}/")
        assert status == 200 and b"<html" in body.lower()
    finally:
        server.stop()
