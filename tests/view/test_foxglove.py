"""`gpibot run --foxglove`: the log's channels, live, over Foxglove's WebSocket protocol.

A client speaking the protocol (websocket-client) subscribes to every channel during a short
simulated run, of one robot and of a group; what it is advertised must be the log's
channels and schemas, and what it
receives must be messages the log holds, byte for byte."""

from __future__ import annotations

import json
import struct
import threading
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from testkit import SHORT_RUN

from gpibot.cli import cli
from gpibot.log import read_session
from gpibot.log.schemas import GROUP_SAFETY, SCHEMAS, robot_topic, session_schemas
from gpibot.loop.config import load_run_config, with_robots
from gpibot.loop.session import open_bench, references
from gpibot.view.serve import run_viewed

pytest.importorskip("foxglove", reason="the Foxglove SDK (pip install 'gpibot[foxglove]')")
websocket = pytest.importorskip("websocket", reason="websocket-client (a selenium dependency)")

SUBPROTOCOL = "foxglove.sdk.v1"


def _listen(url: str, got: dict[str, Any], ready: threading.Event, done: threading.Event
            ) -> None:
    # The start sequence can be silent for seconds (the renderer's process starting).
    ws = websocket.create_connection(url, subprotocols=[SUBPROTOCOL], timeout=30)
    try:
        channels: dict[int, dict[str, Any]] = {}
        while not done.is_set() or not ready.is_set():
            try:
                msg = ws.recv()
            except (websocket.WebSocketException, OSError):
                break
            if not msg:  # the server closing
                break
            if isinstance(msg, str):
                data = json.loads(msg)
                if data["op"] == "advertise":
                    channels.update({c["id"]: c for c in data["channels"]})
                    got["advertised"] = list(channels.values())
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": cid, "channelId": cid} for cid in channels]}))
                    ready.set()
            elif msg[0] == 1:  # message data: op, subscription id, log time (ns), payload
                sub, = struct.unpack_from("<I", msg, 1)
                got.setdefault("messages", []).append((channels[sub]["topic"], msg[13:]))
    finally:
        ws.close()


@pytest.mark.parametrize("robots", [1, 3])
def test_foxglove_streams_the_logs_channels(tmp_path: Path, robots: int) -> None:
    """One robot: today's topics, in real time. A group (in simulated time, the loop's
    messages as fast as it makes them): every robot's ``/robots/K/...`` topics and
    ``/group/safety``, as the log has them."""
    log = tmp_path / "s.mcap"
    cfg = load_run_config(None, (*SHORT_RUN, "duration_s=3", f"log.path='{log}'"))
    kwargs: dict[str, Any] = {}
    if robots > 1:
        cfg = with_robots(load_run_config(None, (
            *SHORT_RUN, "duration_s=3", "group.kind=phase", "trajectory.kind=circle",
            f"log.path='{log}'")), robots)
        kwargs["bench"] = open_bench(cfg, references(cfg), simulated_time=True)
    schemas = session_schemas(robots)
    lines: list[str] = []
    got: dict[str, Any] = {}
    ready, done = threading.Event(), threading.Event()
    listener: list[threading.Thread] = []

    def echo(line: str) -> None:
        lines.append(line)
        if line.startswith("foxglove: "):
            t = threading.Thread(target=_listen, args=(line.removeprefix("foxglove: "), got,
                                                       ready, done))
            t.start()
            listener.append(t)
            ready.wait(10)

    result = run_viewed(cfg, None, False, stop=threading.Event(), say=lambda m: None,
                        echo=echo, foxglove="127.0.0.1:0", **kwargs)
    done.set()
    listener[0].join(timeout=10)
    assert result.reason.startswith("finished")
    advertised = {c["topic"]: c for c in got["advertised"]}
    assert set(advertised) == set(schemas)
    if robots == 1:
        assert set(schemas) == set(SCHEMAS)
    for topic, schema in schemas.items():
        c = advertised[topic]
        assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
        assert c["schemaName"] == schema["title"] and json.loads(c["schema"]) == schema
    session = read_session(log)
    logged = {(topic, json.dumps(m, separators=(",", ":"))) for topic in schemas
              for m in session.topic(topic)}
    received = [(topic, json.dumps(json.loads(data), separators=(",", ":")))
                for topic, data in got["messages"]]
    topics = {topic for topic, _ in received}
    per_robot = [None] if robots == 1 else range(1, robots + 1)
    assert {robot_topic(t, k) for t in ("/command", "/measurement", "/estimate", "/reference")
            for k in per_robot} <= topics
    if robots > 1:
        assert GROUP_SAFETY in topics
    assert all(r in logged for r in received)


def test_foxglove_needs_a_log_and_loopback() -> None:
    runner = CliRunner()
    no_log = runner.invoke(cli, ["run", "--foxglove", "0", "--log", "", "--duration", "1"])
    assert no_log.exit_code == 2 and "there is no log" in no_log.output
    public = runner.invoke(cli, ["run", "--foxglove", "0.0.0.0:0", "--duration", "1"])
    assert public.exit_code == 2 and "--foxglove-public" in public.output


@pytest.fixture
def stream() -> Any:
    from gpibot.view.foxglove import FoxgloveStream

    s = FoxgloveStream("127.0.0.1", 0, ["https://app.foxglove.dev", "http://lab.example:8080"])
    try:
        yield s
    finally:
        s.close()


@pytest.mark.parametrize(("origin", "host"), [
    ("http://evil.example", None), ("null", None), ("https://app.foxglove.dev.evil.example", None),
    (None, "evil.example:{port}"), ("http://evil.example:{port}", "evil.example:{port}"),
])
def test_a_foreign_origin_or_host_is_refused(stream: Any, origin: str | None,
                                             host: str | None) -> None:
    """A web page elsewhere (or one whose name was made to resolve to 127.0.0.1) cannot
    watch the session: the handshake is answered 403 and no channel is advertised."""
    kwargs: dict[str, Any] = {"suppress_origin": origin is None}
    if origin is not None:
        kwargs["origin"] = origin.format(port=stream.port)
    if host is not None:
        kwargs["host"] = host.format(port=stream.port)
    with pytest.raises(websocket.WebSocketBadStatusException) as err:
        websocket.create_connection(stream.url, subprotocols=[SUBPROTOCOL], timeout=10,
                                    **kwargs)
    assert err.value.status_code == 403


@pytest.mark.parametrize("origin", ["https://app.foxglove.dev", "http://lab.example:8080",
                                    None])
def test_the_foxglove_app_and_listed_origins_connect(stream: Any, origin: str | None) -> None:
    kwargs: dict[str, Any] = {"suppress_origin": True} if origin is None else {"origin": origin}
    ws = websocket.create_connection(stream.url, subprotocols=[SUBPROTOCOL], timeout=10,
                                     **kwargs)
    try:
        info = json.loads(ws.recv())
        assert info["op"] == "serverInfo" and info["name"] == "gpibot"
    finally:
        ws.close()
