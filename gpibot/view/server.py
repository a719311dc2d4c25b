"""The view's HTTP server: the page, its push channel and the JSON endpoints.

=========================  =========================================================
``GET /``                  the page (``static/``; nothing is fetched from elsewhere)
``GET /api/state``         the newest frame's figures and the session's state (JSON)
``GET /api/scene``         image size, floor grid and arena (px polylines)
``GET /api/events``        Server-Sent Events: state, plot points, overlay, JPEG
``GET /api/frame.jpg``     the newest JPEG; in a replay ``?frame=N``, frame N's
``GET /api/timeline``      a replay's every plot point (404 outside a replay)
``POST /api/stop``         Stop, as Ctrl-C; refused (403) from another origin; 409 when
                           there is nothing to stop (camera setup, a replay)
=========================  =========================================================

A server given a `Flash` (`gpibot camera latency`) also serves its page, ``/flash.html``,
and its endpoints (`FLASH_PAGES`, `FLASH_GETS`, `FLASH_POSTS`; `gpibot.view.flash`).

Security: loopback by default (`parse_address`). No endpoint takes a path: the page's files
are a fixed table. On loopback, requests whose Host is not this server's loopback name are
refused (a DNS-rebinding page would otherwise reach it). In public mode every request must
carry the random key printed in the URL (``?key=...``), or the cookie the page is given
with it: a rebinding page, or anyone on the network who has not been given the URL, has
neither. A POST whose Origin is not this server is refused. Every answer forbids framing
and scripts from elsewhere (`SECURITY_HEADERS`). Unknown paths get 404, other methods
405, bad parameters 400; the handler never prints a traceback.

Connections are taken by a `Gate`: request heads are read under a whole-request deadline,
connections and handler threads are capped, and the Stop is answered on the gate's own
thread, so it gets through a flood.
"""

from __future__ import annotations

import contextlib
import hmac
import io
import json
import secrets
import socket
import urllib.parse
from http import HTTPStatus
from http.cookies import CookieError, SimpleCookie
from http.server import BaseHTTPRequestHandler
from importlib import resources
from typing import Any, Protocol

from gpibot import addresses
from gpibot.addresses import AddressError, is_loopback
from gpibot.view.gate import MAX_BODY, Gate
from gpibot.view.hub import ViewHub

PAGES = {"/": ("index.html", "text/html; charset=utf-8"),
         "/index.html": ("index.html", "text/html; charset=utf-8"),
         "/view.js": ("view.js", "text/javascript; charset=utf-8"),
         "/view.css": ("view.css", "text/css; charset=utf-8")}
GETS = {"/api/state", "/api/scene", "/api/events", "/api/frame.jpg", "/api/timeline"}
POSTS = {"/api/stop"}
FLASH_PAGES = {"/flash.html": ("flash.html", "text/html; charset=utf-8"),
               "/flash.js": ("flash.js", "text/javascript; charset=utf-8"),
               "/flash.css": ("flash.css", "text/css; charset=utf-8")}
