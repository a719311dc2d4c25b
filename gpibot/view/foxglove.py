"""`gpibot run --foxglove [HOST:]PORT`: the session log's channels, live, to Foxglove.

The Foxglove SDK (`foxglove-sdk`, the optional extra ``gpibot[foxglove]``) serves the
Foxglove WebSocket protocol; Foxglove's app connects to ``ws://HOST:PORT``. Every channel of
the MCAP log (`gpibot.log.schemas.session_schemas`: a group's ``/robots/K/...`` topics and
``/group/safety`` with N robots, the one robot's topics otherwise) is advertised with the
same topic, JSON schema and encoding, and gets every message the log writes, the same
bytes, from the log's writer thread (`SessionWriter.tee`): what Foxglove shows live is
what the log holds afterwards.

Guarded: the SDK (0.30) cannot inspect or refuse a WebSocket handshake, so it listens on a
loopback port of its own and (HOST, PORT) is a `Gate` in front of it. The gate reads each
handshake under a deadline and caps connections as the view's does; a handshake whose
``Origin`` is a web page outside `origins` (the Foxglove app's, by default), or whose Host
is not this loopback server's name (DNS rebinding), is refused with 403; a client without
an Origin (the desktop app, a script), or on loopback with this server's own address as
its Origin, is let through. An accepted one is relayed to the SDK
byte for byte. The SDK's own port still takes any local client that finds it.
"""

from __future__ import annotations

import contextlib
import json
import selectors
import socket
import threading
from collections.abc import Iterable
from http.client import HTTPMessage, parse_headers
from io import BytesIO
from typing import Any

from gpibot.log.schemas import session_schemas
from gpibot.view.gate import Gate, http_reply
from gpibot.view.server import ViewError, is_loopback, loopback_hosts

FOXGLOVE_ORIGINS = ("https://app.foxglove.dev",)
"""Web pages allowed to connect by default: the Foxglove app."""
MAX_CLIENTS = 8
"""Foxglove clients served at once; more are answered 503."""
RELAY_TIMEOUT_S = 10.0
"""A client that takes nothing for this long while data waits is dropped, s."""


class FoxgloveStream:
    """A Foxglove WebSocket server on (host, port) carrying the channels of a session log
    with `robots` robots, taking browser connections only from `origins`."""

    def __init__(self, host: str, port: int, origins: Iterable[str] = FOXGLOVE_ORIGINS,
                 robots: int = 1) -> None:
        try:
            import foxglove
        except ImportError:
            raise ViewError("--foxglove needs the Foxglove SDK: pip install 'gpibot[foxglove]' "
                            "(or pip install foxglove-sdk)") from None
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            listener = socket.create_server((host, port), family=family, backlog=64)
        except OSError as exc:
            raise ViewError(f"--foxglove {host}:{port}: cannot listen: {exc.strerror or exc}"
                            ) from None
        self._context = foxglove.Context()
        try:
            self.server: Any = foxglove.start_server(name="gpibot", host="127.0.0.1", port=0,
                                                     context=self._context)
        except Exception as exc:  # the SDK reports its errors as RuntimeError
            listener.close()
            raise ViewError(f"--foxglove: cannot start the Foxglove server: {exc}") from None
        self.host = host
        self.port = int(listener.getsockname()[1])
        self.origins = frozenset(o.rstrip("/") for o in origins)
        self._hosts = None if not is_loopback(host) else loopback_hosts(host, self.port)
        self._inner = ("127.0.0.1", int(self.server.port))
        self._closing = threading.Event()
        self._relays: set[socket.socket] = set()
        self._relays_lock = threading.Lock()
        self._channels = {
            topic: foxglove.Channel(topic, schema=foxglove.Schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()),
                message_encoding="json", context=self._context)
            for topic, schema in session_schemas(robots).items()}
        self.gate = Gate(listener, self._handle, workers=MAX_CLIENTS, pending=64,
                         socket_timeout_s=RELAY_TIMEOUT_S, name="gpibot-foxglove")
        self.gate.start()

    @property
    def url(self) -> str:
        """Where Foxglove connects (ws://HOST:PORT)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def tee(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """One log message (`SessionWriter.tee`): JSON bytes at epoch time (ns)."""
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(data, log_time=log_time_ns)

    def close(self) -> None:
        """Stop serving: the gate, every relayed connection, the SDK's server."""
        self._closing.set()
        self.gate.close()
        with self._relays_lock:
            for sock in self._relays:
                with contextlib.suppress(OSError):
                    sock.shutdown(socket.SHUT_RDWR)
        self.server.stop()

    def refusal(self, headers: HTTPMessage) -> str | None:
        """Why a handshake with these headers is refused, or None to let it through."""
        host = headers.get("Host")
        if self._hosts is not None and host not in self._hosts:
            return "unexpected Host header"
        origin = headers.get("Origin")
        # On loopback, with the Host checked, an Origin naming this server is a client
        # (websocket-client sends one), not a web page: nothing here serves one.
        own = self._hosts is not None and origin == f"http://{host}"
        if origin is not None and not own and origin.rstrip("/") not in self.origins:
            return (f"Origin {origin[:100]} is not allowed (allowed: "
                    f"{', '.join(sorted(self.origins)) or 'none'})")
        return None

    def _handle(self, sock: socket.socket, address: tuple[str, int], request: bytes) -> None:
        """Check the handshake the gate read; relay it and what follows to the SDK."""
        head = request.partition(b"\r\n\r\n")[0]
        try:
            headers = parse_headers(BytesIO(head.partition(b"\r\n")[2] + b"\r\n\r\n"))
        except Exception:  # any header the standard library cannot parse
            sock.sendall(http_reply(400, "Bad Request", "malformed request head"))
            return
        why = self.refusal(headers)
        if why is not None:
            sock.sendall(http_reply(403, "Forbidden", why))
            return
        with socket.create_connection(self._inner, timeout=RELAY_TIMEOUT_S) as inner:
            inner.sendall(request)
            self._relay(sock, inner)

    def _relay(self, outer: socket.socket, inner: socket.socket) -> None:
        """Copy bytes both ways until either side closes, or the stream closes."""
        with self._relays_lock:
            self._relays.update((outer, inner))
        peer = {outer: inner, inner: outer}
        try:
            with selectors.DefaultSelector() as sel:
                for s in peer:
                    sel.register(s, selectors.EVENT_READ)
                while not self._closing.is_set():
                    for key, _ in sel.select(0.5):
                        src: socket.socket = key.fileobj  # type: ignore[assignment]
                        data = src.recv(65536)
                        if not data:
                            return
                        peer[src].sendall(data)
        finally:
            with self._relays_lock:
                self._relays.difference_update((outer, inner))
