"""Rewrite the ROS 2 wheels' hard-coded CMake paths to this interpreter's (idempotent).

The exported CMake targets of the PyPI Jazzy wheels (``share/*/cmake/*Export.cmake``) name the
wheel builder's Python include dir and numpy include dir (``/opt/python/cp311-cp311/...``).
CMake refuses to generate while those paths do not exist, so they are replaced by the
running interpreter's. Running it twice changes nothing the second time.
"""
import pathlib
import sys
import sysconfig

import numpy

BUILDER_PREFIX = '/opt/python/cp311-cp311'
REPLACEMENTS = {
    BUILDER_PREFIX + '/lib/python3.11/site-packages/numpy/_core/include': numpy.get_include(),
    BUILDER_PREFIX + '/include/python3.11': sysconfig.get_paths()['include'],
}


def main() -> int:
    share = pathlib.Path(sys.prefix) / 'share'
    changed = 0
    for path in share.glob('*/cmake/*.cmake'):
        text = path.read_text()
        if BUILDER_PREFIX not in text:
            continue
        for old, new in REPLACEMENTS.items():
            text = text.replace(old, new)
        path.write_text(text)
        changed += 1
    print(f'fix_cmake_paths: rewrote {changed} file(s) under {share}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
