"""Codec of ``firmware/PROTOCOL.md`` (version 1): frames, messages, a streaming decoder.

The decoder finds flags with ``bytes.find`` and checks each frame with one ``binascii.crc32``;
it judges a frame as soon as its length field is satisfied and resynchronises on the next 0x7E
after any garbage.
"""
from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field

from ..core.control.duty import safe_duty

PROTOCOL_VERSION = 1
FLAG, ESC = 0x7E, 0x7D
HOST, DEVICE = 0x01, 0x02
MAX_LEN = 259
NO_READING = -32768

HELLO, HELLO_ACK, TELEMETRY, COMMAND, CONFIG, HEARTBEAT, ACK = (
    0x01, 0x02, 0x10, 0x20, 0x21, 0x30, 0x31)
# fixed data length per type (TELEMETRY: its fixed part; the sensor arrays follow)
FIXED = {HELLO: 2, HELLO_ACK: 6, TELEMETRY: 22, COMMAND: 3, CONFIG: 14, HEARTBEAT: 4, ACK: 3}

# the device's safe CONFIG ranges (firmware/core/chamber_core.h, PC_CFG_*), ms
WATCHDOG_MS = (100, 2000)
DEAD_TIME_MS = (100, 10000)
TELEMETRY_MS = (10, 1000)

# ACK status: 0 accepted, anything else a refusal (NACK) that says why (PROTOCOL.md)
ACK_OK = 0
ACK_STATUS = {
    1: 'duty or enable out of range',
    2: 'wrong state: no HELLO handshake yet',
    3: 'protocol version mismatch',
    4: f'watchdog_ms outside {WATCHDOG_MS[0]}-{WATCHDOG_MS[1]} ms',
    5: f'dead_time_ms outside {DEAD_TIME_MS[0]}-{DEAD_TIME_MS[1]} ms',
    6: 'face limits empty or outside what the face sensors can read',
    7: 'air limits empty or outside what the air sensors can read',
    8: f'telemetry_period_ms outside {TELEMETRY_MS[0]}-{TELEMETRY_MS[1]} ms',
}

# TELEMETRY fault flags, bit i = FAULT_NAMES[i] (PROTOCOL.md)
FAULT_NAMES = ('watchdog', 'face over-temperature', 'face under-temperature', 'air out of range',
               'sensor failed', 'polarity dead time', 'disabled', 'board initialisation failed',
               'no handshake')


def fault_names(flags: int) -> list[str]:
    """The names of the fault flags set in ``flags``.

    >>> fault_names(0b1_0001_0000)
    ['sensor failed', 'no handshake']
    """
    return [n for i, n in enumerate(FAULT_NAMES) if flags & (1 << i)]


