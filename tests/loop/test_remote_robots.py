"""The simulated robots in a child process: the firmware behind a loopback socket, the
poses asked in one round trip, and a child that ends with the bench or its parent."""

from __future__ import annotations

import multiprocessing as mp
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
from testkit import SHORT_RUN, poll

from gpibot.clock import now
from gpibot.link.link import Link
from gpibot.loop import remote_robots
from gpibot.loop.config import RunConfig, load_run_config, with_robots
from gpibot.loop.remote_robots import RemoteRobots
from gpibot.loop.session import open_bench, references, run_session
from gpibot.loop.sim_robots import LocalRobots, robot_specs
from gpibot.loop.simulated_bench import SimBench

REPO = Path(__file__).resolve().parents[2]
STARTS = [(0.4, 0.5, 0.0), (1.1, 0.9, 1.0)]


def _ours() -> list[str]:
    """The bench's child processes of this process still running."""
    return [p.name for p in mp.active_children() if p.name in ("gpibot-robots",
                                                               "gpibot-render")]


def test_each_robot_speaks_the_firmware_protocol_on_its_socket() -> None:
    cfg = RunConfig()
    t0 = now()
    robots = RemoteRobots(robot_specs(cfg, STARTS), 0, t0)
    try:
        assert all(u.startswith("socket://127.0.0.1:") for u in robots.urls)
        assert len(set(robots.urls)) == 2
        robots.wait_ready()
        # Untouched by any host, the robots' firmware and plants are a function of time
        # alone (the servos creep at the stop pulse): the same robots here agree. The child
        # runs its robots on to its own now between requests and never back, so the pose it
        # gives for t is the pose at some time from t to when the answer came: between the
        # same robots' poses at those two times (the creep is steady over that while).
        t = now()
        remote = np.array(robots.poses(t))
        answered = now()
        local = LocalRobots(robot_specs(cfg, STARTS), now, t0)
        ends = []
        for when in (t, answered):
            for robot in local.robots:
                robot.bot.run_until(when)
            ends.append(np.array(local.poses(when)))
        low, high = np.minimum(*ends) - 1e-9, np.maximum(*ends) + 1e-9
        assert ((low <= remote) & (remote <= high)).all(), (remote, ends)
        assert (remote != np.array([spec.start for spec in robot_specs(cfg, STARTS)])).any()
        local.close()
        link = Link.open(robots.urls[1], cfg.link, clock=now)
        try:
            assert link.handshake(timeout_s=20) == 3  # the shipped firmware's version
            link.stop()
            assert link.wait_acks(3, timeout_s=20)
        finally:
            link.close()
    finally:
        robots.close()
    assert not robots.alive


def test_a_simulated_disconnect_drops_the_connection() -> None:
    cfg = load_run_config(None, ("sim.faults.disconnect_every_s=0.3",
                                 "sim.faults.disconnect_for_s=0.3"))
    robots = RemoteRobots(robot_specs(cfg, STARTS[:1]), 0, now())
    try:
        robots.wait_ready()
        port = int(robots.urls[0].rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=30) as conn:
            # The robot talks until the link goes down; then the child closes the
            # connection, as an eb500 losing its Bluetooth link does.
            poll("the connection closed by the robot", lambda: conn.recv(4096) == b"", 30)
    finally:
        robots.close()
    assert not robots.alive


def test_a_real_time_group_session_runs_and_its_children_end_with_it() -> None:
    cfg = with_robots(load_run_config(None, (*SHORT_RUN, "duration_s=2", "group.kind=phase",
                                             "trajectory.kind=circle", "log.path=''",
                                             "link.handshake_timeout_s=10",
                                             "safety.lost_link_s=2")), 3)
    bench = open_bench(cfg, references(cfg))
    assert isinstance(bench, SimBench) and "gpibot-robots" in _ours()
    result = run_session(cfg, bench=bench)
    s = result.summary.to_json()
    assert result.reason == "finished: 2 s", result.reason
    for robot in s["robots"]:
        assert robot["fault"] is None and robot["frames"] > 0
        assert robot["link"]["frames_acked"] > 0
    assert poll("the bench's children gone", lambda: not _ours(), 10)


def test_the_children_end_when_the_parent_is_killed() -> None:
    parent = subprocess.Popen(
        [sys.executable, "-c",
         "import sys\n"
         "from gpibot.clock import now\n"
         "from gpibot.loop.config import RunConfig\n"
         "from gpibot.loop.remote_robots import RemoteRobots\n"
         "from gpibot.loop.sim_robots import robot_specs\n"
         "robots = RemoteRobots(robot_specs(RunConfig(), [(0.5, 0.5, 0)]), 0, now())\n"
         "robots.wait_ready()\n"
         "print(robots.pid, flush=True)\n"
         "sys.stdin.read()\n"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert parent.stdout is not None
        child = psutil.Process(int(parent.stdout.readline()))
        helpers = psutil.Process(parent.pid).children(recursive=True)
        assert child in helpers and child.is_running()
        parent.kill()
        parent.wait(timeout=10)
        _, alive = psutil.wait_procs(helpers, timeout=30)
        assert not alive, alive
    finally:
        parent.kill()
        if parent.stdin is not None:
            parent.stdin.close()
        if parent.stdout is not None:
            parent.stdout.close()


@pytest.mark.skipif(remote_robots._RX_STAMP is None, reason="no kernel receive timestamps")
def test_the_hosts_bytes_are_stamped_when_they_arrived_not_when_read() -> None:
    # Linux turns receive stamping on for the whole stack some time after the first socket
    # asks: a kernel worker flips a static key, and on a loaded machine that worker may wait
    # its turn for seconds. Until then bytes come unstamped and are taken at the read time,
    # which is what a robot's socket does in its first moments too. So bytes are sent, a
    # few milliseconds apart to leave the worker the CPU, until one comes stamped.
    with socket.create_server(("127.0.0.1", 0)) as listener, \
            socket.create_connection(listener.getsockname()) as host:
        robot, _ = listener.accept()
        with robot:
            remote_robots._stamp_arrivals(robot)
            give_up = now() + 20.0
            stamped = False
            while not stamped and now() < give_up:
                select.select([robot], [], [], 0.005)
                wall = time.time() - now()
                sent = now()
                host.sendall(b"\xa5frame")
                select.select([robot], [], [], 10)
                readable = now()
                _, ancillary, _, _ = robot.recvmsg(64, socket.CMSG_SPACE(16), socket.MSG_PEEK)
                stamped = bool(ancillary)
                # Read as if the robots' process had been held up for a second.
                data, arrived = remote_robots._recv_stamped(robot, readable + 1.0)
                assert data == b"\xa5frame"
            stepped = abs(time.time() - now() - wall)
    if not stamped:
        pytest.skip("the kernel did not turn receive stamps on within 20 s")
    if stepped > 0.01:
        pytest.skip(f"the wall clock was stepped by {stepped:.3f} s during the test")
    assert sent - 0.005 <= arrived <= readable + 0.005
