"""Guarding viser's HTTP/websocket endpoint: same-origin websockets, an access token, our static files.

viser 1.1 serves its client and its websocket on one port with no authentication and no Origin
check: any web page the operator visits could open ``ws://127.0.0.1:8080`` and press the station's
buttons. viser has no hook for this, so ``guarded_viser`` wraps the ``process_request`` handler
that viser hands to ``websockets.serve`` while the server starts:

- every request's ``Host`` must name this machine (a DNS-rebinding page has its own Host): the
  loopback names, the bind address, and, bound to a non-loopback address, this machine's host
  name and FQDN and the address the request came in on (see ``AccessPolicy``);
- a websocket upgrade must carry an ``Origin`` of the dashboard itself (``http(s)://`` one of
  those hosts) or one given with ``--allow-origin``; anything else gets 403;
- with a token, every request needs it: ``?token=...`` once (which sets an HttpOnly cookie)
  or the cookie; without it, 401;
- ``/static/...`` is served from the project's ``static/`` folder;
- a request path that tries to leave the served folders (``..``, an absolute path such as
  ``//etc/passwd``, also percent-encoded or with backslashes) gets 404;
- websocket messages are checked before viser reads them (``MessageGuard``): a text frame, bytes
  that are no viser message, a GUI update before the browser's first camera pose, of anything but
  a control's value, for a control that is gone or disabled, or of the wrong type is dropped; a
  message over ``MAX_MESSAGE_BYTES`` closes the connection (1009).

Each refusal is one warning line on the ``smartpack.access`` logger (stderr by default), and the
connection, or the other connections, go on.
"""

from __future__ import annotations

import contextlib
import hmac
import http
import ipaddress
import logging
import math
import mimetypes
import secrets
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import parse_qs, unquote, urlsplit

import websockets.asyncio.server
from websockets.datastructures import Headers
from websockets.http11 import Response

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
COOKIE = "smartpack_token"
MAX_MESSAGE_BYTES = 2**20
"""Largest websocket message a browser may send (viser allows 50 MB). The dashboard's client sends
clicks, values and camera poses of a few hundred bytes; it uploads no files."""
_patch_lock = threading.Lock()
log = logging.getLogger("smartpack.access")


ALL_INTERFACES = ("0.0.0.0", "::", "")
"""Bind addresses that listen on every interface of this machine."""


def _bracket(name: str) -> str:
    """``name`` as it stands before ``:port`` in a Host header or URL (an IPv6 address in brackets)."""
    return f"[{name}]" if ":" in name and not name.startswith("[") else name


