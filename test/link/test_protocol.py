"""The Python codec of firmware/PROTOCOL.md against the golden frames the C tests also check,
streaming and resynchronisation, messages, the version handshake, and a fuzz run."""
import math
import random
from pathlib import Path

import pytest

from peltier_chamber.link import protocol as p

GOLDEN = Path(__file__).resolve().parents[2] / 'firmware' / 'test' / 'golden_frames.txt'


def golden():
    rows = []
    for line in GOLDEN.read_text().splitlines():
        if line and not line.startswith('#'):
            name, t, seq, src, dst, data, frame = line.split()
            rows.append((name, int(t), int(seq), int(src), int(dst),
                         b'' if data == '-' else bytes.fromhex(data), bytes.fromhex(frame)))
    return rows


def test_golden_frames_encode_byte_identical_and_decode_identically():
    rows = golden()
    assert len(rows) >= 10
    for name, t, seq, src, dst, data, frame in rows:
        assert p.encode_frame(t, seq, data, src, dst) == frame, name
        d = p.Decoder()
        got = d.feed(frame)
        assert got == [p.Frame(src, dst, t, seq, data)], name     # judged without a next flag
        assert d.rejected == 0


def test_crc_and_stuffing():
    assert p.crc32(b'123456789') == 0xCBF43926
    f = p.encode_frame(p.HEARTBEAT, 0x7E7D, p.pack_heartbeat(0x7D7E7D7E))
    assert f.count(0x7E) == 1 and f[0] == 0x7E                   # only the leading flag


def test_byte_by_byte_garbage_and_cut_frames():
    rows = golden()
    a, b = rows[0][6], rows[5][6]
    stream = b'\x01\x7d\x99garbage\x7e\x7e' + a + b[: len(b) // 2] + b + b'tail'
    for chunk in (1, 3, len(stream)):
        d = p.Decoder()
        out = []
        for i in range(0, len(stream), chunk):
            out += d.feed(stream[i:i + chunk])
        assert [f.type for f in out] == [rows[0][1], rows[5][1]]
        assert d.rejected >= 1


def test_telemetry_round_trip_and_no_reading():
    t = p.Telemetry(123456, -0.2534, 0x40, 0.55, 1000, 2, 1, (4.25, -12.5),
                    (5.01, math.nan, 4.9375))
    u = p.Telemetry.unpack(t.pack())
    assert u.device_time_ms == 123456 and u.duty_applied == -0.2534 and u.faults == 0x40
    assert u.face_c == (4.25, -12.5) and u.air_c[0] == 5.01 and math.isnan(u.air_c[1])
    assert u.air_c[2] == 4.94                                      # 0.01 degC resolution
    assert p.duty_units(math.nan) == 0 and p.duty_units(3.0) == 10000


def test_a_peer_of_another_version_is_refused_with_a_clear_message():
    ack = p.Frame(p.DEVICE, p.HOST, p.HELLO_ACK, 0, p.pack_hello_ack(2, 1, 0, 2, 3))
    with pytest.raises(ConnectionRefusedError, match='device speaks protocol v2, host speaks v1'):
        p.check_version(ack)
    p.check_version(p.Frame(p.DEVICE, p.HOST, p.HELLO_ACK, 0, p.pack_hello_ack(1, 0, 3, 2, 3)))


def test_fuzz_mutated_frames_and_random_streams(n=1_000_000):
    """1,000,000 mutated golden frames (1-4 flips, replacements or drops each) and a
    1,000,000-byte random stream (as the C test does): no exception, no hang, no corrupted frame
    accepted."""
    rows = golden()
    rng = random.Random(7)
    corrupted = 0
    for _ in range(n):
        _, t, seq, src, dst, data, frame = rows[rng.randrange(len(rows))]
        buf = bytearray(frame)
        for _ in range(rng.randint(1, 4)):
            at = rng.randrange(1, len(buf))
            op = rng.randrange(3)
            if op == 0:
                buf[at] ^= rng.randrange(1, 256)
            elif op == 1:
                buf[at] = rng.randrange(256)
            else:
                del buf[at]
        for f in p.Decoder().feed(bytes(buf)):
            if f != p.Frame(src, dst, t, seq, data):
                corrupted += 1
    assert corrupted == 0
    d = p.Decoder()
    stream = bytes(rng.choice((0x7E, rng.randrange(256))) if rng.random() < 0.06
                   else rng.randrange(256) for _ in range(n))
    assert d.feed(stream) == []
    assert len(d._buf) <= 2 * (p.MAX_LEN + 11)


def test_link_budget_at_115200_baud():
    """10 Hz telemetry (2 faces, 3 air sensors) + 10 Hz commands and their ACKs, 8N1 framing
    (10 bits a byte), worst-case stuffing of the variable bytes counted by encoding real values."""
    tel = p.encode_frame(p.TELEMETRY, 1, p.Telemetry(10**6, -0.5, 0, 0.5, 10**5, 3, 1,
                                                     (4.2, -12.3), (5.0, 5.1, 4.9)).pack(),
                         p.DEVICE, p.HOST)
    cmd = p.encode_frame(p.COMMAND, 1, p.pack_command(-0.5, True))
    ack = p.encode_frame(p.ACK, 1, p.pack_ack(1, 0), p.DEVICE, p.HOST)
    # unstuffed: flag + 7 header + data + 4 CRC = 1 + 7 + 34 + 4 and 1 + 7 + 3 + 4
    assert len(tel) >= 46 and (len(cmd), len(ack)) == (15, 15)
    worst = lambda n: 1 + 2 * (n - 1)  # noqa: E731  (every byte after the flag stuffed)
    bits_per_s = 10 * 10 * (worst(46) + worst(15) + worst(15))
    assert bits_per_s / 115_200 < 0.30          # even fully stuffed: 14,900 bit/s = 12.9 %
    assert 10 * 10 * (len(tel) + len(cmd) + len(ack)) / 115_200 < 0.07   # typical: 6.7 %
