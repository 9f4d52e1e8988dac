"""Serial transport of the protocol (pyserial, no rclpy): a reader thread feeds the decoder so
the caller never blocks; the handshake; sequence-gap, rejection and round-trip statistics."""
from __future__ import annotations

import queue
import struct
import threading
import time

from . import protocol as p


class LinkError(ConnectionError):
    pass


class SerialLink:
    def __init__(self, port: str, baud: int = 115200) -> None:
        import serial
        self.port = port
        try:
            self._serial = serial.serial_for_url(port, baudrate=baud, timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f'cannot open {port}: {exc}') from exc
        self.frames: queue.SimpleQueue = queue.SimpleQueue()
        self.decoder = p.Decoder()
        self._seq = 0
        self._lock = threading.Lock()
        self.alive = True
        self.error = ''
        self.last_rx_wall = 0.0
        self.lost = 0
        self._rx_seq = None
        self._pending: dict[int, float] = {}     # command seq -> send time, for the RTT
        self.rtt_s = float('nan')
        self._thread = threading.Thread(target=self._read, name=f'link {port}', daemon=True)
        self._thread.start()

    def _read(self) -> None:
        import serial
        while self.alive:
            try:
                data = self._serial.read(256)
            except (serial.SerialException, OSError) as exc:
                self.error = f'{self.port}: {exc}'
                self.alive = False
                return
            if not data:
                continue
            for f in self.decoder.feed(data):
                self.last_rx_wall = time.monotonic()
                if self._rx_seq is not None and f.seq != self._rx_seq:
                    self.lost += (f.seq - self._rx_seq) & 0xFFFF
                self._rx_seq = (f.seq + 1) & 0xFFFF
                if f.type == p.ACK:
                    (acked,) = struct.unpack_from('<H', f.data)
                    sent = self._pending.pop(acked, None)
                    if sent is not None:
                        self.rtt_s = time.monotonic() - sent
                self.frames.put(f)

    def send(self, msg_type: int, data: bytes) -> int:
        import serial
        with self._lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
            if msg_type == p.COMMAND:
                self._pending[seq] = time.monotonic()
                if len(self._pending) > 64:
                    self._pending.pop(next(iter(self._pending)))
            try:
                self._serial.write(p.encode_frame(msg_type, seq, data))
            except (serial.SerialException, OSError) as exc:
                self.error = f'{self.port}: {exc}'
                self.alive = False
                raise LinkError(self.error) from exc
        return seq

    def handshake(self, timeout_s: float = 2.0) -> p.Frame:
        """HELLO -> HELLO_ACK; a device of another protocol version is refused."""
        self.send(p.HELLO, p.pack_hello())
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                f = self.frames.get(timeout=0.05)
            except queue.Empty:
                continue
            if f.type == p.HELLO_ACK:
                p.check_version(f)
                return f
        raise LinkError(f'{self.port}: no HELLO_ACK within {timeout_s} s (is it the chamber?)')

    def start(self, *, watchdog_ms: int, face_min_c: float, face_max_c: float,
              air_min_c: float, air_max_c: float, dead_time_ms: int,
              telemetry_period_ms: int) -> p.Frame:
        """Handshake, then the configuration (watchdog, limits, dead time, telemetry period);
        returns the device's HELLO_ACK."""
        hello = self.handshake()
        self.send(p.CONFIG, p.pack_config(watchdog_ms, face_min_c, face_max_c, air_min_c,
                                          air_max_c, dead_time_ms, telemetry_period_ms))
        return hello

    def close(self) -> None:
        self.alive = False
        self._thread.join(timeout=1.0)
        try:
            self._serial.close()
        except Exception:  # noqa: BLE001 - closing a vanished device
            pass
