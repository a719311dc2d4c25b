"""Reading a session log back, tolerant of a file cut short or damaged.

A session killed with SIGKILL leaves an MCAP file without its summary and footer, and
possibly with a half-written last record. `read_session` walks the records from the start,
checking each record's length against the bytes that remain, so it reads every complete
record and stops at the first one that is cut short or whose framing is damaged. A chunk
whose contents fail their CRC or do not decompress is skipped and counted, and reading goes
on with the next record. `Session.problem` says what was wrong and where; an intact file
has none.

Files that are not MCAP, or MCAP files that gpibot did not write, raise `LogError` with a
message saying what the file is.
"""

from __future__ import annotations

import json
import struct
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata
from mcap.stream_reader import breakup_chunk

from gpibot.log.writer import CHANNEL_MAP, PROFILE, LogError

MAGIC = b"\x89MCAP0\r\n"
_KNOWN = {int(op) for op in Opcode}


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


def read_session(path: str | Path, topics: set[str] | None = None,
                 progress: Callable[[int, int], None] | None = None) -> Session:
    """Read the session log at `path`; `topics` limits which messages are decoded.

    `progress(bytes_done, bytes_total)` is called as the file is read. Raises `LogError`
    for a file that is missing, not MCAP, or not a gpibot session.
    """
    path = Path(path)
    data = _read_mcap(path)
    session = Session(path=path, file_size=len(data))
    channels: dict[int, str] = {}
    last_report = 0
    for pos, opcode, body in _records(session, data):
        try:
            _read_record(session, pos, opcode, ReadDataStream(BytesIO(body)), len(body),
                         channels, topics)
        except (McapError, ValueError, struct.error, UnicodeDecodeError) as exc:
            session.problem = session.problem or (
                f"damaged: the record at byte {pos} could not be decoded ({exc})")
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


def _read_record(session: Session, pos: int, opcode: int, stream: ReadDataStream, size: int,
                 channels: dict[int, str], topics: set[str] | None) -> None:
    """Take one top-level record (at byte `pos`, `size` bytes) into `session`. A damaged
    chunk is counted and skipped; other damage raises for the caller to note."""
    if opcode == Opcode.HEADER:
        header = Header.read(stream)
        session.profile, session.library = header.profile, header.library
        if header.profile != PROFILE:
            raise LogError(f"{session.path}: an MCAP file, but not a gpibot session log "
                           f"(profile {header.profile!r}, written by {header.library!r})")
    elif opcode == Opcode.CHUNK:
        try:
            inner = breakup_chunk(Chunk.read(stream), validate_crc=True)
        except (McapError, ValueError, struct.error, zstandard.ZstdError) as exc:
            session.damaged_chunks += 1
            session.problem = session.problem or (
                f"damaged: the chunk at byte {pos} was skipped ({exc})")
            return
        for r in inner:
            _take(session, r, channels, topics)
    elif opcode == Opcode.CHANNEL:
        _take(session, Channel.read(stream), channels, topics)
    elif opcode == Opcode.MESSAGE:
        _take(session, Message.read(stream, size), channels, topics)
    elif opcode == Opcode.ATTACHMENT:
        a = Attachment.read(stream)
        session.attachments[a.name] = bytes(a.data)
    elif opcode == Opcode.METADATA:
        m = Metadata.read(stream)
        session.metadata[m.name] = dict(m.metadata)
    elif opcode == Opcode.FOOTER:
        session.complete = True


def _take(session: Session, record: Any, channels: dict[int, str],
          topics: set[str] | None) -> None:
    if isinstance(record, Channel):
        channels[record.id] = record.topic
    elif isinstance(record, Message):
        topic = channels.get(record.channel_id) or session.metadata.get(CHANNEL_MAP, {}).get(
            str(record.channel_id))
        if topic is None or (topics is not None and topic not in topics):
            return
        try:
            payload = json.loads(record.data)
        except (ValueError, UnicodeDecodeError):
            session.problem = session.problem or f"an undecodable message on {topic} was skipped"
            return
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
