"""The virtual ESP32 (firmware/host/virtual_esp32.c) as a test helper: built on first use, its
stdin takes the test's commands (unplug, plug, status, sensor overrides), its stdout the replies."""
import subprocess
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[2] / 'firmware'


class VirtualDevice:
    """The virtual ESP32 process: its stdin takes the test's commands, its stdout the replies."""

    def __init__(self, *args: str) -> None:
        subprocess.run(['make', '-s', '-C', str(FIRMWARE), 'virtual'], check=True)
        self.proc = subprocess.Popen([str(FIRMWARE / 'build' / 'virtual_esp32'), *args],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.pty = self.reply('PTY')[1]

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + '\n')
        self.proc.stdin.flush()

    def reply(self, kind: str) -> list[str]:
        while True:
            words = self.proc.stdout.readline().split()
            assert words, 'virtual ESP32 exited'
            if words[0] == kind:
                return words

    def status(self) -> dict:
        self.send('status')
        _, t_ms, duty, faults, air = self.reply('STATUS')
        return {'t_s': int(t_ms) / 1000, 'duty': int(duty) / 10000, 'faults': int(faults),
                'air_c': int(air) / 100}

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.terminate()
        self.proc.wait(5)
