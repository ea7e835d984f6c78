#!/usr/bin/env bash
# Build the interface package msg_defs/ (symlearn_msgs) with colcon, installing
# it into the virtual environment, which is the ament prefix of the ROS wheels.
#
# The wheels' exported CMake files carry two include paths from the machine
# they were built on; they are rewritten to this interpreter's Python and numpy
# include directories first (idempotent).
set -euo pipefail
venv=$(cd "${1:?usage: build_msgs.sh VENV}" && pwd)
py="$venv/bin/python"
top=$(cd "$(dirname "$0")/.." && pwd)

py_inc=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
np_inc=$("$py" -c 'import numpy; print(numpy.get_include())')
{ grep -rlZ --include='*.cmake' '/opt/python/cp311-cp311' "$venv/share" 2>/dev/null || true; } \
  | xargs -0 -r sed -i \
      -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#${np_inc}#g" \
      -e "s#/opt/python/cp311-cp311/include/python3.11#${py_inc}#g"

export AMENT_PREFIX_PATH="$venv"
export CMAKE_PREFIX_PATH="$venv"
export PATH="$venv/bin:$PATH"
cd "$top"
"$venv/bin/colcon" --log-base "$venv/build-msgs/log" build \
  --base-paths msg_defs \
  --build-base "$venv/build-msgs" \
  --install-base "$venv" \
  --merge-install \
  --event-handlers console_cohesion- status- summary+ \
  --cmake-args -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release
"$py" -c 'import symlearn_msgs.msg, symlearn_msgs.srv, symlearn_msgs.action; print("symlearn_msgs importable")'
