"""The simulated robots in a child process: the firmware behind a loopback socket, the
poses asked in one round trip, and a child that ends with the bench or its parent."""

from __future__ import annotations

import math
import multiprocessing as mp
import select
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest
from testkit import SHORT_RUN, poll

from gpibot.clock import now
from gpibot.link.core import LinkConfig, LinkCore
from gpibot.link.fakebot import FakeBot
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
        # alone (the servos creep at the stop pulse): the same robots here agree.
        t = now()
        remote = robots.poses(t)
        local = LocalRobots(robot_specs(cfg, STARTS), now, t0)
        for robot in local.robots:
            robot.bot.run_until(t)
        assert np.allclose(remote, local.poses(t), rtol=0, atol=1e-9)
        assert remote != [spec.start for spec in robot_specs(cfg, STARTS)]  # it crept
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


def _served(step_s: float) -> tuple[list[Any], ...]:
    """A fake robot served as the robots' process serves it: run to now only when a byte
    of the host's arrives, a byte it scheduled is complete, or `step_s` has passed since
    it last ran; its host (a `LinkCore`, 1 ms away each way) on its own, at its deadlines
    and the robot's bytes' arrivals. A handshake, then commands at 30 fps for 2 s. The
    robot's pulses and the commands it applied, and the host's acknowledgements, each with
    its time. The host is silent from 0.8 to 1 s: the robot replies on its own then."""
    bot, core = FakeBot(), LinkCore(LinkConfig())
    to_host: list[tuple[float, int]] = []
    to_bot: list[tuple[float, bytes]] = []
    t, ran, frame = 0.0, 0.0, 0
    core.handshake(t)
    acks = []
    while t < 2.0:
        due = bot.next_output_time()
        robot_t = min(ran + step_s, math.inf if due is None else due,
                      to_bot[0][0] if to_bot else math.inf)
        t = max(t, min(robot_t, core.next_deadline(), to_host[0][0] if to_host else math.inf,
                       (frame + 1) / 30 if core.version is not None else math.inf))
        if t == robot_t:
            while to_bot and to_bot[0][0] <= t:
                bot.receive(*reversed(to_bot.pop(0)))
            to_host += [(when + 0.001, b) for when, b in bot.run_until(t)]
            ran = t
        arrived = bytes(b for when, b in to_host if when <= t)
        to_host = [(when, b) for when, b in to_host if when > t]
        if arrived:
            core.receive(arrived, t)
        if t >= (frame + 1) / 30 and core.version is not None:
            frame += 1
            core.command(700 + frame % 100, 800 - frame % 100, frame, t)
        out = core.poll(t)
        if out and not 0.8 <= t < 1.0:  # then the host is silent: the robot times out
            to_bot.append((t + 0.001, out))
        acks += core.acks
        core.acks.clear()
    return list(bot.pulses), list(bot.applied), acks


@pytest.mark.parametrize("step_s", [0.0031, remote_robots.POLL_S])
def test_a_robot_served_less_often_does_the_same_to_the_byte(step_s: float) -> None:
    """The robots' process runs a robot only when it has bytes in or due, or every 5 ms
    (`remote_robots.POLL_S`), not whenever any robot wakes it: served so, a robot pulses
    and applies the same commands at the same times, and is acknowledged the same, as
    one run every 0.5 ms."""
    fine, coarse = _served(0.0005), _served(step_s)
    assert len(fine[0]) > 60 and len(fine[1]) > 30 and len(fine[2]) > 30  # it drove
    assert fine == coarse
