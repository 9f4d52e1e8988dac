#!/usr/bin/env bash
# Bootstrap the development environment (README, "Quick start"):
#   .venv with the ROS 2 Jazzy wheels and the Python dependencies, the CMake path fix,
#   the colcon build of peltier_chamber and peltier_chamber_msgs into build/ and install/.
# Each step is skipped when its stamp is newer than its inputs, so a second run is a no-op.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=$ROOT/.venv
PY=$VENV/bin/python
LOG=$ROOT/log/bootstrap.log
mkdir -p "$ROOT/log"

say() { printf '[bootstrap] %s\n' "$*"; }

need_cmd() {
    if ! command -v "$1" >/dev/null 2>&1; then
        if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
            say "installing Debian package $2 (for $1)"
            apt-get update -qq >>"$LOG" 2>&1 || true
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$2" >>"$LOG" 2>&1
        else
            echo "bootstrap: '$1' is missing; install the Debian package '$2'" >&2
            exit 1
        fi
    fi
}

need_cmd cmake cmake
need_cmd gcc gcc
need_cmd g++ g++
need_cmd make make
# Debian's newlib headers for the firmware's ESP-IDF compile check (make -C firmware idf-check)
if [ ! -d /usr/include/newlib ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        say "installing Debian package libnewlib-dev (for the firmware's ESP-IDF compile check)"
        apt-get update -qq >>"$LOG" 2>&1 || true
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libnewlib-dev >>"$LOG" 2>&1 || \
            say "libnewlib-dev not installed: make -C firmware idf-check will skip"
    else
        say "libnewlib-dev is missing: make -C firmware idf-check will skip (apt-get install libnewlib-dev)"
    fi
fi

PYVER=$(python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')
if [ "$PYVER" != "3.11" ]; then
    echo "bootstrap: the ROS 2 Jazzy wheels are built for CPython 3.11; python3 is $PYVER" >&2
    exit 1
fi

# 1. virtual environment and wheels
VENV_STAMP=$VENV/.stamp-requirements
if [ ! -f "$VENV_STAMP" ] || [ requirements/base.txt -nt "$VENV_STAMP" ] \
        || [ requirements/ros.txt -nt "$VENV_STAMP" ]; then
    say "creating .venv and installing requirements (log: log/bootstrap.log)"
    [ -x "$PY" ] || python3 -m venv "$VENV"
    "$PY" -m pip install -q --disable-pip-version-check -r requirements/base.txt \
        -r requirements/ros.txt >>"$LOG" 2>&1 || { tail -n 30 "$LOG" >&2; exit 1; }
    "$PY" tools/fix_cmake_paths.py >>"$LOG" 2>&1
    touch "$VENV_STAMP"
fi

# 2. colcon build of both packages (symlink install: source edits need no rebuild)
# Rebuild when the package definitions change or files are added/removed under config/ (edits of
# existing files need no rebuild: the install tree links to them).
BUILD_STAMP=$ROOT/install/.stamp-build
CONFIG_LIST=$(find config -type f 2>/dev/null | sort | md5sum | cut -d' ' -f1)
if [ ! -f "$BUILD_STAMP" ] || [ "$VENV_STAMP" -nt "$BUILD_STAMP" ] \
        || [ "$(cat "$BUILD_STAMP")" != "$CONFIG_LIST" ] \
        || [ -n "$(find package.xml setup.py setup.cfg peltier_chamber_msgs -newer "$BUILD_STAMP" -print -quit)" ]; then
    say "colcon build of peltier_chamber and peltier_chamber_msgs"
    (
        export PATH=$VENV/bin:$PATH
        export AMENT_PREFIX_PATH=$VENV CMAKE_PREFIX_PATH=$VENV
        colcon build --base-paths . peltier_chamber_msgs --symlink-install \
            --build-base build --install-base install \
            --event-handlers console_cohesion- summary+ \
            --cmake-args -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF
    ) >>"$LOG" 2>&1 || { tail -n 40 "$LOG" >&2; echo "bootstrap: colcon build failed (log/bootstrap.log)" >&2; exit 1; }
    echo "$CONFIG_LIST" > "$BUILD_STAMP"
fi
say "ready: . ./env.sh"