FLASH_GETS = {"/api/flash/clock"}
FLASH_POSTS = {"/api/flash/start", "/api/flash/painted"}
SECURITY_HEADERS = {
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self'; "
                               "img-src 'self' blob:; connect-src 'self'; "
                               "frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}
"""Sent with every answer: the page is never framed and runs its own script only."""

SOCKET_TIMEOUT_S = 10.0
"""A browser that takes nothing for this long is dropped (its thread ends), s."""


ViewError = AddressError
"""A --view or --foxglove address that cannot be used."""


class Replay(Protocol):
    """What `gpibot replay --view` serves besides the hub."""

    def timeline(self) -> dict[str, Any]:
        """Every plot point of the session, and its time span (JSON-ready)."""

    def jpeg(self, frame: int) -> bytes | None:
        """Frame `frame`'s stored image (JPEG), or None."""


class Flash(Protocol):
    """What `gpibot camera latency` serves: the flashing page's endpoints."""

    def get(self, path: str) -> dict[str, Any]:
        """The answer to ``GET path`` (one of `FLASH_GETS`)."""

    def post(self, path: str, body: bytes) -> dict[str, Any]:
        """The answer to ``POST path`` (one of `FLASH_POSTS`); `ValueError` for a bad body."""


def parse_address(text: str, *, public: bool, flag: str = "--view") -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port) for `flag` (`gpibot.addresses.parse_address`)."""
    return addresses.parse_address(text, public=public, flag=flag)


def loopback_hosts(host: str, port: int) -> set[str]:
    """The Host header values that name a loopback server on (host, port): a page whose
    name an attacker made resolve to 127.0.0.1 (DNS rebinding) sends another one."""
    names = {host, "localhost", "127.0.0.1", "[::1]"}
    return {f"{n}:{port}" for n in names} | {f"[{host}]:{port}"}


class ViewServer:
    """Serves `hub` (and `replay`, and the flashing page of `flash`, if given) on (host, port)
    from its own threads.

    Public (not loopback) servers require `key` (random unless given) in every request."""

    def __init__(self, hub: ViewHub, host: str, port: int, replay: Replay | None = None, *,
                 key: str | None = None, flash: Flash | None = None) -> None:
        self.hub, self.replay, self.flash = hub, replay, flash
        self.pages = PAGES if flash is None else {**PAGES, **FLASH_PAGES}
        self.gets = GETS if flash is None else GETS | FLASH_GETS
        self.posts = POSTS if flash is None else POSTS | FLASH_POSTS
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            listener = socket.create_server((host, port), family=family, backlog=128)
        except OSError as exc:
            raise ViewError(f"--view {host}:{port}: cannot listen: {exc.strerror or exc}"
                            ) from None
        self.host = host
        self.port = listener.getsockname()[1]
        self.public = not is_loopback(host)
        self.key = (key or secrets.token_urlsafe(16)) if self.public else None
        self.cookie = f"gpibot_view_{self.port}"
        self.closing = False
        self.gate = Gate(listener, self._handle, urgent=_is_stop, name="gpibot-http",
                         socket_timeout_s=SOCKET_TIMEOUT_S)

    @property
    def url(self) -> str:
        """Where the page is (http://HOST:PORT/, with ``?key=...`` when public)."""
        return self.url_of("")

    def url_of(self, page: str) -> str:
        """Where `page` (a name in the page table, e.g. ``flash.html``) is, as `url`."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/{page}" + (f"?key={self.key}" if self.key else "")

    def start(self) -> None:
        """Start the hub's thread and serving."""
        self.hub.start()
        self.gate.start()

    def close(self) -> None:
        """Stop serving and the hub's thread; browsers' streams end."""
        self.closing = True
        self.hub.close()
        self.gate.close()

    def allowed_hosts(self) -> set[str] | None:
        """Host header values accepted; None when public (the key guards it instead)."""
        return None if self.public else loopback_hosts(self.host, self.port)

    def _handle(self, sock: socket.socket, address: tuple[str, int], request: bytes) -> None:
        _Handler(sock, address, self, request)


def _is_stop(request: bytes) -> bool:
    """Whether a request is the Stop (answered at once, ahead of every other request)."""
    return request.startswith(b"POST /api/stop ")


class _Handler(BaseHTTPRequestHandler):
    """Answers the one request the gate has read (`request`: its head and body); the
    connection closes after it."""

    server: ViewServer  # type: ignore[assignment]
    protocol_version = "HTTP/1.1"
    server_version = "gpibot-view"
    sys_version = ""

    def __init__(self, sock: socket.socket, address: tuple[str, int], server: ViewServer,
                 request: bytes) -> None:
        self._request_bytes = request
        super().__init__(sock, address, server)  # type: ignore[arg-type]

    def setup(self) -> None:
        self.connection = self.request
        self.rfile = io.BytesIO(self._request_bytes)
        self.wfile = self.connection.makefile("wb")

    def handle(self) -> None:
        self.handle_one_request()

    def finish(self) -> None:
        with contextlib.suppress(OSError):
            self.wfile.close()

    def end_headers(self) -> None:
        for k, v in SECURITY_HEADERS.items():
            self.send_header(k, v)
        self.send_header("Connection", "close")
        self.close_connection = True
        super().end_headers()

    def log_message(self, format: str, *args: Any) -> None:
        """Quiet: the terminal belongs to the run's own messages."""

    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        """The standard library's answers to requests it cannot parse, as 4xx: an unknown
        method is one this server does not allow, an unknown HTTP version a bad request."""
        mapped: dict[int, int] = {HTTPStatus.NOT_IMPLEMENTED: HTTPStatus.METHOD_NOT_ALLOWED,
                                  HTTPStatus.HTTP_VERSION_NOT_SUPPORTED: HTTPStatus.BAD_REQUEST}
        code = mapped.get(code, code)
        super().send_error(code, message, explain)

    # ---- dispatch ----------------------------------------------------------------------

    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_HEAD(self) -> None:
        self._dispatch("HEAD")

    def do_POST(self) -> None:
        self._dispatch("POST")

    def do_PUT(self) -> None:
        self._dispatch("PUT")

    def do_DELETE(self) -> None:
        self._dispatch("DELETE")

    def do_PATCH(self) -> None:
        self._dispatch("PATCH")

    def do_OPTIONS(self) -> None:
        self._dispatch("OPTIONS")

    def _dispatch(self, method: str) -> None:
        try:
            url = urllib.parse.urlsplit(self.path)
            path = url.path
            view = self.server
            known_get = path in view.pages or path in view.gets
            if not known_get and path not in view.posts:
                self._error(HTTPStatus.NOT_FOUND, f"no such page: {path[:80]}")
                return
            allowed = "GET, HEAD" if known_get else "POST"
            if method not in allowed.split(", "):
                self._error(HTTPStatus.METHOD_NOT_ALLOWED, f"{path} takes {allowed}",
                            {"Allow": allowed})
                return
            hosts = self.server.allowed_hosts()
            if hosts is not None and self.headers.get("Host") not in hosts:
                self._error(HTTPStatus.FORBIDDEN, "unexpected Host header")
                return
            query = urllib.parse.parse_qs(url.query, keep_blank_values=True)
            if not self._keyed(query):
                self._error(HTTPStatus.FORBIDDEN, "this view is public: open the address it "
                                                  "printed, with its ?key=")
                return
            if method == "POST":
                self._post(path)
            else:
                self._get(path, query, method == "HEAD")
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True
        except Exception as exc:  # an answer, not a traceback, whatever went wrong
            with contextlib.suppress(OSError):
                self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"{type(exc).__name__}: {exc}")

    def _keyed(self, query: dict[str, list[str]]) -> bool:
        """Whether the request carries the public server's key (always, on loopback)."""
        key = self.server.key
        if key is None:
            return True
        given = query.get("key", [""])[0]
        try:
            cookie = SimpleCookie(self.headers.get("Cookie", ""))
        except CookieError:
            cookie = SimpleCookie()
        morsel = cookie.get(self.server.cookie)
        return any(hmac.compare_digest(text.encode(), key.encode())
                   for text in (given, morsel.value if morsel else ""))

    # ---- answers -----------------------------------------------------------------------

    def _send(self, status: HTTPStatus, body: bytes, content_type: str,
              headers: dict[str, str] | None = None, head: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def _json(self, data: Any, status: HTTPStatus = HTTPStatus.OK, head: bool = False) -> None:
        body = json.dumps(data, allow_nan=False, default=_plain).encode()
        self._send(status, body, "application/json", head=head)

    def _error(self, status: HTTPStatus, message: str,
               headers: dict[str, str] | None = None) -> None:
        body = json.dumps({"error": message, "status": int(status)}).encode()
        self._send(status, body, "application/json", headers)

    def _get(self, path: str, query: dict[str, list[str]], head: bool) -> None:
        view = self.server
        if path in view.pages:
            name, kind = view.pages[path]
            data = resources.files("gpibot.view").joinpath("static").joinpath(name).read_bytes()
            cookie = {} if view.key is None else {
                "Set-Cookie": f"{view.cookie}={view.key}; Path=/; HttpOnly; SameSite=Strict"}
            self._send(HTTPStatus.OK, data, kind, cookie, head=head)
        elif path == "/api/state":
            self._json(view.hub.state(), head=head)
        elif path == "/api/scene":
            self._json(view.hub.scene, head=head)
        elif path == "/api/timeline":
            if view.replay is None:
                self._error(HTTPStatus.NOT_FOUND, "a timeline is served by `gpibot replay "
                                                  "LOG --view` only")
                return
            self._json(view.replay.timeline(), head=head)
        elif path == "/api/frame.jpg":
            self._frame(query, head)
        elif path in FLASH_GETS and view.flash is not None:
            self._json(view.flash.get(path), head=head)
        else:
            self._events(head)

    def _frame(self, query: dict[str, list[str]], head: bool) -> None:
        view = self.server
        jpeg = view.hub.jpeg
        if "frame" in query:
            text = query["frame"][0]
            if view.replay is None or not text.isdigit() or len(text) > 12:
                self._error(HTTPStatus.BAD_REQUEST, "frame=N (a frame number) is for a "
                                                    "replay with stored video")
                return
            jpeg = view.replay.jpeg(int(text))
        if jpeg is None:
            self._error(HTTPStatus.NOT_FOUND, "no image (yet)")
            return
        self._send(HTTPStatus.OK, jpeg, "image/jpeg", head=head)

    def _events(self, head: bool) -> None:
        hub = self.server.hub
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.flush()
        if head:
            return
        client = hub.open_client()
        try:
            version, marks = -1, (0, 0, 0)
            while not self.server.closing:
                newest = hub.wait(version, 1.0, push=True)
                if newest == version:
                    self.wfile.write(b": idle\n\n")  # finds a browser that went away
                    self.wfile.flush()
                    continue
                version = newest
                msg, *new_marks = hub.message(*marks)
                marks = (new_marks[0], new_marks[1], new_marks[2])
                data = json.dumps(msg, allow_nan=False, default=_plain, separators=(",", ":"))
                self.wfile.write(b"data: " + data.encode() + b"\n\n")
                self.wfile.flush()
                hub.delivered(client, version)
        finally:
            hub.close_client(client)

    def _post(self, path: str) -> None:
        length_text = self.headers.get("Content-Length", "0")
        if not length_text.isdigit() or int(length_text) > MAX_BODY:
            self._error(HTTPStatus.BAD_REQUEST if not length_text.isdigit()
                        else HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                        f"Content-Length must be 0..{MAX_BODY}")
            return
        body = self.rfile.read(int(length_text))
        if not self._same_origin():
            self._error(HTTPStatus.FORBIDDEN, "cross-origin request refused")
            return
        if path in FLASH_POSTS and self.server.flash is not None:
            try:
                self._json(self.server.flash.post(path, body))
            except ValueError as exc:
                self._error(HTTPStatus.BAD_REQUEST, str(exc))
            return
        hub = self.server.hub
        if hub.on_stop is None:
            self._error(HTTPStatus.CONFLICT, f"nothing to stop: this is a {hub.mode} view, "
                                             "which drives no robot; Ctrl-C ends it")
            return
        hub.request_stop()
        self._json({"stopping": True})

    def _same_origin(self) -> bool:
        """No Origin (not a browser), or the Origin is this server as the browser named it;
        and not a request the browser marked cross-site."""
        if self.headers.get("Sec-Fetch-Site", "same-origin") not in ("same-origin", "none"):
            return False
        origin = self.headers.get("Origin")
        return origin is None or origin == f"http://{self.headers.get('Host', '')}"


def _plain(value: Any) -> Any:
    """JSON for numpy scalars and tuples of them."""
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON")
