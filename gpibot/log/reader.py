"""Reading a session log back, tolerant of a file cut short or damaged.

A session killed with SIGKILL leaves an MCAP file without its summary and footer, and
possibly with a half-written last record. `read_session` walks the records from the start,
checking each record's length against the bytes that remain, so it reads every complete
record and stops at the first one that is cut short or whose framing is damaged. A chunk
whose contents fail their CRC or do not decompress is skipped and counted, and reading goes
on with the next record. `Session.problem` says what was wrong and where; an intact file
has none.

Untrusted input has bounds: a chunk may hold at most `MAX_CHUNK_BYTES` decompressed (and
must decompress to the size it claims, read through a bounded stream, so a small
"compression bomb" never expands in memory), a message at most `MAX_MESSAGE_BYTES`, the whole
log at most `MAX_INFLATION` times the file's size decompressed, and `MAX_MESSAGES` decoded
messages per robot (a group's log: each robot's ``/robots/K/...`` topics, and the topics the
robots share, each have their own `MAX_MESSAGES`; at most `MAX_LOG_MESSAGES` in all).
Every payload must fit its channel's JSON schema (`gpibot.log.schemas`). A breach of any
of these, like a payload nested too deep to decode or memory running out, ends the
reading there, with the reason (topic, frame, byte) in `Session.problem`: what came before
is kept, and the caller can tell the log was not read whole.

Files that are not MCAP, or MCAP files that gpibot did not write, raise `LogError` with a
message saying what the file is.
"""

from __future__ import annotations

import functools
import json
import struct
from collections import defaultdict
from collections.abc import Callable, Container, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import fastjsonschema
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata
from mcap.stream_reader import get_chunk_data_stream

from gpibot.log.schemas import robot_of, schema_of
from gpibot.log.writer import CHANNEL_MAP, PROFILE, LogError

MAGIC = b"\x89MCAP0\r\n"
_KNOWN = {int(op) for op in Opcode}

MAX_CHUNK_BYTES = 128 << 20
"""Largest decompressed chunk read, bytes (the writer closes one every 0.5 s: about 1 MB
with video)."""
MAX_MESSAGE_BYTES = 16 << 20
"""Largest message read, bytes (a camera frame, as base64 JPEG, is about 50 kB)."""
MAX_INFLATION = 100
"""The whole log decompresses to at most this many times its file size (plus one chunk);
gpibot's logs decompress to 2 to 10 times."""
MAX_MESSAGES = 350_000
"""Most messages decoded for one robot, and for the topics a group's robots share: about 20
minutes at 30 frames/s with every channel (the camera's aside, about 9.5 messages a frame
per robot), whatever the number of robots. 600,000 took 610 MB and 13 CPU s to read
(tools/crafted_files_bench.py), this about 360 MB and 8 s, within replay's bounds of 500 MB
and 10 s: a crafted file cannot get more by piling messages on one topic. A group's log
takes that per robot it holds, the price of replaying a long class session."""
MAX_LOG_MESSAGES = 16 * MAX_MESSAGES
"""Most messages decoded from one log, whatever robots it claims: 16 robots' worth (the
largest group measured, docs/vision.md)."""

_VALIDATORS: dict[str, Callable[[Any], Any]] = {}
"""Topic -> compiled schema, as topics are met (a group's log has N copies of each)."""


def _validator(topic: str) -> Callable[[Any], Any] | None:
    if topic not in _VALIDATORS:
        schema = schema_of(topic)
        if schema is None:
            return None
        _VALIDATORS[topic] = fastjsonschema.compile(schema)
    return _VALIDATORS[topic]


@functools.lru_cache(maxsize=4096)
def _robot(topic: str) -> int | None:
    """The robot whose budget a message on `topic` counts against (`robot_of`), once per
    topic: it is asked for every message."""
    return robot_of(topic)[0]


class _StopReadingError(Exception):
    """A bound was reached or a payload is wrong: the reading stops here, for this reason."""


@dataclass
class Session:
    """What a session log holds.

    messages: topic -> list of decoded JSON payloads in log order; times_ns: topic -> their
    log times (ns since the epoch). attachments: name -> bytes; metadata: name -> dict.
    problem: None for an intact file, else what stopped or disturbed the reading;
    bytes_read / file_size: how far the intact part goes; damaged_chunks: chunks skipped.
    """

    path: Path
    profile: str = ""
    library: str = ""
    messages: dict[str, list[dict[str, Any]]] = field(default_factory=lambda: defaultdict(list))
    times_ns: dict[str, list[int]] = field(default_factory=lambda: defaultdict(list))
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    problem: str | None = None
    complete: bool = False
    bytes_read: int = 0
    file_size: int = 0
    damaged_chunks: int = 0

    def topic(self, name: str) -> list[dict[str, Any]]:
        """The payloads on topic `name` (empty if none)."""
        return self.messages.get(name, [])

    def config_text(self) -> str:
        """The resolved configuration the session ran with (YAML text)."""
        data = self.attachments.get("config.yaml")
        if data is None:
            raise LogError(f"{self.path}: the log has no config.yaml attachment; it was cut "
                           "before its first second, or not written by `gpibot run`")
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise LogError(f"{self.path}: config.yaml attachment: byte {exc.start} "
                           f"(0x{data[exc.start]:02x}) is not UTF-8 text; the log is "
                           "damaged") from None


