"""The dashboard's access guard against a real viser server: Host, Origin and the access token."""

import ipaddress
import socket
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import websockets.sync.client
from websockets.exceptions import InvalidStatus

from app.dashboard import Dashboard
from app.review import Review
from app.security import AccessPolicy
from smartpack.review_states import load_session
from smartpack.session import Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from tests.helpers import free_port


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


def non_loopback_address() -> str:
    """An address of this machine other PCs can reach: the source address of its default route."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("198.51.100.1", 9))  # TEST-NET-2: UDP connect only looks up the route, sends nothing
        except OSError:
            pytest.skip("this machine has no IPv4 route off loopback")
        address = s.getsockname()[0]
    if ipaddress.ip_address(address).is_loopback:
        pytest.skip("this machine has no non-loopback IPv4 address")
    return address


@pytest.fixture(scope="module")
def on_all_interfaces():
    cfg = StationConfig()
    dash = Dashboard(Station(cfg, SimSource(cfg, rng=0)), host="0.0.0.0", port=free_port(), token="s3cret-token")
    yield dash
    dash.stop()


def test_bound_to_all_interfaces_another_pc_can_open_it_by_this_machines_address(on_all_interfaces):
    """``serve --host 0.0.0.0``: another PC opens ``http://<LAN address>:<port>/?token=...``, and its
    browser sends that as Host, and as the websocket's Origin. Only loopback names were allowed
    (403, unknown Host), so the dashboard could not be reached from the LAN at all."""
    address, port = non_loopback_address(), on_all_interfaces.port
    status, headers, body = get(f"http://{address}:{port}/?token=s3cret-token")  # Host: <address>:<port>
    assert status == 200 and b"<html" in body.lower()
    assert get(f"http://{address}:{port}/")[0] == 401  # still needs the token
    with websockets.sync.client.connect(f"ws://{address}:{port}/", origin=f"http://{address}:{port}",
                                        subprotocols=["viser-v1"], open_timeout=10,
                                        additional_headers={"Cookie": "smartpack_token=s3cret-token"}):
        pass
    for origin in ("http://evil.example", f"http://evil.example:{port}", f"http://{address}:{port + 1}"):
        with pytest.raises(InvalidStatus) as info:
            websockets.sync.client.connect(f"ws://{address}:{port}/?token=s3cret-token", origin=origin,
                                           subprotocols=["viser-v1"], open_timeout=10)
        assert info.value.response.status_code == 403, origin


def test_bound_to_all_interfaces_a_rebinding_or_foreign_host_is_still_refused(on_all_interfaces):
    address, port = non_loopback_address(), on_all_interfaces.port
    url = f"http://{address}:{port}/?token=s3cret-token"
    for host in (f"evil.example:{port}", f"198.51.100.1:{port}", f"{address}:{port + 1}", address):
        assert get(url, {"Host": host})[0] == 403, host
    assert get(url, {"Host": f"{socket.gethostname().upper()}:{port}"})[0] == 200  # the machine's own name


def test_a_loopback_bind_allows_no_machine_name_or_lan_address():
    """Without a token (loopback binds) the Host check is the only guard against DNS rebinding: it
    stays at the loopback names."""
    policy = AccessPolicy.for_server("127.0.0.1", 8080)
    assert policy.allows_host("127.0.0.1:8080", "127.0.0.1") and policy.allows_host("localhost:8080", "127.0.0.1")
    assert not policy.allows_host(f"{socket.gethostname()}:8080", "127.0.0.1")
    assert not policy.allows_host("192.0.2.2:8080", "192.0.2.2")


@pytest.mark.parametrize("bind", ["0.0.0.0", "::", "", "192.0.2.2"])
def test_a_remote_bind_allows_the_address_the_request_came_in_on(bind):
    policy = AccessPolicy.for_server(bind, 8094, token="t")
    assert policy.allows_host("192.0.2.2:8094", "192.0.2.2")
    assert policy.allows_host("192.0.2.2:8094", "::ffff:192.0.2.2")  # an IPv4 peer of a dual-stack socket
    assert policy.allows_host("[fd00::2]:8094", "fd00::2") and policy.allows_host("[FD00:0::2]:8094", "fd00::2")
    assert policy.allows_origin("http://192.0.2.2:8094", "192.0.2.2")
    assert policy.allows_host(f"{socket.getfqdn()}:8094", "192.0.2.2")
    for host in ("10.0.0.7:8094", "192.0.2.2:8095", "192.0.2.2", "evil.example:8094", "[fd00::3]:8094"):
        assert not policy.allows_host(host, "192.0.2.2") and not policy.allows_host(host, "fd00::2"), host
    assert not policy.allows_origin("http://evil.example:8094", "192.0.2.2")
    assert not policy.allows_origin("ftp://192.0.2.2:8094", "192.0.2.2")


def test_bound_to_all_interfaces_the_url_is_one_another_pc_can_open(on_all_interfaces):
    """The URL once said ``http://127.0.0.1:<port>/``, which another PC cannot open."""
    address = non_loopback_address()
    assert urlsplit(on_all_interfaces.url).hostname == address
    assert on_all_interfaces.url == f"http://{address}:{on_all_interfaces.port}/?token=s3cret-token"
    for url in on_all_interfaces.urls:  # the address, this machine's name and loopback
        assert get(url)[0] == 200, url


