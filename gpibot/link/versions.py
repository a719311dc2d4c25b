"""Which firmware versions the host drives, and which of them store trims: the refusals,
by name, that `Link` and `SimLink` share (docs/protocol.md, section 7)."""

from __future__ import annotations

from gpibot.errors import GpibotError
from gpibot.link import protocol as p


def _named(version: int) -> str:
    known = p.KNOWN_VERSIONS.get(version)
    return f"({known})" if known else "(unknown to this host)"


def check_driven(port: str, version: int) -> int:
    """`version` if this host can drive it; else a GpibotError naming it."""
    if version not in p.DRIVEN_VERSIONS:
        driven = " and ".join(str(v) for v in p.DRIVEN_VERSIONS)
        raise GpibotError(f"{port}: firmware speaks protocol version {version} "
                          f"{_named(version)}; this host speaks versions {driven}: flash "
                          f"firmware/gpibot.bs2")
    return version


def check_trims(port: str, version: int | None) -> None:
    """A GpibotError naming the version unless the firmware has the TRIM frame."""
    if version is None:
        raise GpibotError(f"{port}: handshake first: the trims need the firmware's version")
    if version < p.TRIMS_SINCE:
        raise GpibotError(f"{port}: firmware speaks protocol version {version} "
                          f"{_named(version)}, which has no TRIM frame; flash "
                          f"firmware/gpibot.bs2 (version {p.VERSION}) to store trims, or set "
                          "TrimL/TrimR in it")


def trims_unanswered(port: str, timeout_s: float, asked: tuple[int | None, int | None],
                     held: p.Trims | None) -> GpibotError:
    """The error for a TRIM request that no matching T reply answered within `timeout_s`:
    `held` is the last T reply, if any came."""
    if held is None:
        return GpibotError(f"{port}: no trims reply within {timeout_s:g} s (the robot "
                           "stopped answering)")
    return GpibotError(f"{port}: asked to store trims {asked[0]:+d}/{asked[1]:+d}, but the "
                       f"robot's EEPROM reads back {held.trims[0]:+d}/{held.trims[1]:+d} "
                       f"after {timeout_s:g} s: the store did not land")
