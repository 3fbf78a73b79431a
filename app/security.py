"""Guarding viser's HTTP/websocket endpoint: same-origin websockets, an access token, our static files.

viser 1.1 serves its client and its websocket on one port with no authentication and no Origin
check: any web page the operator visits could open ``ws://127.0.0.1:8080`` and press the station's
buttons. viser has no hook for this, so ``guarded_viser`` wraps the ``process_request`` handler
that viser hands to ``websockets.serve`` while the server starts:

- a websocket upgrade must carry an ``Origin`` of the dashboard itself (the hosts it is reached
  by) or one listed in ``station.toml``; anything else gets 403;
- every request's ``Host`` must be one of those hosts (a DNS-rebinding page has its own Host);
- with a token, every request needs it: ``?token=...`` once (which sets an HttpOnly cookie)
  or the cookie; without it, 401;
- ``/static/...`` is served from the project's ``static/`` folder.
"""

from __future__ import annotations

import contextlib
import hmac
import http
import ipaddress
import mimetypes
import secrets
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import websockets.asyncio.server
from websockets.datastructures import Headers
from websockets.http11 import Response

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
COOKIE = "smartpack_token"
_patch_lock = threading.Lock()


@dataclass(frozen=True)
class AccessPolicy:
    """Who may load the dashboard and open its websocket."""

    hosts: frozenset[str]
    """Allowed ``Host`` header values, ``name:port``."""
    origins: frozenset[str] = field(default_factory=frozenset)
    """Allowed websocket ``Origin`` values, ``scheme://name:port``."""
    token: str = ""
    """Access token; empty means none is required."""

    @classmethod
    def for_server(cls, bind_host: str, port: int, extra_origins: tuple[str, ...] = (), token: str = "",
                   extra_hosts: tuple[str, ...] = ()) -> AccessPolicy:
        names = {"127.0.0.1", "localhost", "[::1]"}
        if bind_host not in ("0.0.0.0", "::", ""):
            names.add(f"[{bind_host}]" if ":" in bind_host else bind_host)
        names.update(extra_hosts)
        for origin in extra_origins:
            netloc = urlsplit(origin).netloc
            if netloc:
                names.add(netloc.rsplit(":", 1)[0] if netloc.count(":") == 1 or netloc.endswith("]") else netloc)
        hosts = frozenset(f"{n}:{port}" for n in names)
        origins = frozenset({f"{scheme}://{h}" for h in hosts for scheme in ("http", "https")} | set(extra_origins))
        return cls(hosts=hosts, origins=origins, token=token)


def is_loopback(host: str) -> bool:
    """True for an address only this machine can reach (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def access_token(host: str, token: str | None) -> str:
    """The token in force: the given one, or a new random one when ``host`` is not loopback."""
    if token is None and not is_loopback(host):
        return secrets.token_urlsafe(16)  # remote use always needs a token
    return token or ""


def _reply(status: http.HTTPStatus, text: str, headers: dict[str, str] | None = None) -> Response:
    body = text.encode()
    h = Headers({"Content-Type": "text/plain; charset=utf-8", "Content-Length": str(len(body)), **(headers or {})})
    return Response(status.value, status.phrase, h, body)


def _cookie_token(cookie_header: str) -> str:
    for part in cookie_header.split(";"):
        name, _, value = part.strip().partition("=")
        if name == COOKIE:
            return value
    return ""


def _static(path: str) -> Response:
    rel = path.removeprefix("/static/")
    if not rel or any(seg in ("", "..") for seg in rel.split("/")):
        return _reply(http.HTTPStatus.NOT_FOUND, "not found")
    file = STATIC_DIR / rel
    if not file.is_file():
        return _reply(http.HTTPStatus.NOT_FOUND, "not found")
    body = file.read_bytes()
    mime = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
    if mime.startswith("text/") or mime in ("application/javascript", "image/svg+xml"):
        mime += "; charset=utf-8"
    return Response(200, "OK", Headers({"Content-Type": mime, "Content-Length": str(len(body))}), body)


def make_guard(policy: AccessPolicy, inner):
    """A ``process_request`` handler that applies ``policy`` and then defers to viser's ``inner``."""

    def guard(connection, request):
        headers = request.headers
        if headers.get("Host", "") not in policy.hosts:
            return _reply(http.HTTPStatus.FORBIDDEN, "forbidden: unknown Host")
        is_websocket = headers.get("Upgrade", "").lower() == "websocket"
        if is_websocket and headers.get("Origin", "") not in policy.origins:
            return _reply(http.HTTPStatus.FORBIDDEN, "forbidden: cross-origin websocket")
        url = urlsplit(request.path)
        set_cookie = None
        if policy.token:
            query_token = parse_qs(url.query).get("token", [""])[0]
            supplied = query_token or _cookie_token(headers.get("Cookie", ""))
            if not hmac.compare_digest(supplied.encode(), policy.token.encode()):
                return _reply(http.HTTPStatus.UNAUTHORIZED, "unauthorized: open the dashboard's URL with ?token=...")
            if query_token:
                set_cookie = f"{COOKIE}={policy.token}; HttpOnly; SameSite=Strict; Path=/"
        if not is_websocket and url.path.startswith("/static/"):
            response = _static(url.path)
        else:
            response = inner(connection, request) if inner is not None else None
        if response is not None and set_cookie:
            response.headers["Set-Cookie"] = set_cookie
        return response

    return guard


@contextlib.contextmanager
def guarded_viser(policy_for_port) -> Iterator[None]:
    """While active, servers started through ``websockets.asyncio.server.serve`` get the guard.

    ``policy_for_port(port) -> AccessPolicy`` is asked once the port is known (viser moves to the
    next port when one is taken).
    """
    original = websockets.asyncio.server.serve

    class GuardedServe(original):  # type: ignore[misc, valid-type]
        def __init__(self, handler, host=None, port=None, **kwargs):
            kwargs["process_request"] = make_guard(policy_for_port(port), kwargs.get("process_request"))
            super().__init__(handler, host, port, **kwargs)

    with _patch_lock:
        websockets.asyncio.server.serve = GuardedServe
        try:
            yield
        finally:
            websockets.asyncio.server.serve = original
