"""A second bootstrap right after the first is a no-op (< 10 s)."""
import pathlib
import subprocess
import time

REPO = pathlib.Path(__file__).resolve().parents[2]


def test_second_bootstrap_is_fast():
    start = time.monotonic()
    out = subprocess.run(['bash', str(REPO / 'tools/bootstrap.sh')], capture_output=True,
                         text=True, timeout=120)
    elapsed = time.monotonic() - start
    assert out.returncode == 0, out.stderr
    assert 'colcon build' not in out.stdout and 'installing' not in out.stdout
    assert elapsed < 10.0
