"""The colcon install tree has the layout `ros2 run` needs on a real Jazzy install."""
import ast
import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
INSTALL = REPO / 'install'


def console_scripts():
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'CONSOLE_SCRIPTS':
            return [ast.literal_eval(e).split('=')[0].strip() for e in node.value.elts]
    raise AssertionError('CONSOLE_SCRIPTS not found in setup.py')


@pytest.mark.parametrize('package', ['peltier_chamber', 'peltier_chamber_msgs'])
def test_ament_index_and_package_xml(package):
    prefix = INSTALL / package
    assert (prefix / 'share/ament_index/resource_index/packages' / package).is_file()
    assert (prefix / 'share' / package / 'package.xml').is_file()


def test_every_console_script_is_an_executable_in_lib_package():
    scripts = console_scripts()
    assert 'peltier-chamber' in scripts
    for name in scripts:
        exe = INSTALL / 'peltier_chamber/lib/peltier_chamber' / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe


def test_interface_package_has_generated_python_and_libraries():
    prefix = INSTALL / 'peltier_chamber_msgs'
    assert list((prefix / 'lib').glob('libpeltier_chamber_msgs__rosidl_typesupport_c.so'))
    assert (prefix / 'share/peltier_chamber_msgs/msg/LoopState.msg').is_file()
    assert (prefix / 'share/peltier_chamber_msgs/srv/LoadProfile.srv').is_file()
