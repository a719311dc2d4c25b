"""Which firmware versions the host drives, and which of them store trims: the refusals,
by name, that `Link` and `SimLink` share (docs/protocol.md, section 7)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from gpibot.errors import GpibotError
from gpibot.link import protocol as p

if TYPE_CHECKING:
    from gpibot.link.api import RobotLink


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


def ensure_trims(link: RobotLink, port: str, version: int, trims: tuple[int, ...]) -> None:
    """Make the robot hold `trims` (`LinkConfig.trims`: the ones the servo tables assume),
    after the handshake. The firmware writes only a byte that changed, so when they are
    already stored this costs one TRIM exchange and no EEPROM wear; after a reflash (which
    writes TrimL/TrimR back) it stores them again. Nothing to do for empty `trims`."""
    if not trims:
        return
    if len(trims) != 2 or any(abs(t) > p.TRIM_MAX for t in trims):
        raise GpibotError(f"link.trims: expected [left, right] in -{p.TRIM_MAX}..{p.TRIM_MAX} "
                          f"PULSOUT units, got {list(trims)}")
    if version < p.TRIMS_SINCE:
        if tuple(trims) == (0, 0):
            return  # the tables assume no trim: the firmware's TrimL/TrimR must be 0 too
        check_trims(port, version)
    link.store_trims(trims[0], trims[1])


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
