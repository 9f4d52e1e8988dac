"""The virtual ESP32 (firmware/host/virtual_esp32.c) as a test helper: built on first use, its
stdin takes the test's commands (unplug, plug, status, sensor overrides, lockstep steps), its
stdout the replies, read by a thread so a test can spin ROS while it waits.

In lockstep (``VirtualDevice(lockstep=True)``) device time advances only by :meth:`step`, so
what a test sees does not depend on the machine's load."""
import queue
import subprocess
import threading
import time
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[2] / 'firmware'


class VirtualDevice:
    """The virtual ESP32 process: its stdin takes the test's commands, its stdout the replies."""

    def __init__(self, *args: str, lockstep: bool = False) -> None:
        subprocess.run(['make', '-s', '-C', str(FIRMWARE), 'virtual'], check=True)
        extra = ['--lockstep'] if lockstep else []
        self.proc = subprocess.Popen([str(FIRMWARE / 'build' / 'virtual_esp32'), *extra, *args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self._lines: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._read, daemon=True).start()
        self.pty = self.reply('PTY')[1]
        self.t_ms = 0

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._lines.put(line.split())
        self._lines.put(None)

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + '\n')
        self.proc.stdin.flush()

    def reply(self, kind: str, spin=None, timeout_s: float = 60.0) -> list[str]:
        """The next stdout line that starts with ``kind``; ``spin()`` is called while waiting
        (a test's executor), the timeout only catches a broken test."""
        deadline = time.monotonic() + timeout_s
        while True:
            assert time.monotonic() < deadline, f'virtual ESP32: no {kind} reply'
            try:
                words = self._lines.get(timeout=0.0 if spin else 0.05)
            except queue.Empty:
                if spin:
                    spin()
                continue
            assert words is not None, 'virtual ESP32 exited'
            if words and words[0] == kind:
                return words

    def status(self, spin=None) -> dict:
        self.send('status')
        _, t_ms, duty, faults, air, commands = self.reply('STATUS', spin)
        return {'t_s': int(t_ms) / 1000, 'duty': int(duty) / 10000, 'faults': int(faults),
                'air_c': int(air) / 100, 'commands': int(commands)}

    def step(self, ms: int, after_commands: int = 0, spin=None) -> int:
        """Lockstep: once ``after_commands`` COMMAND frames have arrived since the last plug,
        advance device time by ``ms``; returns the device time, ms."""
        self.send(f'step {ms} {after_commands}')
        self.t_ms = int(self.reply('STEPPED', spin)[1])
        return self.t_ms

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.terminate()
        self.proc.wait(5)
