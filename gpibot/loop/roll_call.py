"""The roll call of a group's start sequence: which port drives which tag.

In a lab the cables (or eb500s) and the printed tags of a class set get mixed up: the
config pairs ``robots[K-1].port`` with ``robots[K-1].marker_id``, but port K may drive the
robot wearing another robot's tag. Each controller would then drive one robot while
watching another. So, with every robot held still, each port in turn makes its robot turn
on the spot by a few degrees (`TURN_SPEED` of the servo map's top speed for `TURN_S`) and
back (as long the other way), then stop; the camera watches every tag meanwhile. Port K
passes if exactly tag K turned (or moved), no other tag did, and tag K turned back and
ended where it started. A noisy camera's tags jump by a few degrees now and then, so each
rule reads medians of frames, a turn must be half the port's largest, and each tag's
thresholds widen with its own noise, measured while every robot is held still (`noise`).
`verdicts` turns what each port moved into one line per fault, naming robot, port
and tags: a crossed pair or a longer cycle of crossed ports with the fix for each, a port
that moved no tag (the robot off, its servos unpowered, or out of view), a port that moved
two tags, a tag that did not turn back.

The code is shared: the session's start sequence (`gpibot.loop.session`) and
`gpibot doctor`'s roll-call step both call `roll_call`, then `verdicts`.
"""

from __future__ import annotations

import functools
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
TURN_S = 0.3
"""How long the robot turns each way (s): about 18 degrees out, and back."""
TAIL_MIN_S = 0.25
"""After the stop, frames are watched at least this long (s): the camera's latency and the
servos' lag."""
TAIL_MAX_S = 0.6
"""... and at most this long, for the tags the port moved to be seen at rest again (s)."""
TURNED_RAD = math.radians(6.0)
"""A tag whose heading changed by more than this (rad), a third of the turn, was turned by
the port (a noisy camera's heading of a tag at rest stays within 5 degrees, and a turn
whose outward leg ran two Stamp loops short is still 14), if that is also at least
`OF_LARGEST` of the largest turn of any tag in the port's turn ..."""
OF_LARGEST = 0.5
"""... : a noisy camera's heading of a tag at rest jumps by a few degrees now and then (a
webcam's noise and uneven light on 2 px cells), which is no turn beside one of 10 degrees
or more."""
MOVED_M = 0.01
"""A tag whose position changed by more than this (m) was moved by the port."""
BACK_FRACTION = 0.5
"""The port's tag turned back if its heading came back from the turn's peak by at least
this fraction of the peak (or further, past where it started): each leg's length at the
wheels is counted in the Stamp's loops (~25 ms) and the frames the host sends at, so the
two legs differ by a loop or two and a robot ends a few degrees either side; one that did
not turn back stays near the peak ..."""
BACK_M = 0.01
"""... and it must end within this of its position before the turn (m)."""
STILL_RAD = math.radians(1.0)
"""Consecutive frames closer than this in heading (rad), and than `STILL_M` in position,
show a tag at rest, unless its measured noise (`TagNoise`) calls for more ..."""
STILL_M = 0.003
STILL_FRAMES = 3
"""... over this many frames. A tag's pose before a turn and after it are the median of
this many frames, and its excursion the running median of this many, so that one frame's
outlier moves none of them."""
NOISE_FACTOR = 3.0
"""A tag is at rest when each frame-to-frame change is within this many times the RMS
frame-to-frame change of that tag held still (`TagNoise`, measured over the clutch), or
within `STILL_RAD` and `STILL_M` if that is more; it turned or moved when its excursion is
beyond this many times that RMS, or beyond `TURNED_RAD` and `MOVED_M` if that is more."""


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


@dataclass(frozen=True)
class TagNoise:
    """How much one tag's measurement changes from frame to frame while its robot is held
    still: the RMS change of its heading (rad) and of its position (m). `noise` measures
    it."""

    heading_rad: float
    position_m: float


def noise(still: Sequence[Sequence[Measurement]]) -> list[TagNoise]:
    """Each tag's `TagNoise` over `still`: frames (each every robot's measurement, config
    order) in which every tag was found and no robot was driven, in order (the clutch's).
    Empty `still`: no figures (the constants alone rule)."""
    out = []
    for k in range(len(still[0]) if still else 0):
        xy = np.array([f[k].xy_m for f in still], dtype=float)
        heading = np.array([f[k].theta_rad or 0.0 for f in still])
        turn = np.remainder(np.diff(heading) + math.pi, math.tau) - math.pi
        step = np.hypot(*np.diff(xy, axis=0).T)
        out.append(TagNoise(float(np.sqrt(np.mean(turn ** 2))) if turn.size else 0.0,
                            float(np.sqrt(np.mean(step ** 2))) if step.size else 0.0))
    return out


