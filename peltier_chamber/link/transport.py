"""Serial transport of the protocol (pyserial, no rclpy): a reader thread feeds the decoder so
the caller never blocks; the handshake and the configuration (a refusal is a LinkError that
names the refused field); sequence-gap, rejection, refusal and round-trip statistics."""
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
        self.commands_sent = 0                   # COMMAND frames written (lockstep waits on it)
        self.nacks = 0                           # refusals (ACK status != 0) received
        self.last_nack = ''                      # what the last one said
        self._thread = threading.Thread(target=self._read, name=f'link {port}', daemon=True)
        self._thread.start()

    def _read(self) -> None:
        import serial
        while self.alive:
            try:
                # whatever has arrived, waiting (up to the timeout) only for the first byte: a
                # fixed-size read would hold a frame back until the size or the timeout came
                data = self._serial.read(self._serial.in_waiting or 1)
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
                    acked, status = struct.unpack_from('<HB', f.data)
                    sent = self._pending.pop(acked, None)
                    if sent is not None:
                        self.rtt_s = time.monotonic() - sent
                    if status != p.ACK_OK:
                        self.nacks += 1
                        self.last_nack = p.ack_status_name(status)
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
            if msg_type == p.COMMAND:
                self.commands_sent += 1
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
              telemetry_period_ms: int, timeout_s: float = 2.0) -> p.Frame:
        """Handshake, then the configuration (watchdog, limits, dead time, telemetry period),
        waiting for the device to accept it; returns the device's HELLO_ACK. A refusal is a
        :class:`LinkError` naming what the device refused (and the values sent)."""
        hello = self.handshake()
        seq = self.send(p.CONFIG, p.pack_config(watchdog_ms, face_min_c, face_max_c, air_min_c,
                                                air_max_c, dead_time_ms, telemetry_period_ms))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                f = self.frames.get(timeout=0.05)
            except queue.Empty:
                continue
            if f.type != p.ACK:
                continue
            acked, status = struct.unpack_from('<HB', f.data)
            if acked != seq:
                continue
            if status != p.ACK_OK:
                raise LinkError(
                    f'{self.port}: the device refused the configuration: '
                    f'{p.ack_status_name(status)} (sent watchdog_ms {watchdog_ms}, face '
                    f'{face_min_c:g}...{face_max_c:g} degC, air {air_min_c:g}...{air_max_c:g} '
                    f'degC, dead_time_ms {dead_time_ms}, telemetry_period_ms '
                    f'{telemetry_period_ms})')
            return hello
        raise LinkError(f'{self.port}: no answer to CONFIG within {timeout_s} s')

    def close(self) -> None:
        self.alive = False
        self._thread.join(timeout=1.0)
        try:
            self._serial.close()
        except Exception:  # noqa: BLE001 - closing a vanished device
            pass
