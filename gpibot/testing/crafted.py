"""Crafted logs and configs: what an attacker or an unlucky user hands `gpibot replay` and the
config loaders, made from a real session log. tests/test_bad_inputs.py checks what each
gives; tools/crafted_files_bench.py times each in a child process (docs/replay.md).

Every builder writes one file at `out` and returns it. `CRAFTED` names them all with what the
review found: (name, builder, what the command must say); builders that need a session log
take it as `base`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gpibot.log import SessionWriter, read_session
from gpibot.log.schemas import EVENT, IMAGE

BAD_PAYLOADS: list[tuple[str, int, Any, str]] = [
    ("/command", 5, {}, "/command does not fit its schema (data must contain"),
    ("/command", 5, [1, 2], "/command does not fit its schema (data must be object)"),
    ("/control/input", 5, "frame", "does not fit its schema (data must be object)"),
    ("/control/input", 5, {"frame": 99, "t_ctrl": "1.2", "xy": None, "age": 0.0,
                           "late": False}, "/control/input, frame 99 does not fit"),
    ("/control/input", 5, {"frame": 99, "t_ctrl": 1.2, "xy": ["a", 1.0], "age": 0.0,
                           "late": False}, "data.xy[0] must be number"),
]
"""(topic, index k of the message replaced, the payload put there, what the replay says)."""

EVENT_X = {"t": 0.0, "kind": "x", "message": "x", "data": {}}


def copy_with(base: Path, out: Path, replace: dict[tuple[str, int], Any] | None = None,
              extra: list[tuple[str, Any]] | None = None, extra_count: int = 1) -> Path:
    """Rewrite the session at `base` to `out` (no video): message k of topic T replaced by
    `replace[(T, k)]` (a payload, any JSON), `extra` messages appended at the end, each
    `extra_count` times; a chunk every 50 messages."""
    session = read_session(base)
    items = sorted((ns, topic, k, m) for topic, msgs in session.messages.items() if topic != IMAGE
                   for k, (m, ns) in enumerate(zip(msgs, session.times_ns[topic], strict=True)))
    ns0 = items[0][0]
    with SessionWriter(out, clock=lambda: 0.0, flush_s=60) as w:
        for name, data in session.attachments.items():
            w.attach(name, data)
        for j, (ns, topic, k, m) in enumerate(items):
            w.write(topic, (ns - ns0) / 1e9, (replace or {}).get((topic, k), m))
            if j % 50 == 49:
                w.flush()
        for topic, m in extra or []:
            for _ in range(extra_count):
                w.write(topic, (items[-1][0] - ns0) / 1e9, m)
    return out


def flipped_config_bit(base: Path, out: Path) -> Path:
    """`base` with one bit flipped in its stored config.yaml (the 't' of settle_s)."""
    data = bytearray(base.read_bytes())
    at = data.index(b"\nsettle_s: ") + 3
    data[at] ^= 0x80
    out.write_bytes(bytes(data))
    return out


def stored_config(out: Path, text: bytes) -> Path:
    """A log holding only a config.yaml attachment of `text`."""
    with SessionWriter(out) as w:
        w.attach("config.yaml", text, "application/yaml")
    return out


def duplicate_key_config(out: Path) -> Path:
    """A log whose stored config has the same key twice."""
    return stored_config(out, b"settle_s: 1.0\nsettle_s: 2.0\n")


def deep_stored_config(out: Path, depth: int = 500) -> Path:
    """A log whose stored config nests `depth` flow mappings."""
    return stored_config(out, b"settle_s: " + b"{a: " * depth + b"1" + b"}" * depth + b"\n")


def deep_config(out: Path, depth: int = 500) -> Path:
    """A run config (YAML) that nests `depth` flow sequences."""
    out.write_text("camera: " + "[" * depth + "]" * depth + "\n")
    return out


def deep_json(out: Path, depth: int = 100_000) -> Path:
    """A log with one /event message of JSON nested `depth` deep."""
    from mcap.writer import Writer

    with out.open("wb") as f:
        w = Writer(f)
        w.start(profile="gpibot", library="crafted")
        channel = w.register_channel(EVENT, "json", w.register_schema("e", "jsonschema", b"{}"))
        w.add_message(channel, 0, b"[" * depth + b"]" * depth, 0)
        w.finish()
    return out


def chunk_claiming(base: Path, out: Path, size: int = 1 << 40) -> Path:
    """`base` rewritten in chunks, the last chunk claiming `size` bytes decompressed."""
    copy_with(base, out)
    data = bytearray(out.read_bytes())
    pos, chunks = 8, []  # walk the records' framing to the chunks
    while pos < len(data) - 8:
        chunks += [pos] if data[pos] == 0x06 else []
        pos += 9 + struct.unpack_from("<Q", data, pos + 1)[0]
    struct.pack_into("<Q", data, chunks[-1] + 9 + 16, size)
    out.write_bytes(bytes(data))
    return out


def zstd_bomb(out: Path, mib: int = 256, claims: int = 100) -> Path:
    """A log with a chunk of `mib` MiB of zeros in zstd (a few kB), claiming `claims`
    bytes."""
    import zstandard

    stored_config(out, b"duration_s: 1.0\n")
    chunked = zstandard.ZstdCompressor(level=1).compressobj()
    zeros = bytes(1 << 20)
    bomb = b"".join(chunked.compress(zeros) for _ in range(mib)) + chunked.flush()
    body = (struct.pack("<QQQI", 0, 0, claims, 0) + struct.pack("<I", 4) + b"zstd"
            + struct.pack("<Q", len(bomb)) + bomb)
    data = bytearray(out.read_bytes())
    at = len(b"\x89MCAP0\r\n") + 9 + struct.unpack_from("<Q", data, 9)[0]  # after the header
    data[at:at] = bytes([0x06]) + struct.pack("<Q", len(body)) + body
    out.write_bytes(bytes(data))
    return out


def many_messages(base: Path, out: Path, count: int = 700_000) -> Path:
    """`base` with `count` small /event messages appended."""
    return copy_with(base, out, extra=[(EVENT, EVENT_X)], extra_count=count)


def large_message(base: Path, out: Path, size: int = 20 << 20) -> Path:
    """`base` with one /event message of `size` bytes of text appended."""
    return copy_with(base, out, extra=[(EVENT, {**EVENT_X, "message": "x" * size})])


Builder = Callable[[Path, Path], Path]
"""(base session log, out) -> the crafted file."""


def _payload(k: int) -> Builder:
    topic, index, payload, _ = BAD_PAYLOADS[k]
    return lambda base, out: copy_with(base, out, replace={(topic, index): payload})


CRAFTED: list[tuple[str, str, Builder]] = [
    *((f"payload {i + 1}: {case[0]} {str(case[2])[:24]}", "replay", _payload(i))
      for i, case in enumerate(BAD_PAYLOADS)),
    ("JSON nested 100,000 deep", "replay", lambda base, out: deep_json(out)),
    ("a chunk claiming 1 TiB", "replay", chunk_claiming),
    ("zstd: 256 MiB in a chunk claiming 100 B", "replay", lambda base, out: zstd_bomb(out)),
    ("zstd: 2 GiB in a chunk claiming 100 B", "replay",
     lambda base, out: zstd_bomb(out, mib=2048)),
    ("zstd: 2 GiB in a chunk claiming 2 GiB", "replay",
     lambda base, out: zstd_bomb(out, mib=2048, claims=2 << 30)),
    ("700,000 extra small messages", "replay", many_messages),
    ("one 20 MiB message", "replay", large_message),
    ("a flipped bit in the stored config", "replay", flipped_config_bit),
    ("a duplicate key in the stored config", "replay", lambda base, out: duplicate_key_config(out)),
    ("a stored config nested 500 deep", "replay", lambda base, out: deep_stored_config(out)),
    ("a config nested 500 deep", "run --config", lambda base, out: deep_config(out)),
]
"""(name, the command it is given to, builder): every crafted file of the review, and their
siblings (larger bombs, a bomb that claims its size)."""
