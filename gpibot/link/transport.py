"""Opening the byte stream to the robot: anything pyserial's `serial_for_url` can open.

Real ports (``/dev/ttyUSB0``, ``/dev/rfcomm0``, ``COM5``), pyserial's own URLs
(``socket://host:port``, ``loop://``, ``rfc2217://``, ``spy://``), and ``fakebot://``, our
in-process fake robot, which is registered through pyserial's `protocol_handler_packages`.
Every failure becomes a `GpibotError` that names the port.
"""

from __future__ import annotations

import os
import urllib.parse

import serial

from gpibot.errors import GpibotError

HANDLER_PACKAGE = "gpibot.link.handlers"


def register_handlers() -> None:
    """Let `serial.serial_for_url` open ``fakebot://`` URLs (idempotent)."""
    if HANDLER_PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(HANDLER_PACKAGE)


def open_port(url: str, baud: int = 9600, *, timeout: float | None = 0.002,
              dtr: bool = False) -> serial.SerialBase:
    """Open `url` at `baud`, 8N1, with read timeout `timeout` (s).

    DTR and RTS are set to `dtr` before the port opens: on the Stamp's programming port
    DTR is wired to reset, and pyserial would otherwise raise it on open.
    """
    if not isinstance(url, str) or not url.strip():
        raise GpibotError(f"port {url!r}: expected a device path or a URL such as "
                          "/dev/ttyUSB0, /dev/rfcomm0, COM5, socket://host:port or fakebot://")
    _check_network_url(url)
    register_handlers()
    try:
        port = serial.serial_for_url(url, baudrate=baud, timeout=timeout, write_timeout=1.0,
                                     do_not_open=True)
    except ValueError as exc:
        scheme = url.split("://", 1)[0]
        raise GpibotError(f"port {url!r}: unknown URL scheme {scheme!r} ({exc}); use a device "
                          "path, socket://, loop://, rfc2217:// or fakebot://") from None
    except serial.SerialException as exc:
        raise GpibotError(f"port {url!r}: {exc}") from None
    port.dtr = dtr
    port.rts = dtr
    try:
        port.open()
    except (serial.SerialException, OSError, ValueError) as exc:
        code = getattr(exc, "errno", None)
        reason = os.strerror(code) if isinstance(code, int) else str(exc)
        raise GpibotError(f"cannot open port {url!r}: {reason}") from None
    return port


def _check_network_url(url: str) -> None:
    """pyserial's socket:// and rfc2217:// need host:port; without them its own message is
    an unrelated comparison error, so say what is missing here."""
    scheme, sep, _ = url.partition("://")
    if not sep or scheme.lower() not in ("socket", "rfc2217"):
        return
    parts = urllib.parse.urlsplit(url)
    try:
        port = parts.port
    except ValueError as exc:
        raise GpibotError(f"port {url!r}: {exc}; expected {scheme}://HOST:PORT") from None
    if not parts.hostname or port is None or port == 0:
        raise GpibotError(f"port {url!r}: {scheme}:// needs a host and a port number 1..65535, "
                          f"as in {scheme}://HOST:PORT")
