"""Re-running the controller on a session log.

The log holds exactly what the controller's step was given for every frame (``/control/input``:
controller time, measurement or none, age) and what it answered (``/command``), and the
configuration it was built from (attachment ``config.yaml``). `replay` builds a fresh
controller from that configuration, with ``key=value`` overrides applied, and steps it
through the logged inputs. With no overrides it must give the logged commands bit for bit
(the controller is deterministic and the inputs were logged as exact decimal floats), and
`max_command_diff` says how far it is from that; with overrides it shows what the
controller would have commanded from the same measurements. That is open loop: the robot
would have moved differently under other commands, which replay cannot know.

A group's log (several robots, ``robots:`` in its configuration) holds the same topics per
robot, under ``/robots/K``; `replay` re-runs robot K's controller on robot K's inputs, with
its own reference and servo calibration, and where the safety layer changed robot K's
inputs on a frame (``/robots/K/safety``) it hands the controller the logged inputs through
`UnicycleController.override` at the same step, as the session did. `replay_group` re-runs
every robot. The safety layer itself is not re-run (it needs every robot's true pose at
once): with ``--set`` the logged overrides are applied as they were.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Container
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpibot.clock import now
from gpibot.config import ConfigError, build, parse_yaml
from gpibot.control.unicycle import LEGACY_CONTROLLER, UnicycleController
from gpibot.errors import GpibotError
from gpibot.log import schemas as topics
from gpibot.log.reader import Session
from gpibot.log.writer import LogError
from gpibot.loop.config import LEGACY_SIM, RunConfig, apply_overrides, robot_controller
from gpibot.loop.metrics import error_stats_mm
from gpibot.loop.session import references


@dataclass
class ReplayResult:
    """Per replayed frame, shapes (K, ...). NaN marks what a frame did not have.

    t: controller time (s); measured: (K, 2) the measurement fed back (m); age (s);
    reference: (K, 2, 3) position, velocity, acceleration the controller tracked at t;
    reference_then: (K, 2) the trajectory's position when the measurement was taken
    (t - age), what errors are measured against; estimate, velocity: (K, 2)
    observer position (m) and velocity (m/s); wheels, logged_wheels: (K, 2) replayed and
    logged wheel speeds (rad/s); pulses, logged_pulses: (K, 2); truth: (K, 2) true position
    (simulated bench) or None; saturated: (K,).
    """

    config: RunConfig
    overrides: tuple[str, ...]
    frame: np.ndarray
    t: np.ndarray
    measured: np.ndarray
    age: np.ndarray
    reference: np.ndarray
    reference_then: np.ndarray
    estimate: np.ndarray
    velocity: np.ndarray
    wheels: np.ndarray
    logged_wheels: np.ndarray
    pulses: np.ndarray
    logged_pulses: np.ndarray
    saturated: np.ndarray
    truth: np.ndarray | None
    elapsed_s: float
    gains: dict[str, Any] | None = None
    """`UnicycleController.gain_report` of the replayed controller."""
    logged_gains: dict[str, Any] | None = None
    """The log's `gains` event (None in a log from before automatic gains)."""
    robot: int | None = None
    """Which robot of a group (1..N); None for a one-robot session."""
    safety_overrides: int = 0
    """Steps at which the logged safety layer's inputs replaced the controller's."""

    @property
    def frames(self) -> int:
        """Number of replayed controller steps."""
        return len(self.t)

    @property
    def max_command_diff(self) -> float:
        """Largest |replayed - logged| wheel speed over the session (rad/s)."""
        if not self.frames:
            return 0.0
        return float(np.max(np.abs(self.wheels - self.logged_wheels)))

    def summary(self) -> dict[str, Any]:
        """The --json object of `gpibot replay`."""
        after = self.t >= self.config.settle_s
        have = after & np.all(np.isfinite(self.measured), axis=1)
        err = np.hypot(*(self.measured[have] - self.reference_then[have]).T)
        out: dict[str, Any] = {} if self.robot is None else {
            "robot": self.robot, "safety_overrides": self.safety_overrides}
        out.update({
            "frames": self.frames,
            "max_command_diff": self.max_command_diff,
            "max_command_diff_unit": "rad/s (wheel speed)",
            "pulse_mismatches": int(np.sum(np.any(self.pulses != self.logged_pulses, axis=1))),
            "reproduces_log": (not self.overrides) and self.max_command_diff <= 1e-9,
            "overrides": list(self.overrides),
            "tracking_error_mm": error_stats_mm(err),
            "tracking_error_source": "measurement against the trajectory at its capture time",
            "tracking_error_after_s": self.config.settle_s,
            "saturated_frames": int(np.sum(self.saturated)),
            "replay_frames_per_s": self.frames / self.elapsed_s if self.elapsed_s > 0 else None,
            "gains": self.gains,
        })
        if self.logged_gains is not None and self.gains is not None:
            out["gains_match_log"] = all(
                self.gains[k] == self.logged_gains.get(k)
                for k in ("mode", "observer_gains", "compensator_gains"))
        if self.truth is not None:
            ok = after & np.all(np.isfinite(self.truth), axis=1)
            out["logged_truth_error_mm"] = error_stats_mm(
                np.hypot(*(self.truth[ok] - self.reference_then[ok]).T))
        return out


