"""`gpibot link ports` lists the serial ports with what they look like, and a port that does
not open gets one line naming the cause and the ports there are."""

from __future__ import annotations

import errno
import json
import os

import pytest
import serial
from click.testing import CliRunner
from serial.tools import list_ports
from serial.tools.list_ports_common import ListPortInfo
from testkit import openpty

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.link import ports
from gpibot.link.transport import PortHeldError, open_failure, open_port


def _info(device: str, description: str = "n/a", hwid: str = "n/a", vid: int | None = None,
          pid: int | None = None, manufacturer: str | None = None,
          product: str | None = None) -> ListPortInfo:
    info = ListPortInfo(device)
    info.description, info.hwid, info.vid, info.pid = description, hwid, vid, pid
    info.manufacturer, info.product = manufacturer, product
    return info


SEEN = [  # what pyserial reports on Linux, Windows and macOS for these adapters
    _info("/dev/ttyUSB0", "USB Serial", "USB VID:PID=0403:6001 SER=A1", 0x0403, 0x6001,
          "Parallax Inc", "Parallax USB Serial"),
    _info("COM4", "USB Serial Port (COM4)", "USB VID:PID=0403:6001 SER=FT1", 0x0403, 0x6001,
          "FTDI", None),
    _info("/dev/rfcomm0", "n/a"),
    _info("COM7", "Standard Serial over Bluetooth link (COM7)",
          r"BTHENUM\{00001101-0000-1000-8000-00805F9B34FB}_LOCALMFG&0000\7&1"),
    _info("/dev/cu.eb500-SPPDev", "n/a"),
    _info("/dev/ttyACM0", "USB-Serial", "USB VID:PID=2341:0043", 0x2341, 0x0043),
    _info("/dev/ttyS0"),
]


def test_each_kind_of_port_is_told(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(list_ports, "comports", lambda: SEEN)
    found = {port.device: port for port in ports.list_serial_ports()}
    assert {d: p.kind for d, p in found.items()} == {
        "/dev/ttyUSB0": "parallax", "COM4": "ftdi", "/dev/rfcomm0": "bluetooth",
        "COM7": "bluetooth", "/dev/cu.eb500-SPPDev": "bluetooth", "/dev/ttyACM0": "usb",
        "/dev/ttyS0": "serial"}
    assert found["/dev/ttyUSB0"].usb_id == "0403:6001"
    assert found["/dev/ttyS0"].usb_id is None and found["/dev/ttyS0"].description == ""
    assert ports.summary([found["COM4"], found["/dev/ttyS0"]]) == \
        "ports here: COM4 (ftdi, USB Serial Port (COM4)), /dev/ttyS0"
    assert ports.summary([]) == "no serial port is present"


def test_the_command_lists_them_as_text_and_json(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(list_ports, "comports", lambda: SEEN)
    listed = CliRunner().invoke(cli, ["link", "ports", "--json"])
    assert listed.exit_code == 0, listed.output
    rows = json.loads(listed.output)
    assert [row["device"] for row in rows] == sorted(info.device for info in SEEN)
    parallax = next(row for row in rows if row["kind"] == "parallax")
    assert parallax["usb_id"] == "0403:6001" and parallax["manufacturer"] == "Parallax Inc"
    text = CliRunner().invoke(cli, ["link", "ports"])
    assert text.exit_code == 0
    lines = text.output.splitlines()
    assert lines[0].split() == ["device", "kind", "usb", "id", "description"]
    assert any(line.split()[:3] == ["/dev/ttyUSB0", "parallax", "0403:6001"] for line in lines)


def test_a_com_name_on_linux_or_macos_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(list_ports, "comports", lambda: SEEN[:1])
    with pytest.raises(GpibotError) as raised:
        open_port("COM3")
    message = str(raised.value)
    assert "\n" not in message
    assert message.startswith("cannot open port 'COM3': COM3 is a Windows port name; here a "
                              "port is a path such as /dev/ttyUSB0")
    assert message.endswith("ports here: /dev/ttyUSB0 (parallax, USB Serial) "
                            "(gpibot link ports lists them)")
    on_mac = open_failure("COM3", serial.SerialException(errno.ENOENT, "x"), "darwin")
    assert "/dev/cu.usbserial-XXXX" in on_mac


def test_a_missing_device_names_the_ports_there_are(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(list_ports, "comports", lambda: [])
    with pytest.raises(GpibotError, match=r"^cannot open port '/dev/ttyUSB9': No such file or "
                                          r"directory; no serial port is present \(gpibot"):
        open_port("/dev/ttyUSB9")


@pytest.mark.parametrize(("url", "exc", "platform", "cause"), [
    ("/dev/ttyUSB0", serial.SerialException("could not open port '/dev/ttyUSB0': "
                                            "FileNotFoundError(2, 'The system cannot find the "
                                            "path specified.', None, 3)"),
     "win32", "a /dev path names a port on Linux or macOS; on Windows a port is COM3"),
    ("COM3", serial.SerialException("could not open port 'COM3': PermissionError(13, 'Access "
                                    "is denied.', None, 5)"),
     "win32", "another program holds the port: close the BASIC Stamp Editor's Debug Terminal"),
    ("/dev/ttyUSB0", serial.SerialException(errno.EACCES, "could not open port"), "linux",
     "permission denied: add yourself to the dialout group"),
    ("/dev/ttyUSB0", serial.SerialException(errno.EBUSY, "could not open port"), "linux",
     "another program holds the port"),
    ("/dev/tty.usbserial-A1", serial.SerialException(errno.EBUSY, "could not open port"),
     "darwin", "another program holds the port"),
    ("/dev/tty.usbserial-A1", serial.SerialException(errno.ENXIO, "could not open port"),
     "darwin", f"{os.strerror(errno.ENXIO)}; on macOS open the call-out device "
               "/dev/cu.usbserial-A1 instead"),
    ("/dev/ttyUSB0", serial.SerialException(errno.EACCES, "could not open port"), "darwin",
     os.strerror(errno.EACCES)),
])
def test_each_known_cause_is_named(monkeypatch: pytest.MonkeyPatch, url: str,
                                   exc: Exception, platform: str, cause: str) -> None:
    monkeypatch.setattr(list_ports, "comports", lambda: [])
    message = open_failure(url, exc, platform)
    assert message.startswith(f"cannot open port {url!r}: {cause}")
    assert message.endswith("no serial port is present (gpibot link ports lists them)")


def test_a_network_url_lists_no_serial_ports() -> None:
    assert open_failure("socket://localhost:1", ConnectionRefusedError(
        errno.ECONNREFUSED, "refused")) == \
        f"cannot open port 'socket://localhost:1': {os.strerror(errno.ECONNREFUSED)}"


def test_a_port_held_by_another_program_is_refused_with_the_cause() -> None:
    master, slave = openpty()
    try:
        path = os.ttyname(slave)
        first = open_port(path)
        try:
            with pytest.raises(PortHeldError, match=rf"^cannot open port '{path}': another "
                                                    r"program holds the port \("):
                open_port(path)
        finally:
            first.close()
        open_port(path).close()  # free again once the first has closed it
    finally:
        os.close(slave)
        os.close(master)