@dataclass(frozen=True)
class _Rule:
    """One tag's thresholds: at rest frame to frame (`still_rad`, `still_m`), turned or
    moved (`turned_rad`, `moved_m`); each the module's constant, or `NOISE_FACTOR` times the
    tag's measured noise where that is more."""

    still_rad: float
    still_m: float
    turned_rad: float
    moved_m: float

    @classmethod
    def of(cls, tag: TagNoise | None) -> _Rule:
        heading = NOISE_FACTOR * tag.heading_rad if tag is not None else 0.0
        position = NOISE_FACTOR * tag.position_m if tag is not None else 0.0
        return cls(max(STILL_RAD, heading), max(STILL_M, position),
                   max(TURNED_RAD, heading), max(MOVED_M, position))


@dataclass(frozen=True)
class _Pose:
    """A tag's pose on the floor: position (m) and heading (rad; None for a disc)."""

    xy_m: tuple[float, float]
    theta_rad: float | None

    @classmethod
    def median(cls, track: Sequence[Measurement]) -> _Pose:
        """The median position and heading of a tag's measurements `track` (each found):
        one frame's outlier does not move it."""
        xy = np.median(np.array([m.xy_m for m in track], dtype=float), axis=0)
        first = track[0].theta_rad
        theta = None if first is None else first + float(np.median(
            [_turn_from(first, m.theta_rad) for m in track]))
        return cls((float(xy[0]), float(xy[1])), theta)


def _turn_from(a: float | None, b: float | None) -> float:
    """Heading `b` minus heading `a`, wrapped to [-pi, pi] (rad); 0 without both."""
    if a is None or b is None:
        return 0.0
    return math.remainder(b - a, math.tau)


def _running_median(values: Sequence[float]) -> np.ndarray:
    """The median of each `STILL_FRAMES` consecutive `values` (of all, if fewer)."""
    v = np.asarray(values, dtype=float)
    if v.size < STILL_FRAMES:
        return np.median(v, keepdims=True) if v.size else v
    return np.median(np.lib.stride_tricks.sliding_window_view(v, STILL_FRAMES), axis=1)


@dataclass(frozen=True)
class _Excursion:
    """How far a tag went from its pose before the turn, `start`, over the frames that
    found it, each the running median of `STILL_FRAMES`: its signed heading change (rad)
    at the peak of its turn, `peak_rad`, its largest position change (m), `shift_m`, and
    its pose at the end (the median of its last `STILL_FRAMES` frames), `end`."""

    peak_rad: float
    shift_m: float
    end: _Pose | None

    @classmethod
    def of(cls, start: _Pose, track: Sequence[Measurement]) -> _Excursion:
        if not track:
            return cls(0.0, 0.0, None)
        turns = _running_median([_turn_from(start.theta_rad, m.theta_rad) for m in track])
        shifts = _running_median([math.dist(start.xy_m, m.xy_m) for m in track
                                  if m.xy_m is not None])
        return cls(float(turns[np.argmax(np.abs(turns))]), float(shifts.max(initial=0.0)),
                   _Pose.median(track[-STILL_FRAMES:]))


def _moving(starts: Sequence[_Pose], seen: Sequence[Sequence[Measurement]],
            rules: Sequence[_Rule]) -> list[tuple[int, _Excursion]]:
    """The tags (0-based) that moved in the frames `seen` from their `starts`, by their
    `rules` and `OF_LARGEST`, with their excursions."""
    trips = [_Excursion.of(s, [f[k] for f in seen if f[k].found])
             for k, s in enumerate(starts)]
    largest = max((abs(e.peak_rad) for e in trips), default=0.0)
    return [(k, e) for k, (e, rule) in enumerate(zip(trips, rules, strict=True))
            if e.shift_m > rule.moved_m
            or abs(e.peak_rad) > max(rule.turned_rad, OF_LARGEST * largest)]