def read_session(path: str | Path, topics: Container[str] | None = None,
                 progress: Callable[[int, int], None] | None = None) -> Session:
    """Read the session log at `path`; `topics` limits which messages are decoded.

    `progress(bytes_done, bytes_total)` is called as the file is read. Raises `LogError`
    for a file that is missing, not MCAP, or not a gpibot session. Damage and breached
    bounds end the reading with `Session.problem` set (the module docstring).
    """
    path = Path(path)
    data = _read_mcap(path)
    session = Session(path=path, file_size=len(data))
    reading = _Reading(session, topics, MAX_CHUNK_BYTES + MAX_INFLATION * len(data))
    last_report = 0
    for pos, opcode, body in _records(session, data):
        try:
            _read_record(reading, pos, opcode, ReadDataStream(BytesIO(body)), len(body))
        except (McapError, ValueError, struct.error, UnicodeDecodeError) as exc:
            session.problem = session.problem or (
                f"damaged: the record at byte {pos} could not be decoded ({exc})")
        except _StopReadingError as exc:
            session.problem = f"{exc}; read up to there (byte {pos} of {len(data)})"
            session.bytes_read = pos
            break
        except (MemoryError, RecursionError) as exc:
            session.problem = (f"the record at byte {pos} is too large or deep to read "
                               f"({type(exc).__name__}); read up to there")
            session.bytes_read = pos
            break
        if not session.profile:
            raise LogError(f"{path}: an MCAP file that does not start with a header record; "
                           "not a gpibot session log")
        if progress is not None and pos - last_report > 1 << 20:
            last_report = pos
            progress(pos, len(data))
    if not session.profile:
        raise LogError(f"{path}: an MCAP file with no records; the session was cut short "
                       "before it started")
    if progress is not None:
        progress(len(data), len(data))
    return session


@dataclass
class _Reading:
    """What reading one log keeps besides the session: channels, budgets."""

    session: Session
    topics: Container[str] | None
    inflation_left: int  # bytes that chunks may still decompress to
    channels: dict[int, str] = field(default_factory=dict)
    messages: int = 0
    per_robot: dict[int | None, int] = field(default_factory=lambda: defaultdict(int))
    """Messages decoded per robot (None: the one robot's log, or a group's shared topics)."""