_REPLAYED = ("reference", "position", "velocity", "wheel_speeds", "pulses", "saturated")
"""The `Command` fields a replay keeps, per frame."""


REPLAY_TOPICS = (topics.CONTROL_INPUT, topics.COMMAND, topics.TRUTH, topics.ROBOT_SAFETY)
"""The per-robot topics a replay reads (and the shared `topics.EVENT`)."""


class RobotTopics(Container[str]):
    """The topics `bases` of every robot (``/robots/K/<base>``, any K) and of a one-robot
    session, and `shared`: the `topics` filter of `read_session` for a log whose number of
    robots is not known before it is read."""

    def __init__(self, bases: Collection[str], shared: Collection[str] = (topics.EVENT,)
                 ) -> None:
        self.bases, self.shared = frozenset(bases), frozenset(shared)

    def __contains__(self, topic: object) -> bool:
        if not isinstance(topic, str):
            return False
        robot, base = topics.robot_of(topic)
        return base in self.bases if robot is not None else (
            topic in self.bases or topic in self.shared)


def check_robot(cfg: RunConfig, robot: int | None, where: str) -> None:
    """Refuse `--robot K` on a one-robot log, and a K that is not one of the log's robots."""
    if robot is None:
        return
    if cfg.n_robots == 1:
        raise GpibotError(f"--robot {robot}: {where} is a one-robot session; leave --robot "
                          "out to replay it")
    if not 1 <= robot <= cfg.n_robots:
        raise GpibotError(f"--robot {robot}: {where} has robots 1 to {cfg.n_robots}")


def session_config(session: Session, robot: int | None = None) -> RunConfig:
    """The configuration stored in the log, validated like a file; with `robot` (1..N of a
    group), its controller conditions are those robot K's start sequence measured."""
    where = f"{session.path}: config.yaml"
    try:
        data = parse_yaml(session.config_text(), where)
    except ConfigError as exc:
        raise LogError(str(exc)) from None
    if isinstance(data, dict) and isinstance(data.get("controller"), dict):
        # A log from before a key existed ran with that key's old behaviour.
        data["controller"] = {**LEGACY_CONTROLLER, **data["controller"]}
    if isinstance(data, dict) and isinstance(data.get("sim"), dict):
        data["sim"] = {**LEGACY_SIM, **data["sim"]}
    gains = _gains_events(session, robot)
    if gains and isinstance(data, dict) and isinstance(data.get("controller"), dict):
        # The conditions the start sequence measured, from which auto gains were chosen.
        data["controller"]["conditions"] = gains[-1]["data"]["conditions"]
    try:
        return build(RunConfig, data, where)
    except ConfigError as exc:
        raise LogError(f"{exc} (was the log written by another gpibot version?)") from None


def _gains_events(session: Session, robot: int | None) -> list[dict[str, Any]]:
    """The `gains` events of the session (of robot `robot` in a group's log)."""
    return [e for e in session.topic(topics.EVENT) if e.get("kind") == "gains"
            and (robot is None or (e.get("data") or {}).get("robot") == robot)]


def replay_group(session: Session, overrides: tuple[str, ...] = (),
                 progress: Callable[[int], None] | None = None) -> list[ReplayResult]:
    """`replay` of every robot of `session`, robot 1 first (one result for a one-robot
    log). `progress(frames_done)` counts the frames of all robots together."""
    cfg = session_config(session)
    if cfg.n_robots == 1:
        return [replay(session, overrides, progress)]
    out: list[ReplayResult] = []
    done = 0
    for k in range(1, cfg.n_robots + 1):
        def advance(n: int, before: int = done) -> None:
            if progress is not None:
                progress(before + n)
        out.append(replay(session, overrides, advance, robot=k))
        done += out[-1].frames
    return out


