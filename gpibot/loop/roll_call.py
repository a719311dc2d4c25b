"""The roll call of a group's start sequence: which port drives which tag.

In a lab the cables (or eb500s) and the printed tags of a class set get mixed up: the
config pairs ``robots[K-1].port`` with ``robots[K-1].marker_id``, but port K may drive the
robot wearing another robot's tag. Each controller would then drive one robot while
watching another. So, with every robot held still, each port in turn makes its robot turn
on the spot by a few degrees (`TURN_SPEED` of the servo map's top speed for `TURN_S`) and
back (as long the other way), then stop; the camera watches every tag meanwhile. Port K
passes if exactly tag K turned (or moved), no other tag did, and tag K ended where it
started. `verdicts` turns what each port moved into one line per fault, naming robot, port
and tags: a crossed pair or a longer cycle of crossed ports with the fix for each, a port
that moved no tag (the robot off, its servos unpowered, or out of view), a port that moved
two tags, a tag that did not turn back.

The code is shared: the session's start sequence (`gpibot.loop.session`) and
`gpibot doctor`'s roll-call step both call `roll_call`, then `verdicts`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gpibot.clock import Clock
from gpibot.control.servo_map import ServoMap, ServoMapConfig
from gpibot.errors import GpibotError
from gpibot.link.api import RobotLink
from gpibot.loop.safety import SafetyStopError
from gpibot.vision.pipeline import Measurement

TURN_SPEED = 0.4
"""Each wheel's speed in the turn, as a fraction of the servo map's top speed: about
70 deg/s on a Boe-Bot, slow enough to touch nothing."""
TURN_S = 0.2
"""How long the robot turns each way (s): about 12 degrees out, and back."""
TAIL_MIN_S = 0.25
"""After the stop, frames are watched at least this long (s): the camera's latency and the
servos' lag."""
TAIL_MAX_S = 0.6
"""... and at most this long, for the robot to be seen at rest again (s)."""
TURNED_RAD = math.radians(4.0)
"""A tag whose heading changed by more than this (rad) was moved by the port ..."""
MOVED_M = 0.01
"""... or whose position changed by more than this (m)."""
BACK_FRACTION = 0.5
"""The port's tag must end within this fraction of its largest turn of its heading before
the turn: each turn's length at the wheels is the Stamp's to round, to a loop (~25 ms), so
a robot ends a few degrees off; one that did not turn back ends about a whole turn off ..."""
BACK_M = 0.01
"""... and this of its position (m)."""
STILL_RAD = math.radians(1.0)
"""Consecutive frames closer than this in heading (rad), and than `STILL_M` in position,
show a tag at rest (a noisy webcam's headings jitter by about half of it)."""
STILL_M = 0.003
STILL_FRAMES = 3


class RollCallError(GpibotError):
    """The ports do not drive the robots the config pairs them with; one line per fault."""


@dataclass(frozen=True)
class PortMove:
    """What port `port` (0-based: ``robots[port].port``) moved: the robots (0-based, by the
    tag they wear) whose tag turned or moved during its turn (`moved`), and whether each
    ended where it started (`returned`, same order); the largest heading change of each
    (`turned_rad`)."""

    port: int
    moved: tuple[int, ...]
    returned: tuple[bool, ...]
    turned_rad: tuple[float, ...]


def _heading_change(a: float | None, b: float | None) -> float:
    if a is None or b is None:
        return 0.0
    return abs(math.remainder(b - a, math.tau))