def roll_call(links: Sequence[RobotLink], servos: Sequence[ServoMapConfig],
              next_frame: Callable[[], list[Measurement] | None], clock: Clock,
              lost_tracking_s: float, names: Sequence[str],
              still: Sequence[Sequence[Measurement]] = ()) -> list[PortMove]:
    """Turn each port's robot on the spot and back, one port at a time, the others held
    still, watching every tag (module docstring); what each port moved, port 1 first.

    `links[k]` is port k+1 (handshaken, its robot stopped), `servos[k]` its robot's servo
    map; `next_frame()` tracks the next frame, every robot's tag in config order (None if
    none came; it also collects the links' acknowledgements); `names[k]` names robot k+1
    in messages (``robot 2 (marker 1, /dev/ttyUSB1)``). `still`: frames of every
    robot held still (the clutch's; each every robot's measurement, every tag found), whose
    noise sets each tag's thresholds (`NOISE_FACTOR`); empty: the constants alone. Raises
    `SafetyStopError` if a tag is not seen for `lost_tracking_s`."""
    n = len(links)
    last_seen = [clock()] * n
    measured = noise(still)
    rules = [_Rule.of(measured[k] if measured else None) for k in range(n)]

    def frame() -> list[Measurement] | None:
        ms = next_frame()
        now = clock()
        for k in range(n):
            m = None if ms is None else ms[k]
            if m is not None and m.found:
                last_seen[k] = now
            elif now - last_seen[k] > lost_tracking_s:
                raise SafetyStopError(f"lost {names[k]} during the roll call: "
                                      f"{m.reason if m is not None else 'no frames'}")
        return ms

    def settled(frames: list[list[Measurement]]) -> list[_Pose]:
        """Each tag's pose: the median of the last `STILL_FRAMES` of `frames` if they find
        every tag, else of as many new consecutive frames that do."""
        last = frames[-STILL_FRAMES:]
        while len(last) < STILL_FRAMES or not all(m.found for f in last for m in f):
            ms = frame()
            if ms is not None:
                last = [*last, ms][-STILL_FRAMES:]
        return [_Pose.median([f[k] for f in last]) for k in range(n)]

    moves = []
    seen: list[list[Measurement]] = []
    for port, (link, servo) in enumerate(zip(links, servos, strict=True)):
        starts = settled(seen)
        seen = _turn(link, ServoMap(servo), port, frame, clock,
                     functools.partial(_at_rest, starts, rules=rules))
        moved = _moving(starts, seen, rules)
        moves.append(PortMove(port, tuple(k for k, _ in moved),
                              tuple(_returned(starts[k], e, rules[k]) for k, e in moved),
                              tuple(abs(e.peak_rad) for _, e in moved)))
    return moves


def _turn(link: RobotLink, servo_map: ServoMap, port: int,
          frame: Callable[[], list[Measurement] | None], clock: Clock,
          at_rest: Callable[[list[list[Measurement]]], bool]) -> list[list[Measurement]]:
    """Turn port `port`'s robot on the spot and back, stop it, and watch until `at_rest`
    of the frames seen (within `TAIL_MIN_S` to `TAIL_MAX_S` of the stop): those frames,
    each every robot's measurements."""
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
    t_stop = clock()
    while clock() < t_stop + TAIL_MAX_S and not (
            clock() >= t_stop + TAIL_MIN_S and at_rest(seen)):
        watch(clock() + 1e-3)
    return seen


def _at_rest(starts: Sequence[_Pose], seen: list[list[Measurement]],
             rules: Sequence[_Rule]) -> bool:
    """Whether the last `STILL_FRAMES` of `seen` show every tag that moved since `starts`
    (`_moving`) at rest, by its `rules`: a tag the port did not move is not waited for, so
    the noise of the others does not hold the roll call up."""
    if len(seen) < STILL_FRAMES:
        return False
    last = seen[-STILL_FRAMES:]
    for k, _ in _moving(starts, seen, rules):
        if not all(f[k].found for f in last):
            return False
        xy = np.array([f[k].xy_m for f in last], dtype=float)
        if np.hypot(*np.diff(xy, axis=0).T).max() > rules[k].still_m or max(
                abs(_turn_from(a[k].theta_rad, b[k].theta_rad))
                for a, b in itertools.pairwise(last)) > rules[k].still_rad:
            return False
    return True


def _returned(start: _Pose, trip: _Excursion, rule: _Rule) -> bool:
    """Whether a tag that turned `trip` from `start` turned back (`BACK_FRACTION`) and
    ended where it started (`BACK_M`, or its noise)."""
    assert trip.end is not None
    back = _turn_from(start.theta_rad, trip.end.theta_rad)
    peak = abs(trip.peak_rad)
    turned_back = (abs(back) <= rule.turned_rad if peak <= rule.turned_rad else
                   (trip.peak_rad - back) * math.copysign(1.0, trip.peak_rad)
                   >= BACK_FRACTION * peak)
    return turned_back and math.dist(start.xy_m, trip.end.xy_m) <= max(BACK_M, rule.moved_m)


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
