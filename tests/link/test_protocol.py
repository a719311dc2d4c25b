"""The codec: encoding, the Fletcher-16 check, and the streaming decoder's guarantees."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gpibot.link import protocol as p

SETTINGS = settings(derandomize=True, max_examples=300, deadline=None)

commands = st.builds(p.Command, seq=st.integers(0, p.SEQ_MASK),
                     left=st.integers(p.PULSE_MIN, p.PULSE_MAX),
                     right=st.integers(p.PULSE_MIN, p.PULSE_MAX),
                     flags=st.sampled_from([0, p.FLAG_HELLO]))
statuses = st.builds(p.Status, seq=st.integers(0, p.SEQ_MASK), status=st.integers(0, 0x7F))
versions = st.builds(p.Version, seq=st.integers(0, p.SEQ_MASK), version=st.integers(0, 0x7F))
frames = st.one_of(commands, statuses, versions)


def decode_all(data: bytes) -> list[p.Frame]:
    return p.Decoder().feed(data)


def test_known_frame_bytes() -> None:
    # Worked example for docs/protocol.md: full speed ahead, seq 5.
    raw = p.encode_command(p.Command(5, 850, 650))
    assert raw[:6] == bytes([0xFF, 0x43, 5, 200, 0, 0])
    a = (0x43 + 5 + 200 + 0 + 0) % 255
    b = (5 * 0x43 + 4 * 5 + 3 * 200 + 2 * 0 + 0) % 255
    assert raw[6:] == bytes([a, b])
    assert len(raw) == p.COMMAND_LEN
    assert len(p.encode_status(p.Status(5, 0))) == p.REPLY_LEN


def test_closed_form_check_matches_fletcher() -> None:
    # The firmware computes the check in closed form; it must equal the running sums.
    for s, left, right, flags in itertools.product((0, 1, 127), (0, 100, 200, 255),
                                                   (0, 57, 200), (0, 1, 0x7F)):
        a, b = p.fletcher16([p.SYNC, p.TYPE_COMMAND, s, left, right, flags])
        assert a == (s + left + right + flags + p.TYPE_COMMAND) % 255
        assert b == (4 * s + 3 * left + 2 * right + flags + 5 * p.TYPE_COMMAND) % 255
    for s, status in itertools.product((0, 64, 127), (0, 0x35, 0x7F)):
        a, b = p.fletcher16([p.SYNC, p.TYPE_STATUS, s, status])
        assert (a, b) == ((p.TYPE_STATUS + s + status) % 255,
                          (2 * s + status + 3 * p.TYPE_STATUS) % 255)


def test_encoder_refuses_what_the_wire_cannot_carry() -> None:
    with pytest.raises(ValueError, match="left pulse"):
        p.encode_command(p.Command(0, 649, 750))
    with pytest.raises(ValueError, match="right pulse"):
        p.encode_command(p.Command(0, 750, 851))
    with pytest.raises(ValueError, match="seq"):
        p.encode_command(p.Command(128))


def test_mirroring() -> None:
    assert p.mirror(100, 100) == (850, 650)  # forward: left 850, right 650
    assert p.mirror(0, 0) == (750, 750)
    assert p.mirror(-100, 100) == (650, 650)  # spin left on the spot


@given(frames)
@SETTINGS
def test_no_byte_after_the_sync_is_0xff(frame: p.Frame) -> None:
    raw = p.encode(frame)
    assert raw[0] == p.SYNC and p.SYNC not in raw[1:]
    assert decode_all(raw) == [frame]


def _all_bit_errors(raw: bytes, count: int):
    positions = range(8 * len(raw))
    for flips in itertools.combinations(positions, count):
        damaged = bytearray(raw)
        for bit in flips:
            damaged[bit // 8] ^= 1 << (bit % 8)
        yield bytes(damaged)


@pytest.mark.parametrize("frame", [p.Command(0, 750, 750), p.Command(77, 850, 650, 0),
                                   p.Status(12, p.ST_STOPPED | p.OUT_TIMEOUT),
                                   p.Version(127, 1)])
def test_every_one_and_two_bit_error_is_caught(frame: p.Frame) -> None:
    raw = p.encode(frame)
    for count in (1, 2):
        for damaged in _all_bit_errors(raw, count):
            assert decode_all(damaged) == [], damaged.hex()


@given(st.binary(max_size=400))
@SETTINGS
def test_random_bytes_never_raise_and_never_yield_a_bad_frame(data: bytes) -> None:
    decoder = p.Decoder()
    for frame in decoder.feed(data):
        raw = p.encode(frame)
        assert raw in data  # the exact bytes were in the stream: their check holds
    assert decoder.frames + decoder.check_failures >= 0


@given(st.lists(frames, min_size=1, max_size=12),
       st.lists(st.binary(max_size=20), min_size=12, max_size=12))
@SETTINGS
def test_garbage_between_frames(items: list[p.Frame], garbage: list[bytes]) -> None:
    stream = b"".join(g + p.encode(f) for g, f in zip(garbage, items, strict=False))
    decoded = decode_all(stream)
    # Every real frame comes out, in order; anything else decoded is a well-formed frame
    # that the garbage happened to contain.
    it = iter(decoded)
    assert all(any(got == want for got in it) for want in items)
    for frame in decoded:
        assert p.encode(frame) in stream


@given(st.lists(frames, min_size=2, max_size=10), st.data())
@SETTINGS
def test_one_bit_flip_costs_at_most_the_damaged_frame(items: list[p.Frame],
                                                      data: st.DataObject) -> None:
    raws = [p.encode(f) for f in items]
    k = data.draw(st.integers(0, len(raws) - 1), label="damaged frame")
    bit = data.draw(st.integers(0, 8 * len(raws[k]) - 1), label="bit")
    damaged = bytearray(raws[k])
    damaged[bit // 8] ^= 1 << (bit % 8)
    stream = b"".join(raws[:k]) + bytes(damaged) + b"".join(raws[k + 1:])
    assert decode_all(stream) == items[:k] + items[k + 1:]


@given(st.lists(frames, min_size=2, max_size=10), st.data())
@SETTINGS
def test_truncated_frame_costs_only_itself(items: list[p.Frame], data: st.DataObject) -> None:
    raws = [p.encode(f) for f in items]
    k = data.draw(st.integers(0, len(raws) - 1), label="truncated frame")
    cut = data.draw(st.integers(0, len(raws[k]) - 1), label="bytes kept")
    stream = b"".join(raws[:k]) + raws[k][:cut] + b"".join(raws[k + 1:])
    assert decode_all(stream) == items[:k] + items[k + 1:]


@given(st.lists(frames, max_size=10), st.binary(max_size=60), st.data())
@SETTINGS
def test_chunking_does_not_matter(items: list[p.Frame], noise: bytes,
                                  data: st.DataObject) -> None:
    stream = noise + b"".join(p.encode(f) for f in items) + noise
    whole = decode_all(stream)
    decoder = p.Decoder()
    pieces = []
    i = 0
    while i < len(stream):
        n = data.draw(st.integers(1, 9))
        pieces += decoder.feed(stream[i:i + n])
        i += n
    assert pieces == whole


def test_decoder_counts_damage() -> None:
    good = p.encode(p.Status(3, 0))
    bad = bytearray(good)
    bad[3] ^= 0x01
    decoder = p.Decoder()
    assert decoder.feed(b"\x00\x01" + bytes(bad) + good) == [p.Status(3, 0)]
    assert decoder.check_failures == 1
    assert decoder.garbage_bytes == 2 + len(bad)
