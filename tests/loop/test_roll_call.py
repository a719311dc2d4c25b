"""The roll call of a group's start sequence, on the simulated bench in simulated time: a
correct group passes, also on the hard camera, crossed ports (a pair, a 3-cycle) are named
with their fix, a robot whose servos have no power fails its own line, all before anything
drives; each tag's noise measured while held still; and the verdicts of what each port
moved, one line per fault."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from gpibot.config import ConfigError
from gpibot.errors import GpibotError
from gpibot.loop.config import RunConfig, check, load_run_config, with_robots
from gpibot.loop.roll_call import TAIL_MAX_S, TURN_S, PortMove, RollCallError, noise, verdicts
from gpibot.loop.session import RunResult, open_bench, references, run_session
from gpibot.loop.simulated_bench import SimTimeBench
from gpibot.vision.pipeline import Measurement

SHORT = ("sim.calibration=exact", "camera.fps=15", "duration_s=0.3", "settle_s=0",
         "safety.clutch_s=0.2", "camera.latency_s=0.04", "trajectory.kind=circle",
         "group.kind=phase", "log.path=''")


def _config(n: int, *settings: str) -> RunConfig:
    return with_robots(load_run_config(None, (*SHORT, *settings)), n)


def _run(cfg: RunConfig, said: list[str],
         prepare: Callable[[SimTimeBench], None] = lambda bench: None) -> RunResult:
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    prepare(bench)
    return run_session(cfg, bench=bench, say=said.append)


def _refused(cfg: RunConfig, prepare: Callable[[SimTimeBench], None] = lambda bench: None
             ) -> list[str]:
    """The roll call's lines for `cfg`; nothing drove."""
    said: list[str] = []
    with pytest.raises(RollCallError) as err:
        _run(cfg, said, prepare)
    assert not any(m.startswith("go:") for m in said)
    head, *lines = str(err.value).splitlines()
    assert "roll call" in head
    return lines


def test_a_correct_group_passes_and_the_roll_call_can_be_skipped() -> None:
    said: list[str] = []
    result = _run(_config(3), said)
    assert result.reason == "finished: 0.3 s"
    (call,) = [m for m in said if m.startswith("roll call")]
    assert "each port turned its own robot's tag" in call
    skipped: list[str] = []
    _run(_config(3, "group.roll_call=false"), skipped)
    assert not any(m.startswith("roll call") for m in skipped)


def test_a_group_on_the_hard_camera_passes_without_waiting_out_each_tail() -> None:
    """Four robots under the hard camera (seed 1): robot 2's tag, on the image's dim side
    as the light dips, is read by its pattern where AprilTag 3 loses it; the other tags'
    headings jump by up to 5 degrees now and then, which is no turn beside the port's own
    (the port's largest turn, each tag's running median), nor holds up the end of a port's
    turn (only the tags it moved are waited for)."""
    said: list[str] = []
    result = _run(_config(4, "sim.camera_preset=hard", "sim.seed=1", "camera.fps=30",
                          "safety.clutch_s=0.5", "duration_s=0.1"), said)
    assert result.reason == "finished: 0.1 s"
    (call,) = [m for m in said if m.startswith("roll call")]
    took = float(call.rsplit("(", 1)[1].split(" s)")[0])
    assert took < 4 * (2 * TURN_S + TAIL_MAX_S)


def test_a_crossed_pair_is_named_with_its_swap() -> None:
    (line,) = _refused(_config(3, "sim.port_drives=[3, 2, 1]"))
    assert line.startswith("robots 1 and 3: robots[0].port (fakebot://")
    assert "moved marker 2 (configured for robot 3)" in line
    assert "moved marker 0 (configured for robot 1)" in line
    assert line.endswith("robots[0].port and robots[2].port are crossed, or their "
                         "marker_id: swap them")


def test_a_three_cycle_is_named_with_the_fix_for_each_port() -> None:
    (line,) = _refused(_config(3, "sim.port_drives=[2, 3, 1]"))
    assert line.startswith("robots 1, 2, 3: ")
    assert "their ports are crossed in a cycle: set robots[1].port to robots[0].port's " \
           "value, robots[2].port to robots[1].port's value, robots[0].port to " \
           "robots[2].port's value" in line


def test_a_robot_with_unpowered_servos_fails_its_own_line() -> None:
    def unpower_robot_2(bench: SimTimeBench) -> None:
        bench.robots[1].bot.plant = None  # the Stamp runs, the servos drive nothing

    (line,) = _refused(_config(3), unpower_robot_2)
    assert line.startswith("robot 2: robots[1].port (fakebot://")
    assert "moved no tag" in line and "servos are unpowered" in line