def replay(session: Session, overrides: tuple[str, ...] = (),
           progress: Callable[[int], None] | None = None,
           robot: int | None = None) -> ReplayResult:
    """Re-run the controller of `session` on its logged inputs (see the module docstring);
    `robot` (1..N) picks one robot of a group's log, None the one robot of a one-robot log.

    `progress(frames_done)` is called every 1000 frames and at the end.
    """
    cfg = apply_overrides(session_config(session, robot), overrides)
    check_robot(cfg, robot, str(session.path))
    if robot is None and cfg.n_robots > 1:
        raise GpibotError(f"{session.path}: a session of {cfg.n_robots} robots; replay one "
                          "with --robot K, or all of them (replay_group)")
    index = 0 if robot is None else robot - 1

    def topic(base: str) -> list[dict[str, Any]]:
        return session.topic(topics.robot_topic(base, robot))

    inputs = topic(topics.CONTROL_INPUT)
    logged = {c["frame"]: c for c in topic(topics.COMMAND)}
    truth = {m["frame"]: (m["x"], m["y"]) for m in topic(topics.TRUTH)}
    safety = {s["frame"]: s for s in topic(topics.ROBOT_SAFETY)} if robot is not None else {}
    # A log cut short may hold an input whose command did not make it: compare what has both.
    inputs = [i for i in inputs if i["frame"] in logged]
    if not inputs:
        who = "" if robot is None else f" of robot {robot}"
        raise LogError(f"{session.path}: no controller steps{who} in the log (the session "
                       "ended before go, or the log was cut before its first second)")
    trajectory = references(cfg)[index]
    controller = UnicycleController(robot_controller(cfg, index, str(session.path)),
                                    trajectory)
    K = len(inputs)
    start = now()
    t = np.array([i["t_ctrl"] for i in inputs])
    # Every controller time is known in advance: one vectorised evaluation of the reference
    # instead of one per step (the same numbers; tests/boebot/test_trajectory.py), at the
    # times the commands reach the wheels, where the controller takes it.
    reference = trajectory.derivatives(t + controller.command_delay_s, 2)
    # Commands are packed into arrays 1000 at a time: storing each field per frame costs
    # more than the step, keeping every Command costs about 1 kB a frame.
    chunks: dict[str, list[np.ndarray]] = {name: [] for name in _REPLAYED}
    pending = []
    for j, item in enumerate(inputs):
        xy = item["xy"]
        command = controller.step(item["t_ctrl"], None if xy is None else np.array(xy),
                                  item["age"], reference[j], item.get("heading"))
        given = safety.get(item["frame"])
        if given is not None:
            command = controller.override(command, given["u1"], given["u2"])
        pending.append(command)
        if len(pending) == 1000 or j == K - 1:
            for name, parts in chunks.items():
                parts.append(np.array([getattr(c, name) for c in pending]))
            pending.clear()
            if progress is not None:
                progress(j + 1)
    replayed = {name: np.concatenate(parts) for name, parts in chunks.items()}
    elapsed = now() - start
    logs = [logged[i["frame"]] for i in inputs]
    no_xy = (np.nan, np.nan)
    measured = np.array([no_xy if i["xy"] is None else i["xy"] for i in inputs], dtype=float)
    age = np.array([i["age"] for i in inputs])
    # Errors compare where the robot was seen with where it should have been at that moment
    # (as `gpibot run` does), not with the reference the controller tracked a latency later.
    then = trajectory.derivatives(t - age, 0)[..., 0]
    return ReplayResult(
        cfg, tuple(overrides), np.array([i["frame"] for i in inputs], dtype=int), t, measured,
        age, replayed["reference"], then, replayed["position"], replayed["velocity"],
        replayed["wheel_speeds"],
        np.array([(g["left_rad_s"], g["right_rad_s"]) for g in logs], dtype=float),
        replayed["pulses"], np.array([(g["left_pulse"], g["right_pulse"]) for g in logs],
                                     dtype=int),
        replayed["saturated"],
        np.array([truth.get(i["frame"], no_xy) for i in inputs], dtype=float) if truth else None,
        elapsed, controller.gain_report(),
        next((e["data"] for e in reversed(_gains_events(session, robot))), None), robot,
        sum(1 for i in inputs if i["frame"] in safety))