def test_bound_to_one_address_the_url_is_that_address():
    """``--host <an address of this machine>`` listens there only: the printed 127.0.0.1 URL was refused."""
    address = non_loopback_address()
    session = load_session(Path(__file__).resolve().parents[2] / "recordings" / "sample")
    review = Review(session, host=address, port=free_port(), token="abc")
    try:
        assert get(review.url)[0] == 200
        assert review.urls == [f"http://{address}:{review.port}/?token=abc"]
    finally:
        review.stop()


def test_review_prints_a_url_that_works_from_the_lan():
    """``smartpack review --host 0.0.0.0``: the URL on stdout (the one a user copies) opens the review
    by this machine's LAN address, with the token."""
    address, port = non_loopback_address(), free_port()
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-m", "smartpack.cli", "review", str(root / "recordings" / "sample"),
                             "--host", "0.0.0.0", "--port", str(port), "--token", "abc"],
                            cwd=root, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        lines = []
        for line in proc.stdout:  # the URL comes once the server listens
            lines.append(line)
            if line.startswith("Smart Pack review"):
                break
        url = lines[-1].rsplit(" ", 1)[-1].strip()
        assert url == f"http://{address}:{port}/?token=abc", lines
        assert get(url)[0] == 200
    finally:
        proc.terminate()
        proc.communicate(timeout=30)


def test_a_name_this_machine_does_not_know_is_allowed_by_its_origin():
    """README: a DNS alias (or a reverse proxy's name) is allowed with ``--allow-origin``."""
    policy = AccessPolicy.for_server("0.0.0.0", 8080, ("http://station-3.lan:8080",), "t")
    assert policy.allows_host("station-3.lan:8080") and policy.allows_origin("http://station-3.lan:8080")
    assert not AccessPolicy.for_server("0.0.0.0", 8080, (), "t").allows_host("station-3.lan:8080")


def test_on_port_80_a_host_without_the_port_is_allowed():
    """Browsers leave the default port out of Host and Origin: ``--port 80`` refused every request."""
    policy = AccessPolicy.for_server("127.0.0.1", 80)
    assert policy.allows_host("localhost") and policy.allows_host("[::1]") and policy.allows_host("127.0.0.1:80")
    assert policy.allows_origin("http://localhost") and not policy.allows_origin("http://evil.example")
    assert not policy.allows_host("evil.example")
    assert not AccessPolicy.for_server("127.0.0.1", 8080).allows_host("localhost")
