"""Helpers of the graph tests: isolated domains, profiles, process bookkeeping."""
import os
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


def children_of(pid: int) -> list[int]:
    """Direct children of ``pid`` (from /proc)."""
    out = []
    for d in os.listdir('/proc'):
        if d.isdigit():
            try:
                stat = Path(f'/proc/{d}/stat').read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(')', 1)[1].split()[1])
            if ppid == pid:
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


__all__ = ['isolated_env', 'write_profile', 'children_of', 'alive', 'start', 'wait_for']
