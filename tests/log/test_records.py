"""Every record builder of `gpibot.log.records` against its topic's JSON schema
(`gpibot.log.schemas`): the payload validates, has exactly the schema's properties, and its
TypedDict declares exactly those keys. (`tests/test_log_records.py` checks a whole logged
session the same way.)"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, get_type_hints

import jsonschema
import numpy as np
import pytest

from gpibot.control.unicycle import UnicycleController
from gpibot.jsonout import plain
from gpibot.link import protocol as p
from gpibot.link.core import Ack, LinkStats
from gpibot.log import records
from gpibot.log import schemas as topics
from gpibot.loop.config import RunConfig
from gpibot.vision.pipeline import Measurement

RECORD_TYPES: dict[str, type] = {
    topics.FRAME: records.FrameRecord, topics.MEASUREMENT: records.MeasurementRecord,
    topics.CONTROL_INPUT: records.ControlInputRecord, topics.COMMAND: records.CommandRecord,
    topics.ESTIMATE: records.EstimateRecord, topics.REFERENCE: records.ReferenceRecord,
    topics.TRUTH: records.TruthRecord, topics.LINK_ACK: records.LinkAckRecord,
    topics.LINK_STATS: records.LinkStatsRecord, topics.EVENT: records.EventRecord,
}
"""Each topic's record type; the image channel is Foxglove's own, written by the writer."""


def _built() -> list[tuple[str, Mapping[str, Any]]]:
    """One payload from every builder, on inputs of the kinds the loop gives them."""
    cfg = RunConfig()
    cmd = UnicycleController(cfg.controller, cfg.trajectory.build()).step(0.0, (0.75, 0.75),
                                                                         0.05)
    found = Measurement(1.0, 7, (0.75, 0.74), 0.1, (170.5, 140.25), 3)
    lost = Measurement(1.1, 8, None, None, None, None, "no marker")
    stats = LinkStats(frames_sent=12, frames_acked=3, robot_timeouts=1)
    ack = Ack(4, 7, 760, 740, 1.0, 1.03, p.Status(4, 0))
    return [
        (topics.FRAME, records.frame_payload(7, 1.0, 1.03, 1.031, 1.035, 1.036, 1.037, 1)),
        (topics.MEASUREMENT, records.measurement_payload(7, found)),
        (topics.MEASUREMENT, records.measurement_payload(8, lost)),
        (topics.CONTROL_INPUT, records.control_input_payload(7, 0.0, (0.75, 0.74), 0.05,
                                                             False)),
        (topics.CONTROL_INPUT, records.control_input_payload(8, 0.03, None, 0.05, True)),
        (topics.COMMAND, records.command_payload(7, cmd)),
        (topics.ESTIMATE, records.estimate_payload(7, 0.0, cmd.position, cmd.velocity)),
        (topics.REFERENCE, records.reference_payload(7, 0.0, cmd.reference)),
        (topics.TRUTH, records.truth_payload(7, 1.0, (0.75, 0.75, 0.0))),
        (topics.LINK_ACK, records.ack_payload(ack)),
        (topics.LINK_ACK, records.ack_payload(Ack(5, None, 750, 750, 1.1, 1.12,
                                                  p.Status(5, 0)))),
        (topics.LINK_STATS, records.link_stats_payload(2.0, stats, True)),
        (topics.EVENT, records.event_payload(0.5, "go", "go: rose, 30 s", {"x": [1.0]})),
    ]


def test_every_topic_but_the_video_has_a_builder_here() -> None:
    assert {topic for topic, _ in _built()} == set(topics.SCHEMAS) - {topics.IMAGE}
    assert set(RECORD_TYPES) == set(topics.SCHEMAS) - {topics.IMAGE}


@pytest.mark.parametrize("topic, payload", _built(), ids=lambda v: v if isinstance(v, str)
                         else "")
def test_each_builder_fits_its_schema_exactly(topic: str, payload: Mapping[str, Any]) -> None:
    schema = topics.SCHEMAS[topic]
    message = plain(dict(payload))  # as the writer encodes it
    errors = sorted(jsonschema.Draft202012Validator(schema).iter_errors(message), key=str)
    assert not errors, f"{topic}: {errors[0].message}"
    assert set(payload) == set(schema["properties"]), topic
    assert not any(isinstance(v, np.generic) for v in payload.values()), topic


def test_each_record_type_declares_its_schemas_properties() -> None:
    for topic, kind in RECORD_TYPES.items():
        assert set(get_type_hints(kind)) == set(topics.SCHEMAS[topic]["properties"]), topic


GROUP_RECORD_TYPES: dict[str, type] = {
    topics.ROBOT_SAFETY: records.SafetyRecord, topics.GROUP_SAFETY: records.GroupSafetyRecord,
}


def test_group_builders_fit_their_schemas_exactly() -> None:
    built = {topics.ROBOT_SAFETY: records.safety_payload(7, 0.25, (0.1, 0.5), (0.05, -0.2)),
             topics.GROUP_SAFETY: records.group_safety_payload(7, 1.0, 2, 0.0004, 0.26)}
    assert set(built) == set(topics.GROUP_SCHEMAS) == set(GROUP_RECORD_TYPES)
    for topic, payload in built.items():
        schema = topics.GROUP_SCHEMAS[topic]
        jsonschema.Draft202012Validator.check_schema(schema)
        errors = list(jsonschema.Draft202012Validator(schema).iter_errors(plain(dict(payload))))
        assert not errors, f"{topic}: {errors[0].message}"
        assert set(payload) == set(schema["properties"]), topic
        assert set(get_type_hints(GROUP_RECORD_TYPES[topic])) == set(schema["properties"])
    assert built[topics.GROUP_SAFETY]["solve_ms"] == pytest.approx(0.4)


def test_robot_topics_name_each_robot_and_one_robot_keeps_todays() -> None:
    assert topics.robot_topic(topics.COMMAND, None) == "/command"
    assert topics.robot_topic(topics.COMMAND, 2) == "/robots/2/command"
    assert topics.robot_of("/robots/12/link/ack") == (12, "/link/ack")
    assert topics.robot_of("/link/ack") == (None, "/link/ack")
    assert topics.session_schemas(1) == topics.SCHEMAS
    group = topics.session_schemas(3)
    assert "/robots/3/safety" in group and "/group/safety" in group
    assert "/event" in group and "/camera/image" in group and "/command" not in group
    assert "/robots/1/event" not in group and "/robots/4/command" not in group
    assert all(topics.schema_of(t) is s for t, s in group.items())
    assert topics.schema_of("/robots/2/event") is None and topics.schema_of("/safety") is None