def ack_status_name(status: int) -> str:
    """What an ACK status means.

    >>> ack_status_name(4)
    'watchdog_ms outside 100-2000 ms'
    """
    return 'ok' if status == ACK_OK else ACK_STATUS.get(status, f'unknown status {status}')


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC (zlib): check value of b'123456789' is 0xCBF43926."""
    return binascii.crc32(data) & 0xFFFFFFFF


def _stuff(body: bytes) -> bytes:
    return body.replace(b'\x7d', b'\x7d\x5d').replace(b'\x7e', b'\x7d\x5e')


@dataclass(frozen=True)
class Frame:
    src: int
    dst: int
    type: int
    seq: int
    data: bytes


def encode_frame(msg_type: int, seq: int, data: bytes, src: int = HOST, dst: int = DEVICE
                 ) -> bytes:
    n = 3 + len(data)
    if n > MAX_LEN:
        raise ValueError(f'frame data of {len(data)} bytes exceeds the limit {MAX_LEN - 3}')
    body = struct.pack('<BBHBH', src, dst, n, msg_type, seq & 0xFFFF) + data
    return bytes([FLAG]) + _stuff(body + struct.pack('<I', crc32(body)))


def _valid_length(msg_type: int, data: bytes) -> bool:
    fixed = FIXED.get(msg_type)
    if fixed is None:
        return False
    if msg_type != TELEMETRY:
        return len(data) == fixed
    if len(data) < fixed + 2:
        return False
    n_face = data[fixed]
    at_air = fixed + 1 + 2 * n_face
    return len(data) > at_air and len(data) == at_air + 1 + 2 * data[at_air]


@dataclass
class Decoder:
    """Streaming decoder: ``feed(bytes) -> [Frame, ...]``; counts what it rejects.

    After a flag, a frame is judged as soon as its length field says it is complete (no wait
    for the next flag); bytes after it up to the next flag are discarded (one rejection).
    """

    accepted: int = 0
    rejected: int = 0
    _buf: bytearray = field(default_factory=bytearray)
    _state: int = 0          # 0: hunting for a flag, 1: in a frame, 2: frame judged, skipping
    _trailing: bool = False  # bytes after the judged frame, counted when the next flag comes

    def feed(self, data: bytes) -> list[Frame]:
        out: list[Frame] = []
        buf = self._buf
        buf += data
        pos = 0
        while True:
            if self._state == 0:
                i = buf.find(FLAG, pos)
                if i < 0:
                    break
                pos, self._state = i + 1, 1
                continue
            nxt = buf.find(FLAG, pos)
            end = len(buf) if nxt < 0 else nxt
            if self._state == 1:
                judged = self._try(bytes(buf[pos:end]), out, final=nxt >= 0)
                if judged is None:           # incomplete and no flag yet: wait for more
                    break
                self._state = 2
                if judged < end - pos:       # bytes after the frame before the next flag
                    if nxt >= 0:
                        self.rejected += 1
                    else:
                        self._trailing = True
            elif nxt >= 0 and self._trailing:
                self.rejected += 1
            if nxt < 0:
                pos = end
                break
            self._trailing = False
            pos, self._state = nxt + 1, 1
        del buf[:pos]
        if self._state == 2:
            buf.clear()
        elif self._state == 1 and len(buf) > 2 * (MAX_LEN + 11):
            buf.clear()
            self.rejected += 1
            self._state = 0
        return out

    def _try(self, chunk: bytes, out: list, final: bool):
        """Judge the frame at the start of ``chunk`` (stuffed bytes after a flag). Returns the
        number of stuffed bytes it used, or None when more bytes are needed."""
        body, used = _unescape_prefix(chunk)
        if body is None:                     # an invalid escape
            self.rejected += 1
            return len(chunk)
        if len(body) < 4:
            if final:
                if chunk:
                    self.rejected += 1
                return len(chunk)
            return None
        n = body[2] | body[3] << 8
        if n < 3 or n > MAX_LEN:
            self.rejected += 1
            return len(chunk)
        need = 8 + n
        if len(body) < need:
            if final:
                self.rejected += 1
                return len(chunk)
            return None
        body, used = _unescape_prefix(chunk, need)
        src, dst, _, msg_type, seq = struct.unpack_from('<BBHBH', body)
        (crc,) = struct.unpack_from('<I', body, 4 + n)
        data = body[7:4 + n]
        if crc != crc32(body[:4 + n]) or not _valid_length(msg_type, data):
            self.rejected += 1
        else:
            self.accepted += 1
            out.append(Frame(src, dst, msg_type, seq, data))
        return used


def _unescape_prefix(chunk: bytes, limit: int | None = None):
    """Unescape ``chunk`` (up to ``limit`` output bytes): (bytes, stuffed bytes used), or
    (None, 0) on an invalid escape. A lone trailing 0x7D is left unconsumed."""
    if limit is None and b'\x7d' not in chunk:
        return chunk, len(chunk)
    out = bytearray()
    i, n = 0, len(chunk)
    while i < n and (limit is None or len(out) < limit):
        b = chunk[i]
        if b == ESC:
            if i + 1 >= n:
                break
            e = chunk[i + 1]
            if e not in (0x5E, 0x5D):
                return None, 0
            out.append(e ^ 0x20)
            i += 2
        else:
            out.append(b)
            i += 1
    return bytes(out), i


# --- messages ----------------------------------------------------------------------------------
def centi(t_c: float) -> int:
    """degC -> int16 0.01 degC (NaN / out of range: NO_READING)."""
    if t_c != t_c or not -327.67 <= t_c <= 327.67:
        return NO_READING
    return int(round(t_c * 100.0))


def from_centi(v: int) -> float:
    return float('nan') if v == NO_READING else v / 100.0


def duty_units(duty: float) -> int:
    """Duty (fraction, + heats) -> int16 0.01 % of full scale, by the one duty policy
    (non-finite -> 0, clipped to [-1, 1]: an actuator never receives NaN)."""
    return int(round(safe_duty(float(duty)) * 10000))


@dataclass(frozen=True)
class Telemetry:
    device_time_ms: int
    duty_applied: float
    faults: int
    humidity: float             # fraction 0-1, NaN when absent
    rx_ok: int
    rx_rejected: int
    rx_lost: int
    face_c: tuple
    air_c: tuple

    def pack(self) -> bytes:
        hum = 0xFFFF if self.humidity != self.humidity else int(round(self.humidity * 10000))
        head = struct.pack('<IhHHIII', self.device_time_ms, duty_units(self.duty_applied),
                           self.faults, hum, self.rx_ok, self.rx_rejected, self.rx_lost)
        return (head + bytes([len(self.face_c)])
                + struct.pack(f'<{len(self.face_c)}h', *map(centi, self.face_c))
                + bytes([len(self.air_c)])
                + struct.pack(f'<{len(self.air_c)}h', *map(centi, self.air_c)))

    @classmethod
    def unpack(cls, data: bytes) -> 'Telemetry':
        t, d, faults, hum, ok, rej, lost = struct.unpack_from('<IhHHIII', data)
        n_face = data[22]
        face = struct.unpack_from(f"<{n_face}h", data, 23)
        at = 23 + 2 * n_face
        air = struct.unpack_from(f'<{data[at]}h', data, at + 1)
        return cls(t, d / 10000.0, faults, float('nan') if hum == 0xFFFF else hum / 10000.0,
                   ok, rej, lost, tuple(map(from_centi, face)), tuple(map(from_centi, air)))


def pack_command(duty: float, enable: bool) -> bytes:
    return struct.pack('<hB', duty_units(duty), 1 if enable else 0)


def pack_config(watchdog_ms: int, face_min_c: float, face_max_c: float, air_min_c: float,
                air_max_c: float, dead_time_ms: int, telemetry_period_ms: int) -> bytes:
    return struct.pack('<HhhhhHH', watchdog_ms, centi(face_min_c), centi(face_max_c),
                       centi(air_min_c), centi(air_max_c), dead_time_ms, telemetry_period_ms)


def pack_hello(version: int = PROTOCOL_VERSION) -> bytes:
    return struct.pack('<H', version)


def pack_hello_ack(version: int, fw_major: int, fw_minor: int, n_face: int, n_air: int) -> bytes:
    return struct.pack('<HBBBB', version, fw_major, fw_minor, n_face, n_air)


def pack_heartbeat(time_ms: int) -> bytes:
    return struct.pack('<I', time_ms & 0xFFFFFFFF)


def pack_ack(acked_seq: int, status: int) -> bytes:
    return struct.pack('<HB', acked_seq & 0xFFFF, status)


def check_version(frame: Frame) -> None:
    """A HELLO_ACK of another protocol version is refused with a clear message."""
    (version,) = struct.unpack_from('<H', frame.data)
    if version != PROTOCOL_VERSION:
        raise ConnectionRefusedError(f'device speaks protocol v{version}, host speaks '
                                     f'v{PROTOCOL_VERSION}: update the firmware or the host')