def _ip(name: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    """The address ``name`` (``1.2.3.4``, ``[::1]``, ``::ffff:1.2.3.4``, ``fe80::1%eth0``) spells, or None."""
    try:
        ip = ipaddress.ip_address(name.removeprefix("[").removesuffix("]").split("%", 1)[0])
    except ValueError:
        return None
    mapped = getattr(ip, "ipv4_mapped", None)  # what an IPv4 peer of a dual-stack socket looks like
    return mapped or ip


def machine_names() -> set[str]:
    """This machine's host name and FQDN, lower case (browsers send Host in lower case)."""
    names = {socket.gethostname(), socket.getfqdn()}
    return {n.lower() for n in names if n and n.lower() != "localhost"}


def lan_address(family: socket.AddressFamily = socket.AF_INET) -> str | None:
    """This machine's address other PCs most likely reach it by, or None when it has none off loopback.

    The source address of the default route (a UDP ``connect`` looks up the route and sends nothing),
    else a non-loopback address the host name resolves to.
    """
    probe = "198.51.100.1" if family == socket.AF_INET else "2001:db8::1"  # documentation addresses
    candidates = []
    with contextlib.suppress(OSError), socket.socket(family, socket.SOCK_DGRAM) as s:
        s.connect((probe, 9))
        candidates.append(s.getsockname()[0])
    with contextlib.suppress(OSError):
        candidates += [info[4][0] for info in socket.getaddrinfo(socket.gethostname(), None, family)]
    for address in candidates:
        ip = _ip(address)
        if ip is not None and not (ip.is_loopback or ip.is_link_local or ip.is_unspecified):
            return str(ip)
    return None


def url_hosts(bind_host: str) -> list[str]:
    """Host parts (no port) of URLs that reach a server bound to ``bind_host``, the one to print first.

    Bound to every interface, the first is the LAN address (0.0.0.0 printed as 127.0.0.1 reached this
    PC only); the machine's names and loopback follow. ``::`` listens on IPv6 only (asyncio sets
    IPV6_V6ONLY), so it gets IPv6 addresses. A specific address or name is the only one it listens on.
    """
    if bind_host not in ALL_INTERFACES:
        return [_bracket(bind_host)]
    family = socket.AF_INET6 if bind_host == "::" else socket.AF_INET
    loopback = "[::1]" if bind_host == "::" else "127.0.0.1"
    lan = lan_address(family)
    hosts = [_bracket(lan)] if lan else []
    hosts += sorted(machine_names(), key=len) + [loopback]
    return list(dict.fromkeys(hosts))


@dataclass(frozen=True)
class AccessPolicy:
    """Who may load the dashboard and open its websocket.

    The ``Host`` check is what stops DNS rebinding when no token is required (loopback binds): a
    page at ``http://evil.example:8080`` whose name is made to resolve to 127.0.0.1 reaches the
    server with ``Host: evil.example:8080``, and its websocket ``Origin`` is then "same-origin". So
    ``Host`` must name this machine, and only names that no attacker's page can have are allowed:

    - always the loopback names, and the bind address itself (``--host 192.0.2.2``);
    - bound to any non-loopback address (a token is then required unless ``--token ''``): this
      machine's host name and FQDN, and, as ``own_address_hosts`` says, the address the request
      came in on (``Host: 192.0.2.2:8080`` on a connection to 192.0.2.2). An IP literal cannot be rebound:
      a page whose origin is ``http://<this machine's address>:<port>`` was served by this server.
      Taking the connection's own address rather than a list made at start covers every interface,
      IPv6 and addresses that change (DHCP) without enumerating them, which the standard library
      cannot do portably. Machine names stay off for loopback binds: there the Host check is the
      only guard, and a short host name is resolved through the LAN's DNS search domains.

    Names this machine does not know (a DNS alias, a reverse proxy) are allowed by listing their
    origin with ``--allow-origin``. With a token the Host check is defence in depth: a rebinding
    page knows neither the token nor, being on another host, gets the cookie.
    """

    hosts: frozenset[str]
    """Allowed ``Host`` header values, ``name:port`` in lower case."""
    origins: frozenset[str] = field(default_factory=frozenset)
    """Allowed websocket ``Origin`` values, ``scheme://name:port``."""
    token: str = ""
    """Access token; empty means none is required."""
    port: int = 0
    """The port the server listens on."""
    own_address_hosts: bool = False
    """Also allow as Host (and Origin ``http(s)://`` it) the IP address the connection came in on."""

    @classmethod
    def for_server(cls, bind_host: str, port: int, extra_origins: tuple[str, ...] = (), token: str = "",
                   extra_hosts: tuple[str, ...] = ()) -> AccessPolicy:
        names = {"127.0.0.1", "localhost", "[::1]"}
        remote = not is_loopback(bind_host)
        if bind_host not in ALL_INTERFACES:
            names.add(_bracket(bind_host.lower()))
        if remote:
            names.update(machine_names())
        names.update(extra_hosts)
        for origin in extra_origins:
            netloc = urlsplit(origin).netloc
            if netloc:
                names.add(netloc.rsplit(":", 1)[0] if netloc.count(":") == 1 or netloc.endswith("]") else netloc)
        hosts = frozenset(f"{n}:{port}".lower() for n in names)
        origins = frozenset({f"{scheme}://{h}" for h in hosts for scheme in ("http", "https")} | set(extra_origins))
        return cls(hosts=hosts, origins=origins, token=token, port=port, own_address_hosts=remote)

    def allows_host(self, host: str, local_address: str | None = None) -> bool:
        """Whether ``host`` (a Host header, ``name:port``) names this server on a connection to ``local_address``."""
        host = host.lower()
        if self.port == 80 and (":" not in host or host.endswith("]")):
            host += ":80"  # browsers leave the default port out of Host and Origin
        if host in self.hosts:
            return True
        if not (self.own_address_hosts and local_address):
            return False
        name, sep, port = host.rpartition(":")
        own = _ip(local_address)
        return bool(sep) and port == str(self.port) and own is not None and _ip(name) == own

    def allows_origin(self, origin: str, local_address: str | None = None) -> bool:
        """Whether a websocket ``Origin`` is the dashboard's own page (or one allowed by configuration)."""
        if origin in self.origins:
            return True
        scheme, sep, netloc = origin.partition("://")
        return bool(sep) and scheme in ("http", "https") and self.allows_host(netloc, local_address)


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


def _decoded_path(path: str) -> str:
    """``path`` (a request path without its query) percent-decoded until it no longer changes
    (``%252e`` is ``%2e`` is ``.``), with backslashes as slashes (``..\\`` on a server that reads them)."""
    for _ in range(4):
        decoded = unquote(path)
        if decoded == path:
            break
        path = decoded
    return path.replace("\\", "/")


def leaves_folder(path: str) -> bool:
    """Whether a request path tries to leave the folder it is served from: a ``..`` segment, an
    absolute path inside it (``//etc/passwd``: ``Path(root) / "/etc"`` is ``/etc``), also encoded or
    with backslashes, or a NUL byte."""
    decoded = _decoded_path(path)
    return "\x00" in decoded or "//" in decoded or any(seg == ".." for seg in decoded.split("/"))


def _static(path: str) -> Response | None:
    """The file of ``/static/<rel>``; None when there is no such file (or it lies outside ``static/``)."""
    rel = _decoded_path(path.removeprefix("/static/"))
    if not rel or any(seg in ("", ".", "..") for seg in rel.split("/")):
        return None
    root = STATIC_DIR.resolve()
    file = (root / rel).resolve()
    if not file.is_relative_to(root) or not file.is_file():  # a symlink out of static/ is not served
        return None
    body = file.read_bytes()
    mime = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
    if mime.startswith("text/") or mime in ("application/javascript", "image/svg+xml"):
        mime += "; charset=utf-8"
    return Response(200, "OK", Headers({"Content-Type": mime, "Content-Length": str(len(body))}), body)


def _peer(connection) -> str:
    remote = getattr(connection, "remote_address", None)
    return f"{_bracket(str(remote[0]))}:{remote[1]}" if isinstance(remote, tuple) and len(remote) >= 2 else "?"


def refuse(connection, what: str, why: str) -> None:
    """The one log line of a refused request or dropped message."""
    log.warning("smartpack: refused %s from %s: %s", what, _peer(connection), why)


def make_guard(policy: AccessPolicy, inner):
    """A ``process_request`` handler that applies ``policy`` and then defers to viser's ``inner``."""

    def guard(connection, request):
        headers = request.headers
        local = getattr(connection, "local_address", None)
        local_address = local[0] if isinstance(local, tuple) and local else None
        # The request target as sent: urlsplit would read "//etc/passwd" as the host "etc" and path "/passwd".
        path, _, query = request.path.partition("?")
        path = path.partition("#")[0]
        what = f"request {path[:120]!r}"

        def refused(status: http.HTTPStatus, text: str) -> Response:
            refuse(connection, what, f"{status.value} {text}")
            return _reply(status, text)

        if not policy.allows_host(headers.get("Host", ""), local_address):
            return refused(http.HTTPStatus.FORBIDDEN, "forbidden: unknown Host")
        is_websocket = headers.get("Upgrade", "").lower() == "websocket"
        if is_websocket and not policy.allows_origin(headers.get("Origin", ""), local_address):
            return refused(http.HTTPStatus.FORBIDDEN, "forbidden: cross-origin websocket")
        set_cookie = None
        if policy.token:
            query_token = parse_qs(query).get("token", [""])[0]
            supplied = query_token or _cookie_token(headers.get("Cookie", ""))
            if not hmac.compare_digest(supplied.encode(), policy.token.encode()):
                return refused(http.HTTPStatus.UNAUTHORIZED, "unauthorized: open the dashboard's URL with ?token=...")
            if query_token:
                set_cookie = f"{COOKIE}={policy.token}; HttpOnly; SameSite=Strict; Path=/"
        if leaves_folder(path):
            return refused(http.HTTPStatus.NOT_FOUND, "not found: the path leaves the served folder")
        if not is_websocket and path.startswith("/static/"):
            response = _static(path) or _reply(http.HTTPStatus.NOT_FOUND, "not found")
        else:
            response = inner(connection, request) if inner is not None else None
        if response is not None and set_cookie:
            response.headers["Set-Cookie"] = set_cookie
        return response

    return guard


class MessageGuard:
    """Checks every websocket message a browser sends before viser reads it (module docstring).

    viser asserts on a text frame and on a GUI update of a property a control lacks, and casts a value
    to the control's type, in tasks of its event loop: each was a traceback in the log. It also
    applies any property a client sends (``disabled``, ``label``) and shows it to every browser, and
    runs a disabled button's callbacks. ``attach`` gives it the server's GUI once the server exists.
    """

    def __init__(self) -> None:
        self._gui = None

    def attach(self, gui) -> None:
        """Check GUI updates against ``gui``'s current controls (viser's ``server.gui``)."""
        self._gui = gui

    def problem(self, raw, greeted: bool = True) -> tuple[str | None, object]:
        """Why the message ``raw`` (a websocket frame's payload) is dropped (None to pass it on), and the
        viser message it is (None when it is none).

        ``greeted``: whether this connection sent its first camera pose (viser's client sends it on
        connecting; viser ignores a client's presses until then, silently)."""
        from viser import _messages  # viser's own decoder: what passes here is what viser reads

        if not isinstance(raw, bytes):
            return "a text frame (viser speaks msgpack)", None
        try:
            message = _messages.Message.deserialize(raw)
        except Exception as exc:  # noqa: BLE001 - whatever the bytes were, they are no viser message
            return f"not a viser message ({type(exc).__name__})", None
        if isinstance(message, _messages.GuiUpdateMessage):
            if not greeted:
                return "a GUI update before the browser's first camera pose (out of order)", message
            return self._gui_update_problem(message), message
        return None, message

    def _gui_update_problem(self, message) -> str | None:
        updates = message.updates
        if not isinstance(updates, dict) or set(updates) != {"value"}:
            keys = sorted(map(str, updates)) if isinstance(updates, dict) else type(updates).__name__
            return f"a GUI update of {keys} (a browser sends a control's value only)"
        handles = getattr(self._gui, "_gui_input_handle_from_uuid", None)  # viser's uuid -> handle
        if handles is None:
            return None
        handle = handles.get(message.uuid)
        if handle is None or getattr(getattr(handle, "_impl", None), "removed", False):
            return f"a GUI update for no current control ({str(message.uuid)[:40]!r}: removed since, or never was)"
        if getattr(handle, "disabled", False):
            return f"a GUI update for a disabled control ({getattr(handle, 'label', '')!r})"
        return _value_problem(handle.value, updates["value"])

    def wrap(self, handler):
        """viser's connection handler with every message checked, and its failures one log line."""
        from viser import _messages

        async def guarded(connection):
            recv, greeted = connection.recv, False

            async def checked_recv(decode=None):
                """``connection.recv`` that drops (one log line each) what ``problem`` finds."""
                nonlocal greeted
                while True:
                    raw = await recv(decode)
                    why, message = self.problem(raw, greeted)
                    if why is None:
                        greeted = greeted or isinstance(message, _messages.ViewerCameraMessage)
                        return raw
                    refuse(connection, "websocket message", why)

            connection.recv = checked_recv
            try:
                await handler(connection)
            except Exception as exc:  # noqa: BLE001 - one connection's failure must not reach the log as a traceback
                refuse(connection, "websocket connection", f"closed on {type(exc).__name__}: {exc}")
            sent = getattr(getattr(connection, "protocol", None), "close_sent", None)  # our close frame
            if getattr(sent, "code", None) == 1009:
                refuse(connection, "websocket message", f"over {MAX_MESSAGE_BYTES} bytes (connection closed, 1009)")

        return guarded


def _value_problem(current, value) -> str | None:
    """Why ``value`` cannot be a control's value whose current one is ``current``, or None."""
    if isinstance(current, bool):
        ok = isinstance(value, bool)
    elif isinstance(current, int | float):
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    elif isinstance(current, str):
        ok = isinstance(value, str)
    elif isinstance(current, tuple):
        ok = isinstance(value, list | tuple) and len(value) == len(current)
    else:
        return None
    return None if ok else f"a GUI value of the wrong type ({type(value).__name__} for {type(current).__name__})"


@contextlib.contextmanager
def guarded_viser(policy_for_port, messages: MessageGuard | None = None) -> Iterator[None]:
    """While active, servers started through ``websockets.asyncio.server.serve`` get the guard.

    ``policy_for_port(port) -> AccessPolicy`` is asked once the port is known (viser moves to the
    next port when one is taken). ``messages`` checks the websocket messages (a new one by default).
    """
    original = websockets.asyncio.server.serve
    messages = messages or MessageGuard()

    class GuardedServe(original):  # type: ignore[misc, valid-type]
        def __init__(self, handler, host=None, port=None, **kwargs):
            kwargs["process_request"] = make_guard(policy_for_port(port), kwargs.get("process_request"))
            kwargs["max_size"] = MAX_MESSAGE_BYTES
            super().__init__(messages.wrap(handler), host, port, **kwargs)

    with _patch_lock:
        websockets.asyncio.server.serve = GuardedServe
        try:
            yield
        finally:
            websockets.asyncio.server.serve = original
