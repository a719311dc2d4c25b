"""Several robots under one camera, on the simulated bench in simulated time (fast, and the
figures do not depend on the machine's load): every robot tracks, each robot's records go
under /robots/K, a fault stops only its robot (or, with stop-all, every robot), and the
bad inputs are one line naming the robot and the key."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.commands.run import GROUP_CHOICES, ON_FAULT_CHOICES
from gpibot.config import ConfigError
from gpibot.control.barrier import SafetyLayer, SafetyResult
from gpibot.control.group import GROUP_KINDS, ON_FAULT
from gpibot.control.trajectory import TrajectoryError
from gpibot.control.trajectory_config import CircleConfig
from gpibot.control.unicycle import UnicycleController
from gpibot.errors import GpibotError
from gpibot.log import read_session
from gpibot.log import schemas as topics
from gpibot.loop.config import RunConfig, load_run_config, with_robots
from gpibot.loop.group_step import GroupProcessor
from gpibot.loop.publish import LoopFrame
from gpibot.loop.session import RunResult, open_bench, references, run_session
from gpibot.loop.simulated_bench import SimBench, SimTimeBench, scene_url, sim_tracker
from gpibot.loop.step import FrameProcessor
from gpibot.vision.camera import SimSource
from gpibot.vision.group import GroupMeasurer

SHORT = ("sim.calibration=exact", "camera.fps=15", "duration_s=2", "settle_s=1",
         "safety.clutch_s=0.4", "camera.latency_s=0.04", "trajectory.kind=circle",
         "group.kind=phase", "log.path=''")


def _config(n: int, *settings: str) -> RunConfig:
    return with_robots(load_run_config(None, (*SHORT, *settings)), n)


def _run(cfg: RunConfig, act: Callable[[SimTimeBench, LoopFrame], None] | None = None,
         said: list[str] | None = None) -> RunResult:
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    publish = None if act is None else (lambda lf: act(bench, lf))
    return run_session(cfg, bench=bench, publish=publish,
                       say=said.append if said is not None else lambda m: None)


def test_two_robots_both_track_each_under_its_own_topics(tmp_path: Path) -> None:
    log = tmp_path / "g.mcap"
    seen: list[tuple[int, bool]] = []
    result = _run(_config(2, f"log.path='{log}'"),
                  lambda bench, lf: seen.append((lf.robot, lf.intervened)))
    s = result.summary.to_json()
    assert result.reason == "finished: 2 s" and not result.safety_stop
    robots = s["robots"]
    assert [r["robot"] for r in robots] == [1, 2] and [r["marker_id"] for r in robots] == [0, 1]
    for r in robots:
        assert r["frames_tracked"] == r["frames"] > 20 and r["fault"] is None
        assert r["tracking_error_mm"]["mean"] < 20
    # The top level is the robot that tracked worst.
    assert s["tracking_error_mm"] == max((r["tracking_error_mm"] for r in robots),
                                         key=lambda e: e["mean"])
    g = s["group"]
    assert g["kind"] == "phase" and g["n"] == 2 and g["interventions"] == 0
    assert g["min_distance_source"] == "truth" and g["min_distance_m"] > g["safety_distance_m"]
    assert {robot for robot, _ in seen} == {1, 2} and not any(i for _, i in seen)
    session = read_session(log)
    assert session.problem is None
    logged = set(session.messages)
    assert {"/robots/1/command", "/robots/2/command", "/robots/2/truth", "/robots/1/link/ack",
            "/group/safety", "/event"} <= logged
    assert not logged & (set(topics.SCHEMAS) - set(topics.SHARED))
    commands = session.topic("/robots/2/command")
    assert len(commands) == robots[1]["frames"]
    go = [e for e in session.topic(topics.EVENT) if e["kind"] == "gains"]
    assert [e["data"]["robot"] for e in go] == [1, 2]


def _hide_robot_2(bench: SimTimeBench, lf: LoopFrame) -> None:
    if lf.robot == 1 and lf.step is not None and lf.step.t_ctrl > 0.5:
        bench.hidden.add(1)


def test_a_lost_marker_stops_that_robot_only(tmp_path: Path) -> None:
    said: list[str] = []
    result = _run(_config(2, "safety.lost_tracking_s=0.3"), _hide_robot_2, said)
    s = result.summary.to_json()
    assert result.reason == "finished: 2 s" and not result.safety_stop
    one, two = s["robots"]
    assert one["fault"] is None and one["frames_tracked"] == one["frames"]
    assert two["fault"].startswith("lost tracking") and two["frames"] < one["frames"]
    assert s["group"]["faults"] == [{"robot": 2, "reason": two["fault"]}]
    fault = next(m for m in said if "it stops" in m)
    assert fault.startswith("robot 2 (marker 1, fakebot://gpibot-bench-")
    assert "lost tracking" in fault


def test_stop_all_stops_every_robot_and_names_the_one_that_faulted() -> None:
    result = _run(_config(2, "safety.lost_tracking_s=0.3", "group.on_fault=stop-all"),
                  _hide_robot_2)
    assert result.safety_stop
    assert result.reason.startswith("robot 2 (marker 1, fakebot://")
    assert "lost tracking" in result.reason and "every robot stops" in result.reason


def test_a_dropped_link_stops_that_robot_only() -> None:
    def drop(bench: SimTimeBench, lf: LoopFrame) -> None:
        if lf.robot == 2 and lf.step is not None and lf.step.t_ctrl > 0.5 \
                and bench.links[1].connected:
            bench.links[1].disconnect()

    result = _run(_config(2), drop)
    one, two = result.summary.to_json()["robots"]
    assert not result.safety_stop and one["fault"] is None
    assert two["fault"].startswith("lost link")


def test_a_robot_never_seen_is_named_with_its_marker() -> None:
    cfg = _config(2, "safety.detect_timeout_s=0.5")
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    bench.hidden.add(1)
    with pytest.raises(GpibotError) as err:
        run_session(cfg, bench=bench)
    message = str(err.value)
    assert message.startswith("robot 2 (marker 1, fakebot://gpibot-bench-")
    assert "not found: its tag (marker 1) was seen in 0 consecutive frames" in message
    assert "robot 1" not in message and "\n" not in message


def test_starts_closer_than_the_safety_distance_are_refused() -> None:
    cfg = _config(2, "group.kind=none", "trajectory.kind=line")
    with pytest.raises(GpibotError, match=r"^robot 1 \(marker 0, fakebot://\) and robot 2 "
                                          r"\(marker 1, fakebot://\) start 0.000 m apart"):
        run_session(cfg)


def test_two_robots_with_one_tag_or_one_port_are_one_line(tmp_path: Path) -> None:
    same_tag = tmp_path / "tag.yaml"
    same_tag.write_text("robots:\n- {marker_id: 3}\n- {marker_id: 4}\n- {marker_id: 3}\n")
    with pytest.raises(ConfigError, match=r"tag.yaml: robots\[2\].marker_id: 3 is the same as "
                                          r"robots\[0\].marker_id \(robots 1 and 3\)"):
        load_run_config(same_tag)
    same_port = tmp_path / "port.yaml"
    same_port.write_text("camera: {source: '0'}\nlink: {url: /dev/ttyUSB0}\n"
                         "robots:\n- {marker_id: 1, port: /dev/ttyUSB0}\n"
                         "- {marker_id: 2, port: /dev/ttyUSB0}\n")
    (tmp_path / "floor.yaml").write_text("{}\n")
    with pytest.raises(ConfigError, match=r"robots\[1\].port: '/dev/ttyUSB0' is the same as "
                                          r"robots\[0\].port"):
        load_run_config(same_port, (f"camera.floor={tmp_path / 'floor.yaml'}",))
    bad_servo = tmp_path / "servo.yaml"
    bad_servo.write_text("robots:\n- {marker_id: 1}\n- {marker_id: 2, servo: missing.yaml}\n")
    with pytest.raises(ConfigError, match=r"robots\[1\].servo: robot 2's servo fragment: "
                                          r"missing.yaml: no such file"):
        load_run_config(bad_servo)


def test_a_safety_layer_setting_that_cannot_work_is_refused_at_load() -> None:
    with pytest.raises(ConfigError, match=r"command line: group.safety.activation_distance_m: "
                                          r"expected more than"):
        load_run_config(None, ("group.safety.activation_distance_m=0.3",))


def test_run_robots_option_is_checked_against_the_config(tmp_path: Path) -> None:
    two = tmp_path / "two.yaml"
    two.write_text("robots:\n- {marker_id: 1}\n- {marker_id: 2}\n")
    out = CliRunner().invoke(cli, ["run", "--config", str(two), "--robots", "3",
                                   "--print-config"])
    assert out.exit_code == 2
    assert out.output.strip().splitlines()[-1].endswith(
        "--robots: 3 robots, but the config lists 2 (robots:); give --robots 2 or leave it out")
    out = CliRunner().invoke(cli, ["run", "--robots", "3", "--group", "swap", "--on-fault",
                                   "stop-all", "--print-config"])
    assert out.exit_code == 0, out.output
    assert "kind: swap" in out.output and "on_fault: stop-all" in out.output
    assert out.output.count("marker_id") == 3
    assert (GROUP_KINDS[1:], ON_FAULT) == (GROUP_CHOICES, ON_FAULT_CHOICES)


def test_one_robot_writes_exactly_todays_topics(tmp_path: Path) -> None:
    log = tmp_path / "one.mcap"
    cfg = load_run_config(None, (*SHORT, "group.kind=none", f"log.path='{log}'"))
    result = run_session(cfg, bench=open_bench(cfg, cfg.trajectory.build(),
                                               simulated_time=True))
    s = result.summary.to_json()
    assert not result.safety_stop and len(s["robots"]) == 1
    assert s["robots"][0]["robot"] == 1 and s["robots"][0]["marker_id"] is None
    assert s["group"]["kind"] == "none" and s["group"]["n"] == 1
    session = read_session(log)
    assert set(session.messages) == set(topics.SCHEMAS) - {topics.IMAGE}
    assert not any("robot" in e["data"] for e in session.topic(topics.EVENT))


def test_a_reference_too_fast_for_one_robots_gains_names_that_robot() -> None:
    """Robot 2's own circle changes faster than its loop follows: the refusal before go is
    one line that starts with robot 2's name (its marker and port)."""
    # Poles a quarter of the paper's follow robot 1's circle (0.15 rad/s), not 0.4 rad/s.
    cfg = _config(2, "controller.gains=fixed", "controller.compensator.wn1=0.72",
                  "controller.compensator.wn2=0.76")
    fast = replace(cfg.trajectory, kind="circle", centre_m=(0.4, 0.4),
                   circle=CircleConfig(radius_m=0.2, omega_rad_s=0.4))
    cfg = replace(cfg, robots=(cfg.robots[0], replace(cfg.robots[1], trajectory=fast)))
    with pytest.raises(TrajectoryError) as err:
        _run(cfg)
    assert re.match(r"robot 2 \(marker 1, fakebot://\S+\): trajectory circle: changes at "
                    r"0.4 rad/s, faster than the loop follows", str(err.value)), err.value