def roll_call(links: Sequence[RobotLink], servos: Sequence[ServoMapConfig],
              next_frame: Callable[[], list[Measurement] | None], clock: Clock,
              lost_tracking_s: float) -> list[PortMove]:
    """Turn each port's robot on the spot and back, one port at a time, the others held
    still, watching every tag (module docstring); what each port moved, port 1 first.

    `links[k]` is port k+1 (handshaken, its robot stopped), `servos[k]` its robot's servo
    map; `next_frame()` tracks the next frame, every robot's tag in config order (None if
    none came; it also collects the links' acknowledgements). Raises `SafetyStopError` if
    a tag is not seen for `lost_tracking_s`."""
    n = len(links)
    last_seen = [clock()] * n

    def frame() -> list[Measurement] | None:
        ms = next_frame()
        now = clock()
        for k in range(n):
            m = None if ms is None else ms[k]
            if m is not None and m.found:
                last_seen[k] = now
            elif now - last_seen[k] > lost_tracking_s:
                raise SafetyStopError(f"lost robot {k + 1}'s tag during the roll call: "
                                      f"{m.reason if m is not None else 'no frames'}")
        return ms

    def rest() -> list[Measurement]:
        """A frame that finds every tag."""
        while True:
            ms = frame()
            if ms is not None and all(m.found for m in ms):
                return ms

    moves = []
    for port, (link, servo) in enumerate(zip(links, servos, strict=True)):
        start = rest()
        moves.append(_moved(port, start, _turn(link, ServoMap(servo), port, frame, clock)))
    return moves


def _turn(link: RobotLink, servo_map: ServoMap, port: int,
          frame: Callable[[], list[Measurement] | None], clock: Clock
          ) -> list[list[Measurement]]:
    """Turn port `port`'s robot on the spot and back, stop it, and watch it come to rest:
    the frames seen meanwhile, each every robot's measurements."""
    wheel = TURN_SPEED * servo_map.max_speed_rad_s
    seen: list[list[Measurement]] = []

    def watch(until: float) -> None:
        while clock() < until:
            ms = frame()
            if ms is not None:
                seen.append(ms)

    try:
        link.send(*servo_map.pulses(wheel, -wheel), ("roll call", port, 0))
        watch(clock() + TURN_S)
        link.send(*servo_map.pulses(-wheel, wheel), ("roll call", port, 1))
        watch(clock() + TURN_S)
    finally:
        link.stop()  # a lost tag, too, leaves no robot turning
    stopped, t_stop = len(seen), clock()
    while clock() < t_stop + TAIL_MAX_S and not (
            clock() >= t_stop + TAIL_MIN_S and _at_rest(seen[stopped:])):
        watch(clock() + 1e-3)
    return seen


def _at_rest(frames: list[list[Measurement]]) -> bool:
    """Whether the last `STILL_FRAMES` of `frames` show every tag at rest."""
    if len(frames) < STILL_FRAMES:
        return False
    last = frames[-STILL_FRAMES:]
    for k in range(len(last[0])):
        if not all(f[k].found for f in last):
            return False
        heading = [f[k].theta_rad for f in last]
        xy = np.array([f[k].xy_m for f in last], dtype=float)
        if np.hypot(*np.diff(xy, axis=0).T).max() > STILL_M or max(
                _heading_change(a, b) for a, b in itertools.pairwise(heading)) > STILL_RAD:
            return False
    return True


def _moved(port: int, start: list[Measurement], seen: list[list[Measurement]]) -> PortMove:
    """Which tags moved in `seen` from where `start` found them, and whether they ended
    there."""
    moved, returned, turned = [], [], []
    for k, m0 in enumerate(start):
        track = [f[k] for f in seen if f[k].found]
        assert m0.xy_m is not None
        turn = max((_heading_change(m0.theta_rad, m.theta_rad) for m in track), default=0.0)
        shift = max((math.dist(m0.xy_m, m.xy_m) for m in track
                     if m.xy_m is not None), default=0.0)
        if turn <= TURNED_RAD and shift <= MOVED_M:
            continue
        end = track[-1]
        assert end.xy_m is not None
        moved.append(k)
        turned.append(turn)
        back = _heading_change(m0.theta_rad, end.theta_rad)
        returned.append(back <= BACK_FRACTION * max(turn, TURNED_RAD)
                        and math.dist(m0.xy_m, end.xy_m) <= BACK_M)
    return PortMove(port, tuple(moved), tuple(returned), tuple(turned))


