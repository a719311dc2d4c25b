"""The rules that stop the robot while the loop runs, checked between frames: the link gone
or silent for `lost_link_s`, the camera failed, the log unwritable. Each raises
`SafetyStopError`; the loop then stops the robot (a group's robot alone, for its own link:
`gpibot.loop.session`) and closes the link and the log (see
`gpibot.loop.session`)."""

from __future__ import annotations

import math

from gpibot.errors import GpibotError
from gpibot.link.api import RobotLink


class SafetyStopError(GpibotError):
    """The loop stopped the robot because something went wrong (lost tracking, link...)."""


class SafetyWatch:
    """Remembers when the link was last heard and since when it has been gone.

    lost_link_s: how long (s) the port may be gone, or nothing acknowledged, before a stop.
    """

    def __init__(self, lost_link_s: float) -> None:
        self.lost_link_s = lost_link_s
        self.last_ack = -math.inf
        self._down_since: float | None = None

    def heard(self, t: float) -> None:
        """The robot acknowledged something at session time `t` (s)."""
        self.last_ack = max(self.last_ack, t)

    def check(self, now: float, link: RobotLink, camera_error: BaseException | None = None,
              log_error: str | None = None) -> None:
        """Raise `SafetyStopError` if, at session time `now` (s), the link has been gone or
        silent too long, the camera failed (`camera_error`) or the log did (`log_error`:
        `check_sources`)."""
        limit = self.lost_link_s
        if link.connected:
            self._down_since = None
        elif self._down_since is None:
            self._down_since = now
        if self._down_since is not None and now - self._down_since > limit:
            raise SafetyStopError(f"lost link: the port has been gone for "
                                  f"{now - self._down_since:.2f} s (limit {limit:g} s; "
                                  f"{link.error or 'no error reported'})")
        if now - self.last_ack > limit:
            raise SafetyStopError(f"lost link: nothing acknowledged for "
                                  f"{now - self.last_ack:.2f} s (limit {limit:g} s)")
        check_sources(camera_error, log_error)


def check_sources(camera_error: BaseException | None, log_error: str | None) -> None:
    """Raise `SafetyStopError` if the camera failed (`camera_error`) or the log did
    (`log_error`): either stops every robot."""
    if camera_error is not None:
        raise SafetyStopError(f"camera failed: {camera_error}")
    if log_error:
        raise SafetyStopError(f"cannot keep the log: {log_error}")
