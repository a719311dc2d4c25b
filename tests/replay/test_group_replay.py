"""`gpibot replay` on a group's log: each robot's controller re-run bit for bit, with the
safety layer's logged inputs handed to `override` at the same steps.

The logs are written here through `SessionWriter` exactly as the session writes them: each
robot's controller stepped on seeded noisy measurements of its reference, and on some
running steps its inputs replaced as a safety layer would.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from testkit import SHORT_RUN

from gpibot.cli import cli
from gpibot.config import to_dict
from gpibot.control.group import GroupConfig, PhaseConfig, group_trajectories
from gpibot.control.unicycle import UnicycleController
from gpibot.log import records
from gpibot.log import schemas as topics
from gpibot.log.reader import read_session
from gpibot.log.writer import SessionWriter
from gpibot.loop.config import RobotSettings, RunConfig, load_run_config, with_robots
from gpibot.loop.session import open_bench, references, run_session
from gpibot.replay.rerun import REPLAY_TOPICS, RobotTopics, replay, replay_group
from gpibot.view.replay import SessionReplay

FPS = 30
FRAMES = 300


def write_log(path: Path, n: int, steer_every: int = 7) -> dict[int, int]:
    """A log of `n` robots (phase group; n = 1: a one-robot session) over `FRAMES` frames;
    returns robot -> number of steps whose inputs were replaced (never for n = 1)."""
    group = GroupConfig(kind="phase", phase=PhaseConfig(spacing_m=0.3))
    cfg = RunConfig(robots=tuple(RobotSettings(marker_id=k) for k in range(n)) if n > 1
                    else (), group=group)
    refs = (group_trajectories(group, cfg.trajectory, n, cfg.arena_m) if n > 1
            else [cfg.trajectory.build()])
    rng = np.random.default_rng(27)
    steered = {k: 0 for k in range(1, n + 1)}
    with SessionWriter(path, robots=n) as log:
        log.attach("config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False).encode(),
                   "application/yaml")
        controllers = [UnicycleController(cfg.controller, r) for r in refs]
        for frame in range(FRAMES):
            t = frame / FPS
            for k, (ref, ctrl) in enumerate(zip(refs, controllers, strict=True), start=1):
                robot = k if n > 1 else None
                age = 0.04
                xy = None if frame % 50 == 49 else (
                    ref.derivatives(t - age, 0)[:, 0] + rng.normal(0, 0.001, 2))
                cmd = ctrl.step(t, xy, age)
                if robot is not None and cmd.mode == "run" and frame % steer_every == k % 3:
                    wanted = (cmd.u1, cmd.u2)
                    cmd = ctrl.override(cmd, 0.8 * cmd.u1, cmd.u2 + 0.05 * (k - 2))
                    log.write(topics.robot_topic(topics.ROBOT_SAFETY, robot), t,
                              records.safety_payload(frame, t, wanted, (cmd.u1, cmd.u2)))
                    steered[k] += 1
                log.write(topics.robot_topic(topics.CONTROL_INPUT, robot), t,
                          records.control_input_payload(frame, t, xy, age, False))
                log.write(topics.robot_topic(topics.COMMAND, robot), t,
                          records.command_payload(frame, cmd))
    return steered


@pytest.fixture(scope="module")
def group_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[int, int]]:
    path = tmp_path_factory.mktemp("group") / "group.mcap"
    return path, write_log(path, 3)


@pytest.fixture(scope="module")
def single_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("single") / "single.mcap"
    write_log(path, 1)
    return path


def test_every_robot_replays_bit_for_bit_with_its_overrides(group_log) -> None:
    path, steered = group_log
    session = read_session(path, topics=RobotTopics(REPLAY_TOPICS))
    results = replay_group(session)
    assert [r.robot for r in results] == [1, 2, 3]
    for r in results:
        assert r.frames == FRAMES
        assert r.safety_overrides == steered[r.robot] > 10
        assert r.max_command_diff == 0.0
        assert np.array_equal(r.pulses, r.logged_pulses)
        assert r.summary()["reproduces_log"]
    # Each robot tracked its own reference: robot 2's is not robot 1's.
    assert not np.allclose(results[0].reference[:, :, 0], results[1].reference[:, :, 0])


def test_without_the_overrides_the_replay_departs_from_the_log(group_log) -> None:
    path, _ = group_log
    session = read_session(path, topics=RobotTopics(REPLAY_TOPICS))
    del session.messages[topics.robot_topic(topics.ROBOT_SAFETY, 2)]
    assert replay(session, robot=2).max_command_diff > 1e-3
    assert replay(session, robot=1).max_command_diff == 0.0


def test_a_one_robot_log_replays_as_before(single_log: Path) -> None:
    session = read_session(single_log, topics=RobotTopics(REPLAY_TOPICS))
    result = replay(session)
    assert result.robot is None and result.max_command_diff == 0.0
    summary = result.summary()
    assert "robot" not in summary and summary["reproduces_log"]
    assert len(replay_group(session)) == 1


def invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, ["replay", *args])
    return result.exit_code, result.stdout, result.stderr


def test_cli_replays_the_whole_group_by_default(group_log) -> None:
    path, steered = group_log
    code, out, _ = invoke(str(path), "--json")
    assert code == 0, out
    report = json.loads(out)
    assert report["reproduces_log"] and report["max_command_diff"] == 0.0
    assert [r["robot"] for r in report["robots"]] == [1, 2, 3]
    assert [r["safety_overrides"] for r in report["robots"]] == [steered[k] for k in (1, 2, 3)]
    assert report["frames"] == 3 * FRAMES
    code, out, _ = invoke(str(path))
    assert code == 0 and "every robot reproduces the log" in out
    assert out.count("\nrobot ") == 3


def test_cli_replays_one_robot(group_log) -> None:
    path, steered = group_log
    code, out, _ = invoke(str(path), "--robot", "2", "--json")
    assert code == 0, out
    report = json.loads(out)
    assert report["robot"] == 2 and report["safety_overrides"] == steered[2]
    assert report["reproduces_log"] and report["frames"] == FRAMES


@pytest.mark.parametrize(("robot", "message"), [
    ("4", r"--robot 4: .*group\.mcap has robots 1 to 3"),
    ("0", r"--robot 0: .*group\.mcap has robots 1 to 3"),
])
def test_cli_refuses_a_robot_out_of_range(group_log, robot: str, message: str) -> None:
    code, out, err = invoke(str(group_log[0]), "--robot", robot)
    assert code == 2
    lines = (out + err).strip().splitlines()
    assert len(lines) == 1 and re.search(message, lines[0]), lines


def test_cli_refuses_robot_on_a_one_robot_log(single_log: Path) -> None:
    code, out, err = invoke(str(single_log), "--robot", "1")
    assert code == 2
    lines = (out + err).strip().splitlines()
    assert lines == [f"Error: --robot 1: {single_log} is a one-robot session; leave --robot "
                     "out to replay it"]


def test_cli_wants_a_robot_for_a_plot_of_a_group(group_log, tmp_path: Path) -> None:
    code, out, err = invoke(str(group_log[0]), "--plot", str(tmp_path / "p.png"))
    assert code == 2 and "--plot" in err and "give --robot K" in err
    code, out, _ = invoke(str(group_log[0]), "--robot", "3", "--plot", str(tmp_path / "p.png"),
                          "--json")
    assert code == 0, out
    assert (tmp_path / "p.png").stat().st_size > 0


def test_a_simulated_group_session_replays_bit_for_bit(tmp_path: Path) -> None:
    """The real session (two robots swapping straight through the centre on the simulated
    bench in simulated time, the safety layer steering both) and its log's replay, through
    the same overrides."""
    log = tmp_path / "swap.mcap"
    cfg = with_robots(load_run_config(None, (
        *SHORT_RUN, "group.kind=swap", "group.swap.path=straight",
        "group.swap.start_s=0", "group.swap.move_s=20",
        "group.swap.radius_m=0.2", "duration_s=4", f"log.path='{log}'")), 2)
    result = run_session(cfg, bench=open_bench(cfg, references(cfg), simulated_time=True))
    assert result.reason.startswith("finished")
    session = read_session(log, topics=RobotTopics(REPLAY_TOPICS))
    replayed = replay_group(session)
    assert [r.robot for r in replayed] == [1, 2]
    for r in replayed:
        assert r.frames > 60 and r.safety_overrides > 0
        assert r.max_command_diff == 0.0 and np.array_equal(r.pulses, r.logged_pulses)


def test_the_replay_view_plays_every_robot_with_its_interventions(group_log) -> None:
    path, steered = group_log
    view = SessionReplay(read_session(path))
    points = view.timeline()["points"]
    for k in (1, 2, 3):
        mine = [p for p in points if p["robot"] == k]
        assert len(mine) == FRAMES
        assert sum(p["intervened"] for p in mine) == steered[k]
    assert [r["interventions"] for r in view.summary()["robots"]] == [steered[k]
                                                                       for k in (1, 2, 3)]


def test_a_long_group_log_replays_and_the_message_bound_is_per_robot(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Eight robots' log with more messages in all than one robot may have (the bound made
    small here): each robot's count is what is bounded, so the group replays whole; a
    robot over the bound, or a log over the bound for all, is one line naming it."""
    from gpibot.log import reader

    path = tmp_path / "eight.mcap"
    write_log(path, 8)
    counts = {k: sum(len(v) for t, v in read_session(path).messages.items()
                     if topics.robot_of(t)[0] == k) for k in range(1, 9)}
    monkeypatch.setattr(reader, "MAX_MESSAGES", max(counts.values()) + 1)
    assert sum(counts.values()) > 4 * reader.MAX_MESSAGES
    code, out, err = invoke(str(path), "--json")
    assert code == 0, out + err
    report = json.loads(out)
    assert report["reproduces_log"] and [r["robot"] for r in report["robots"]] == list(
        range(1, 9))
    assert report["frames"] == 8 * FRAMES

    monkeypatch.setattr(reader, "MAX_MESSAGES", min(counts.values()) - 1)
    problem = read_session(path).problem or ""
    assert re.search(rf"robot \d's topics hold more than {reader.MAX_MESSAGES:,} messages",
                     problem), problem
    monkeypatch.setattr(reader, "MAX_MESSAGES", max(counts.values()) + 1)
    monkeypatch.setattr(reader, "MAX_LOG_MESSAGES", 3000)
    assert "the log holds more than 3,000 messages" in (read_session(path).problem or "")
