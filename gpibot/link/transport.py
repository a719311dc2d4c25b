"""Opening the byte stream to the robot: anything pyserial's `serial_for_url` can open.

Real ports (``/dev/ttyUSB0``, ``/dev/rfcomm0``, ``COM5``), pyserial's own URLs
(``socket://host:port``, ``loop://``, ``rfc2217://``, ``spy://``), and ``fakebot://``, our
in-process fake robot, which is registered through pyserial's `protocol_handler_packages`.
Every failure becomes a `GpibotError` that names the port.
"""

from __future__ import annotations

import errno
import os
import re
import socket
import sys
import urllib.parse

import serial

from gpibot.errors import GpibotError
from gpibot.link import ports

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
    # A device is locked while open (flock on POSIX; Windows' ports are exclusive anyway),
    # so a second program on the same port is refused instead of interleaving frames.
    device = {} if "://" in url else {"exclusive": True}
    try:
        port = serial.serial_for_url(url, baudrate=baud, timeout=timeout, write_timeout=1.0,
                                     do_not_open=True, **device)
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
        held = "://" not in url and _held(getattr(exc, "errno", None), str(exc), sys.platform)
        raise (PortHeldError if held else GpibotError)(open_failure(url, exc)) from None
    stream = getattr(port, "_socket", None)  # pyserial's socket:// handler keeps it there
    if isinstance(stream, socket.socket) and stream.family in (socket.AF_INET, socket.AF_INET6):
        # A command frame goes out at once, as on a serial line: without this, Nagle's rule
        # holds it back while the previous one is unacknowledged (up to a delayed ack).
        stream.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return port


class PortHeldError(GpibotError):
    """A port did not open because another program holds it."""


def open_failure(url: str, exc: BaseException, platform: str = sys.platform) -> str:
    """The one line that says why `url` did not open: the cause where it is known (a port
    name of another system, a port another program holds, a missing group membership),
    and for a device the ports there are (`gpibot link ports`)."""
    code = getattr(exc, "errno", None)
    reason = reason_of(code, str(exc))
    if "://" in url:
        return f"cannot open port {url!r}: {reason}"
    cause = _cause(url, code, str(exc), platform)
    return (f"cannot open port {url!r}: {cause or reason}; "
            f"{ports.summary(ports.list_serial_ports())} (gpibot link ports lists them)")


_COM_NAME = re.compile(r"(\\\\\.\\)?com\d+", re.IGNORECASE)
_HELD = {errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK}


def _held(code: int | None, text: str, platform: str) -> bool:
    """Whether an open failed because another program holds the port: the lock refused
    (POSIX), or access denied (Windows, where it means exactly that for a port)."""
    if platform == "win32":
        return "Access is denied" in text or "PermissionError" in text
    return code in _HELD


def _cause(url: str, code: int | None, text: str, platform: str) -> str | None:
    """What is known of why the device `url` did not open, from errno `code` or pyserial's
    `text` (on Windows pyserial gives the Windows error only as text), on `platform`."""
    windows, mac = platform == "win32", platform == "darwin"
    if not windows and _COM_NAME.fullmatch(url):
        where = ("/dev/cu.usbserial-XXXX, or /dev/cu.NAME for a Bluetooth port" if mac
                 else "/dev/ttyUSB0, /dev/ttyACM0, or /dev/rfcomm0 for Bluetooth")
        return f"{url} is a Windows port name; here a port is a path such as {where}"
    if windows and url.startswith("/dev/"):
        return ("a /dev path names a port on Linux or macOS; on Windows a port is COM3, COM5, "
                "... (Device Manager, Ports (COM & LPT))")
    if _held(code, text, platform):
        if windows:
            return ("another program holds the port: close the BASIC Stamp Editor's Debug "
                    "Terminal, or any other program using it")
        return ("another program holds the port (a terminal such as screen or minicom, or "
                "another gpibot): close it")
    if mac and url.startswith("/dev/tty."):
        return (f"{reason_of(code, text)}; on macOS open the call-out device "
                f"{url.replace('/dev/tty.', '/dev/cu.', 1)} instead")
    if code in (errno.EACCES, errno.EPERM) and platform.startswith("linux"):
        return ("permission denied: add yourself to the dialout group (sudo usermod -aG "
                "dialout $USER), then log out and in again")
    return None


def reason_of(code: int | None, text: str) -> str:
    """The system's words for errno `code`, else `text`."""
    return os.strerror(code) if isinstance(code, int) else text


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