def test_port_drives_is_validated() -> None:
    with pytest.raises(ConfigError, match=r"sim.port_drives: expected each robot's number "
                                          r"1..2 once"):
        load_run_config(None, ("sim.port_drives=[1, 1]",))
    with pytest.raises(ConfigError, match=r"--robots: sim.port_drives: .*1..3 once"):
        check(_config(3, "sim.port_drives=[2, 1]"), "--robots")  # as gpibot run does
    with pytest.raises(GpibotError, match=r"sim.port_drives: \[2, 1\] names 2 robots, the "
                                          r"bench has 1"):
        cfg = load_run_config(None, ("sim.port_drives=[2, 1]",))
        open_bench(cfg, references(cfg), simulated_time=True)


PORTS = ("/dev/ttyUSB0", "/dev/ttyUSB1", "/dev/ttyUSB2", "/dev/ttyUSB3")
MARKERS = (10, 11, 12, 13)


def _move(port: int, *moved: int, back: bool = True) -> PortMove:
    return PortMove(port, moved, (back,) * len(moved), (math.radians(12),) * len(moved))


def test_every_port_on_its_own_robot_has_no_verdict() -> None:
    assert verdicts([_move(k, k) for k in range(4)], MARKERS, PORTS) == []


def test_two_tags_a_tag_not_turned_back_and_a_chain_each_get_a_line() -> None:
    lines = verdicts([_move(0, 0, 1), _move(1, 1, back=False), _move(2, 3), _move(3)],
                     MARKERS, PORTS)
    assert lines[0] == ("robot 1: robots[0].port (/dev/ttyUSB0) moved 2 tags, marker 10 "
                        "(robot 1), marker 11 (robot 2): robots touching each other, or tags "
                        "on the wrong robots; part them, and check that each robot wears "
                        "one tag")
    assert lines[1].startswith("robot 2: robots[1].port (/dev/ttyUSB1) turned its tag "
                               "(marker 11) 12 deg, but it did not turn back")
    assert lines[2].startswith("robot 4: robots[3].port (/dev/ttyUSB3) moved no tag")
    # Port 3 moved robot 4's tag, and robot 4's port moved nothing: not a swap.
    assert lines[3] == ("robot 3: robots[2].port (/dev/ttyUSB2) moved marker 13 (configured "
                        "for robot 4), not its own marker 12: it belongs to robot 4 "
                        "(robots[3].port), or robot 3 wears the wrong tag")
    assert len(lines) == 4


def test_a_whole_permutation_gives_one_line_per_cycle() -> None:
    lines = verdicts([_move(0, 1), _move(1, 0), _move(2, 3), _move(3, 2)], MARKERS, PORTS)
    assert [line.split(":")[0] for line in lines] == ["robots 1 and 2", "robots 3 and 4"]


def _still(xy: tuple[float, float], headings: list[float]) -> list[list[Measurement]]:
    return [[Measurement(k / 30, k, xy, h, None, 0)] for k, h in enumerate(headings)]


def test_noise_is_the_rms_frame_to_frame_change_of_a_tag_held_still() -> None:
    (tag,) = noise(_still((0.5, 0.5), [0.0, 0.02, 0.0, 0.02, 0.0]))
    assert tag.heading_rad == pytest.approx(0.02) and tag.position_m == 0.0
    (wrapped,) = noise(_still((0.5, 0.5), [math.pi - 0.01, -math.pi + 0.01]))
    assert wrapped.heading_rad == pytest.approx(0.02)  # across +-pi, not 2 pi
    assert noise([]) == []


def test_a_tag_lost_during_the_roll_call_stops_the_start_naming_the_robot() -> None:
    cfg = _config(3, "safety.lost_tracking_s=0.3")
    bench = open_bench(cfg, references(cfg), simulated_time=True)
    assert isinstance(bench, SimTimeBench)
    said: list[str] = []

    def say(message: str) -> None:
        said.append(message)
        if message.startswith("robot 3 ") and "held still" in message:  # the clutch's end
            bench.hidden.add(1)

    result = run_session(cfg, bench=bench, say=say)
    assert result.safety_stop and not any(m.startswith("go:") for m in said)
    assert result.reason.startswith(f"lost robot 2 (marker 1, {bench.urls[1]}) during the "
                                    "roll call: no marker id 1")
