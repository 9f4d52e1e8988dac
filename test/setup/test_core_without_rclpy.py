"""The algorithms import in a process where rclpy cannot be imported ."""
import subprocess
import sys

CODE = r'''
import importlib, pkgutil, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('rclpy', 'serial', 'std_msgs', 'sensor_msgs'):
            raise ImportError('blocked for this test: ' + name)
sys.meta_path.insert(0, Block())
try:
    import rclpy
except ImportError:
    pass
else:
    raise SystemExit('rclpy still importable')
import peltier_chamber.core as core
names = [m.name for m in pkgutil.walk_packages(core.__path__, 'peltier_chamber.core.')]
for name in names:
    importlib.import_module(name)
print(len(names))
'''


def test_core_imports_without_rclpy():
    out = subprocess.run([sys.executable, '-c', CODE], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) >= 8   # every module of the core was imported