def _read_mcap(path: Path) -> bytes:
    """The bytes of the file at `path`, which must start as an MCAP file does."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc}") from None
    if not data.startswith(MAGIC):
        head = data[:8]
        what = "an empty file" if not data else f"a file starting with {head!r}"
        raise LogError(f"{path}: not an MCAP session log ({what}); `gpibot replay` reads the "
                       ".mcap files that `gpibot run --log` writes")
    return data


def _read_record(reading: _Reading, pos: int, opcode: int, stream: ReadDataStream,
                 size: int) -> None:
    """Take one top-level record (at byte `pos`, `size` bytes) into the session. A damaged
    chunk is counted and skipped; other damage raises for the caller to note."""
    session = reading.session
    if opcode == Opcode.HEADER:
        header = Header.read(stream)
        session.profile, session.library = header.profile, header.library
        if header.profile != PROFILE:
            raise LogError(f"{session.path}: an MCAP file, but not a gpibot session log "
                           f"(profile {header.profile!r}, written by {header.library!r})")
    elif opcode == Opcode.CHUNK:
        try:
            for r in _chunk_records(reading, Chunk.read(stream), pos):
                _take(reading, r, f"in the chunk at byte {pos}")
        except (McapError, ValueError, struct.error, zstandard.ZstdError) as exc:
            session.damaged_chunks += 1
            session.problem = session.problem or (
                f"damaged: the chunk at byte {pos} was skipped from there ({exc})")
    elif opcode == Opcode.CHANNEL:
        _take(reading, Channel.read(stream), f"at byte {pos}")
    elif opcode == Opcode.MESSAGE:
        _take(reading, Message.read(stream, size), f"at byte {pos}")
    elif opcode == Opcode.ATTACHMENT:
        a = Attachment.read(stream)
        session.attachments[a.name] = bytes(a.data)
    elif opcode == Opcode.METADATA:
        m = Metadata.read(stream)
        session.metadata[m.name] = dict(m.metadata)
    elif opcode == Opcode.FOOTER:
        session.complete = True


def _chunk_records(reading: _Reading, chunk: Chunk, pos: int) -> Iterator[Any]:
    """The channels and messages in `chunk` (at byte `pos`), decompressed within the bounds,
    one at a time: mcap's `breakup_chunk` makes them all first, and a chunk of tiny
    messages then holds hundreds of megabytes of records before the message bound is
    reached."""
    claimed = chunk.uncompressed_size
    if claimed > min(MAX_CHUNK_BYTES, reading.inflation_left):
        raise _StopReadingError(f"the chunk at byte {pos} claims {claimed:,} bytes decompressed, "
                           f"more than a gpibot log holds (a chunk at most "
                           f"{MAX_CHUNK_BYTES:,}, the whole log {MAX_INFLATION} times its "
                           f"size)")
    if chunk.compression == "zstd":
        with zstandard.ZstdDecompressor().stream_reader(chunk.data) as r:
            data = r.read(claimed + 1)  # one more: a chunk that holds more than it claims
        if len(data) != claimed:
            raise ValueError(f"it decompresses to {'more' if len(data) > claimed else 'less'} "
                             f"than the {claimed:,} bytes it claims")
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"compression {chunk.compression[:20]!r}; gpibot writes zstd")
    reading.inflation_left -= len(data)
    plain = Chunk(message_start_time=chunk.message_start_time,
                  message_end_time=chunk.message_end_time, uncompressed_size=len(data),
                  uncompressed_crc=chunk.uncompressed_crc, compression="", data=data)
    stream, length = get_chunk_data_stream(plain, validate_crc=True)
    while stream.count < length:
        opcode, size = stream.read1(), stream.read8()
        if opcode == Opcode.CHANNEL:
            yield Channel.read(stream)
        elif opcode == Opcode.MESSAGE:
            yield Message.read(stream, size)
        else:
            stream.read(size)


def _take(reading: _Reading, record: Any, where: str) -> None:
    session = reading.session
    if isinstance(record, Channel):
        reading.channels[record.id] = record.topic
    elif isinstance(record, Message):
        topic = reading.channels.get(record.channel_id) or session.metadata.get(
            CHANNEL_MAP, {}).get(str(record.channel_id))
        if topic is None or (reading.topics is not None and topic not in reading.topics):
            return
        validate = _validator(topic)
        if validate is None:
            session.problem = session.problem or (
                f"messages on {topic[:80]!r}, not a gpibot channel, were skipped")
            return
        if len(record.data) > MAX_MESSAGE_BYTES:
            raise _StopReadingError(f"the message {where} on {topic} holds {len(record.data):,} "
                               f"bytes, more than the {MAX_MESSAGE_BYTES:,} of any gpibot "
                               "message")
        robot = _robot(topic)
        if reading.per_robot[robot] >= MAX_MESSAGES:
            whose = "the log" if robot is None else f"robot {robot}'s topics"
            raise _StopReadingError(f"{whose} hold{'s' if robot is None else ''} more than "
                                    f"{MAX_MESSAGES:,} messages, more than gpibot reads for "
                                    "one robot")
        if reading.messages >= MAX_LOG_MESSAGES:
            raise _StopReadingError(f"the log holds more than {MAX_LOG_MESSAGES:,} messages, "
                                    "more than gpibot reads from one log")
        try:
            payload = json.loads(record.data)
        except (ValueError, UnicodeDecodeError):
            session.problem = session.problem or f"an undecodable message on {topic} was skipped"
            return
        except RecursionError:
            raise _StopReadingError(f"the message {where} on {topic} is nested too deep to "
                               "decode") from None
        try:
            validate(payload)
        except fastjsonschema.JsonSchemaValueException as exc:
            frame = payload.get("frame") if isinstance(payload, dict) else None
            which = f", frame {frame}" if isinstance(frame, int) else ""
            raise _StopReadingError(f"damaged: the message {where} on {topic}{which} does not fit "
                               f"its schema ({exc.message})") from None
        reading.messages += 1
        reading.per_robot[robot] += 1
        session.messages[topic].append(payload)
        session.times_ns[topic].append(record.log_time)


def _records(session: Session, data: bytes) -> Iterator[tuple[int, int, bytes]]:
    """The complete, well-framed records from the start: (offset, opcode, body). Sets
    `session.bytes_read` to where they end and `session.problem` if that is before the
    closing magic."""
    pos = len(MAGIC)
    size = len(data)
    while pos < size:
        session.bytes_read = pos
        if size - pos == len(MAGIC) and data[pos:] == MAGIC:
            session.bytes_read = size
            return
        if size - pos < 9:
            session.problem = f"truncated: {size - pos} stray bytes at byte {pos} of {size}"
            return
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if opcode not in _KNOWN:
            session.problem = (f"damaged: unknown record type 0x{opcode:02x} at byte {pos} "
                               f"of {size}; read up to there")
            return
        if pos + 9 + length > size:
            session.problem = (f"truncated: the record at byte {pos} needs {length} bytes, "
                               f"{size - pos - 9} remain (the session was cut short)")
            return
        yield pos, opcode, data[pos + 9:pos + 9 + length]
        pos += 9 + length
    session.bytes_read = pos
    if not session.complete:
        session.problem = session.problem or "truncated: no footer (the session was cut short)"