class _Recording(SafetyLayer):
    """The real safety layer, keeping the poses it was given (N, 3) per frame."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.poses: list[np.ndarray] = []

    def filter(self, poses: np.ndarray, inputs: np.ndarray, moving: np.ndarray
               ) -> SafetyResult:
        self.poses.append(np.array(poses))
        return super().filter(poses, inputs, moving)


@dataclass
class _Pair:
    """Two robots of a swap filmed standing still at `true` poses, through the group's
    per-frame path with a recording safety layer, on a clock the test sets (`now`)."""

    starts: list[tuple[float, float, float]]
    source: SimSource
    processors: list[FrameProcessor]
    layer: _Recording
    group: GroupProcessor
    now: list[float]
    fps: float

    def step(self, k: int, running: list[bool]) -> None:
        frame = self.source.shoot(k / self.fps)
        self.now[0] = frame.t + 0.01
        self.group.process(frame, self.now[0], running)


def _pair(turn_first_rad: float = 0.0) -> _Pair:
    """`_Pair` at the swap's start poses, robot 1 turned by `turn_first_rad`."""
    cfg = with_robots(load_run_config(None, (*SHORT, "group.kind=swap")), 2)
    refs = references(cfg)
    starts = [r.start_pose() for r in refs]
    true = [(starts[0][0], starts[0][1], starts[0][2] + turn_first_rad), starts[1]]
    source = SimSource.from_url(scene_url(cfg), width=cfg.camera.width,
                                height=cfg.camera.height, fps=cfg.camera.fps,
                                poses=lambda t: list(enumerate(true)))
    floor = SimBench.floor(source, "exact")
    tracker = sim_tracker(cfg, source.camera.config.marker, source.size[0])
    now = [0.0]
    processors = [FrameProcessor(None, UnicycleController(cfg.controller, r),
                                 lambda left, right, frame: None, lambda: now[0],
                                 quantum=cfg.time_quantum_s, camera_latency_s=0.04,
                                 max_age_s=cfg.camera.max_age_s) for r in refs]
    c = cfg.controller
    layer = _Recording(cfg.group.safety, cfg.arena_m, c.wheel_radius_m, c.wheelbase_m,
                       c.wheel_limit())
    group = GroupProcessor(GroupMeasurer(floor, tracker, [0, 1]), processors, layer,
                           lambda: now[0])
    return _Pair(starts, source, processors, layer, group, now, cfg.camera.fps)


