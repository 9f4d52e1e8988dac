"""Helpers of the graph tests: isolated domains, profiles, process bookkeeping."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from test.ros_isolation import isolated_env

REPO = Path(__file__).resolve().parents[2]


def write_profile(path: Path, points) -> str:
    path.write_text('# test profile\ntime_s,temperature_c\n'
                    + ''.join(f'{t},{v}\n' for t, v in points))
    return str(path)


def children_of(pid: int, planner: bool = True) -> list[int]:
    """Direct children of ``pid`` (from /proc); ``planner=False`` leaves out the reference
    player's ``peltier-chamber plan`` child (it ends when its plan is made)."""
    out = []
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                stat = Path(f'/proc/{d}/stat').read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(')', 1)[1].split()[1])
            if ppid == pid:
                if not planner:
                    try:
                        argv = Path(f'/proc/{d}/cmdline').read_bytes().split(b'\0')
                    except OSError:
                        continue
                    if argv[1:4] == [b'-m', b'peltier_chamber', b'plan']:
                        continue
                out.append(int(d))
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] != 'Z'


def start(cmd: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *cmd], env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for(pred, timeout_s: float, spin=None, what: str = 'condition') -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}')
        if spin:
            spin()
        else:
            time.sleep(0.02)


def spin_until(ex, pred, timeout_s: float, what: str) -> None:
    """Spin the executor ``ex`` until ``pred()``: for messages already on their way (the
    timeout only catches a broken test; in lockstep no time passes meanwhile)."""
    wait_for(pred, timeout_s, lambda: ex.spin_once(timeout_sec=0.005), what)


def stop(proc: subprocess.Popen, sig=signal.SIGINT, timeout_s: float = 20.0):
    """Send ``sig`` and return ``(stdout, stderr)`` once the process has ended. One that does
    not end within ``timeout_s`` is asked for its stacks (SIGUSR1: faulthandler), killed, and
    reported with them: a test never leaves a process behind (a stray one keeps its serial
    port, its ROS domain and a second /clock)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGUSR1)
        try:
            _, err = proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        raise AssertionError(f'the process did not stop on {signal.Signals(sig).name} within '
                             f'{timeout_s} s; its stderr ends with:\n{err[-6000:]}') from None


__all__ = ['isolated_env', 'write_profile', 'children_of', 'alive', 'start', 'stop', 'wait_for']
