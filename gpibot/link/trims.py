"""Servo trims stored in the robot's EEPROM (protocol version 3's TRIM frame): store or
read them over a port, and read them from a calibration fragment."""

from __future__ import annotations

from pathlib import Path

from gpibot.config import ConfigError, build, load_yaml
from gpibot.errors import GpibotError
from gpibot.link import protocol as p
from gpibot.link.core import LinkConfig
from gpibot.link.link import Link


def store_trims(port: str, left: int | None, right: int | None, *,
                baud: int = p.BAUD) -> p.Trims:
    """Open `port`, handshake, store the trims (both None: read them), close; the stop
    pulses the robot reports. GpibotError names a firmware without the TRIM frame."""
    try:
        config = build(LinkConfig, {"url": port, "baud": baud}, "link trim")
    except ConfigError as exc:
        raise GpibotError(str(exc)) from None
    with Link.open(port, config) as link:
        link.handshake()
        return link.store_trims(left, right)


def trims_from_file(path: Path) -> tuple[int, int]:
    """The (left, right) trims a calibration fragment names (`link.trims`). GpibotError
    naming the file and the key when it cannot be read or holds no valid trims."""
    link = load_yaml(path).get("link")
    trims = link.get("trims") if isinstance(link, dict) else None
    if trims is None:
        raise GpibotError(f"{path}: no link.trims (a fragment from gpibot calibrate servos "
                          "--out FILE has them)")
    if not isinstance(trims, list) or len(trims) != 2 or not all(
            isinstance(t, int) and not isinstance(t, bool) and abs(t) <= p.TRIM_MAX
            for t in trims):
        raise GpibotError(f"{path}: link.trims: expected [left, right], whole PULSOUT units "
                          f"in -{p.TRIM_MAX}..{p.TRIM_MAX}, got {trims!r}")
    return trims[0], trims[1]