def test_the_safety_layer_is_given_each_robots_measured_heading_not_its_dead_reckoned() -> None:
    # Robot 1 sits 0.6 rad off its departure heading. Its controller assumes the departure
    # heading at rest and dead-reckons from its own turn commands at low speed, which a
    # robot the layer turns or slows does not follow exactly: on an 8-robot swap that put
    # barrier points 15 mm off and let two centres inside the safety distance. The layer
    # must get the tag's heading.
    pair = _pair(0.6)
    pair.group.go(0.0)
    for k in range(3):
        pair.step(k, [True, True])
    given = pair.layer.poses[-1][:, 2]
    start = pair.starts[0][2]
    assert abs(pair.processors[0].controller.heading_rad - start) < 1e-9  # dead-reckoned
    assert given[0] == pytest.approx(start + 0.6, abs=0.02)
    assert given[1] == pytest.approx(pair.starts[1][2], abs=0.02)


def test_a_robot_stopped_before_go_is_an_obstacle_where_the_camera_saw_it() -> None:
    # A link that drops during the start sequence stops its robot before its controller
    # ever steps: the layer must still get that robot's place (where the tag was last seen,
    # before go or since), not fail on a robot with no position estimate.
    pair = _pair()
    pair.group.measure(pair.source.shoot(0.0))  # the start sequence's frames
    pair.group.go(0.1)
    for k in range(1, 3):
        pair.step(k, [True, False])
    assert pair.layer.poses[-1][1, :2] == pytest.approx(pair.starts[1][:2], abs=0.005)
