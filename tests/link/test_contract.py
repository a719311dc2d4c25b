"""One behaviour suite over every `RobotLink`: the fake robot in simulated time (`SimLink`),
the same robot in real time behind pyserial (`fakebot://`) and behind a real pseudo-terminal
path, and a real Boe-Bot when ``GPIBOT_TEST_PORT`` names its port (python-can's back-to-back
pattern: the contract the fakes pass is the one the hardware must pass).

    GPIBOT_TEST_PORT=/dev/rfcomm0 python -m pytest tests/link/test_contract.py

On real hardware the wheels turn briefly (800/700 for a few frames), then stop: lift the
robot off the floor. The waits are the link's own (`wait_acks`, `handshake`): simulated time
for `SimLink`, a condition the I/O thread signals for `Link`; nothing sleeps.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

import pytest
from testkit import require_pty

from gpibot.link import protocol as p
from gpibot.link.api import RobotLink
from gpibot.link.fakebot import FakeBot
from gpibot.link.link import Link
from gpibot.link.ptyserver import PtyServer
from gpibot.link.sim import SimLink

PORT = os.environ.get("GPIBOT_TEST_PORT")
WAIT_S = 5.0  # a generous bound for a loaded machine or Bluetooth; waits end at the event


def _pty_link() -> Iterator[RobotLink]:
    require_pty()
    server = PtyServer(FakeBot(start=time.monotonic()))
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    link = Link.open(server.path)
    try:
        yield link
    finally:
        link.close()
        server.stop_event.set()
        thread.join(timeout=5)
        server.close()


@pytest.fixture(params=["sim", "fakebot", "pty", "hardware"])
def link(request: pytest.FixtureRequest) -> Iterator[RobotLink]:
    kind = request.param
    if kind == "sim":
        sim = SimLink(FakeBot())
        yield sim
        sim.close()
    elif kind == "fakebot":
        with Link.open("fakebot://") as real:
            yield real
    elif kind == "pty":
        yield from _pty_link()
    else:
        if not PORT:
            pytest.skip("no robot: set GPIBOT_TEST_PORT=/dev/rfcomm0 (or COM5, ...) to run "
                        "the link contract against real hardware")
        with Link.open(PORT) as real:
            yield real


def _drive(link: RobotLink, left: int, right: int, frames: int, frame_id: int = 0) -> None:
    acked = link.stats.frames_acked
    link.send(left, right, frame_id=frame_id)
    assert link.wait_acks(acked + frames, timeout_s=WAIT_S), link.stats.as_dict()


def test_handshake_speaks_our_protocol(link: RobotLink) -> None:
    assert link.connected and link.error is None
    assert link.handshake() == p.VERSION
    assert link.robot is not None


def test_a_command_is_applied_and_acknowledged_with_its_frame(link: RobotLink) -> None:
    link.handshake()
    _drive(link, 800, 700, 3, frame_id=17)
    acks = link.acks()
    assert acks and all(a.t_ack >= a.t_sent for a in acks)
    ours = [a for a in acks if a.frame_id == 17]
    assert ours and (ours[-1].left, ours[-1].right) == (800, 700)
    later = link.acks()  # drained: only acknowledgements that arrived since
    assert all(a.t_ack >= acks[-1].t_ack for a in later)


def test_stats_is_a_snapshot(link: RobotLink) -> None:
    link.handshake()
    _drive(link, 760, 740, 4)
    before = link.stats
    count = before.frames_acked
    _drive(link, 760, 740, 2)
    assert before.frames_acked == count < link.stats.frames_acked
    link.reset_stats()
    assert link.stats.frames_acked < count  # counting again from zero


def test_stop_commands_750(link: RobotLink) -> None:
    link.handshake()
    _drive(link, 800, 700, 2)
    link.stop()
    # Commands already on their way are acknowledged first, then the stop.
    assert link.wait_acks(link.stats.frames_acked + 3, timeout_s=WAIT_S)
    last = link.acks()[-1]
    assert (last.left, last.right) == (p.PULSE_STOP, p.PULSE_STOP)


def test_close_stops_the_robot_and_is_idempotent(link: RobotLink) -> None:
    link.handshake()
    _drive(link, 800, 700, 2)
    link.close()
    last = link.acks()[-1]
    assert (last.left, last.right) == (p.PULSE_STOP, p.PULSE_STOP)
    assert not link.connected
    link.close()


def test_wait_acks_gives_up_after_its_timeout(link: RobotLink) -> None:
    link.handshake()
    assert not link.wait_acks(link.stats.frames_acked + 10**6, timeout_s=0.2)


def test_trims_read_back_and_storing_them_again_changes_nothing(link: RobotLink) -> None:
    """A TRIM query, then a store of the very trims it reported: on a real robot this writes
    nothing to its EEPROM (the firmware writes only a trim that changed)."""
    if link.handshake() < p.TRIMS_SINCE:
        pytest.skip("the robot's firmware has no TRIM frame (protocol version 2)")
    held = link.store_trims(None, None, timeout_s=WAIT_S)
    assert all(abs(t) <= p.TRIM_MAX for t in held.trims)
    assert link.store_trims(*held.trims, timeout_s=WAIT_S) == held
    _drive(link, p.PULSE_STOP, p.PULSE_STOP, 2)  # commands flow again afterwards
