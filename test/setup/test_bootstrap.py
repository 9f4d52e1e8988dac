"""A second bootstrap right after the first is a no-op: it neither installs nor builds (its
wall time is not asserted: a shared machine makes any bound flaky; ``bench/`` measures)."""
import pathlib
import subprocess

REPO = pathlib.Path(__file__).resolve().parents[2]


def test_second_bootstrap_is_a_no_op():
    out = subprocess.run(['bash', str(REPO / 'tools/bootstrap.sh')], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert 'colcon build' not in out.stdout and 'installing' not in out.stdout
    assert '[bootstrap] ready' in out.stdout