def verdicts(moves: Sequence[PortMove], marker_ids: Sequence[int],
             ports: Sequence[str]) -> list[str]:
    """One line per fault the roll call found, naming robot, port and tags, with the fix;
    empty if every port moved its own robot's tag, and only it, there and back.

    `marker_ids[k]` and `ports[k]` are ``robots[k]``'s (0-based, config order)."""
    def port(k: int) -> str:
        return f"robots[{k}].port ({ports[k]})"

    def tag(k: int) -> str:
        return f"marker {marker_ids[k]}"

    lines: list[str] = []
    drives: dict[int, int] = {}
    for m in moves:
        k = m.port
        if not m.moved:
            lines.append(f"robot {k + 1}: {port(k)} moved no tag (turned on the spot, no tag "
                         f"turned): robot {k + 1} ({tag(k)}) is off, its servos are unpowered "
                         "(the Boe-Bot's switch at 2), or the port drives a robot the camera "
                         "cannot see")
        elif len(m.moved) > 1:
            which = ", ".join(f"{tag(j)} (robot {j + 1})" for j in m.moved)
            lines.append(f"robot {k + 1}: {port(k)} moved {len(m.moved)} tags, {which}: "
                         "robots touching each other, or tags on the wrong robots; part "
                         "them, and check that each robot wears one tag")
        elif m.moved[0] != k:
            drives[k] = m.moved[0]
        elif not m.returned[0]:
            lines.append(f"robot {k + 1}: {port(k)} turned its tag ({tag(k)}) "
                         f"{math.degrees(m.turned_rad[0]):.0f} deg, but it did not turn back "
                         "to where it was: a wheel slipping or one servo not driving; check "
                         "the wheels and the servos (gpibot calibrate servos)")
    lines += _crossed(drives, port, tag)
    return lines


def _crossed(drives: dict[int, int], port: Callable[[int], str],
             tag: Callable[[int], str]) -> list[str]:
    """The lines for ports that each moved one tag, another robot's (`drives`: port k moved
    robot j's tag): a pair swapped, a longer cycle, or a chain ending at a port that moved
    no tag or two."""
    lines = []
    done: set[int] = set()
    for first in sorted(drives):
        if first in done:
            continue
        chain = [first]
        while (nxt := drives.get(chain[-1], first)) != first and nxt not in chain \
                and nxt not in done:
            chain.append(nxt)
        done.update(chain)
        cycle = drives.get(chain[-1]) == first
        said = ", ".join(f"{port(k)} moved {tag(drives[k])} (configured for robot "
                         f"{drives[k] + 1})" for k in chain if k in drives)
        if cycle and len(chain) == 2:
            a, b = chain
            lines.append(f"robots {a + 1} and {b + 1}: {said}: robots[{a}].port and "
                         f"robots[{b}].port are crossed, or their marker_id: swap them")
        elif cycle:
            moves = ", ".join(f"robots[{drives[k]}].port to robots[{k}].port's value"
                              for k in chain)
            who = ", ".join(str(k + 1) for k in chain)
            lines.append(f"robots {who}: {said}: their ports are crossed in a cycle: set "
                         f"{moves} (or give each robot the marker_id its port moved)")
        else:
            for k in chain:
                if k in drives:
                    j = drives[k]
                    lines.append(f"robot {k + 1}: {port(k)} moved {tag(j)} (configured for "
                                 f"robot {j + 1}), not its own {tag(k)}: it belongs to "
                                 f"robot {j + 1} (robots[{j}].port), or robot {k + 1} wears "
                                 "the wrong tag")
    return lines


def check_roll_call(moves: Sequence[PortMove], marker_ids: Sequence[int],
                    ports: Sequence[str]) -> None:
    """Raise `RollCallError` with `verdicts`' lines, one a line, if there are any."""
    lines = verdicts(moves, marker_ids, ports)
    if lines:
        raise RollCallError("the roll call found ports that do not drive their robots:\n"
                            + "\n".join(lines))
