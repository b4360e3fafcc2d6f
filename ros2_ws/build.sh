#!/usr/bin/env bash
# Build the colcon workspace (interface package + ament_python package) against the ROS 2 Jazzy
# wheels installed in the project's venv. Idempotent; called by `make setup`.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
venv="${1:-$here/../.venv}"
venv="$(cd "$venv" && pwd)"
py="$venv/bin/python"

# The wheels' generated CMake exports hard-code the include directories of the machine they were
# built on (/opt/python/cp311-cp311/...). Point them at this interpreter's and numpy's headers.
py_inc="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
np_inc="$("$py" -c 'import numpy; print(numpy.get_include())')"
if [ ! -f "$py_inc/Python.h" ]; then
  echo "Python headers not found in $py_inc: on Debian run 'apt-get install python3-dev'" >&2
  exit 1
fi
for f in "$venv"/share/*/cmake/export_*__rosidl_generator_pyExport.cmake; do
  if grep -q '/opt/python/cp311-cp311' "$f"; then
    sed -i -E "s#INTERFACE_INCLUDE_DIRECTORIES \"/opt/python/cp311-cp311/include/python3\.11;[^\"]*\"#INTERFACE_INCLUDE_DIRECTORIES \"$py_inc;$np_inc\"#" "$f"
  fi
done

export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export PATH="$venv/bin:$PATH"
cd "$here"
# the ament_python package is a copy of src/ems_dp: a module moved or removed there must not stay behind
# in the build and install trees (it would shadow its new place); their numba caches stay
src="$here/../src/ems_dp"
for tree in "$here"/build/ems_dp/build/lib/ems_dp "$here"/install/ems_dp/lib/python3*/site-packages/ems_dp; do
  [ -d "$tree" ] || continue
  (cd "$tree" && find . -name '*.py' -not -path '*/__pycache__/*' | while read -r f; do
     [ -e "$src/$f" ] || rm -f "$f"; done)
done
"$venv/bin/colcon" --log-base "$here/log" build --base-paths "$here/src" --build-base "$here/build" \
  --install-base "$here/install" --event-handlers console_direct- \
  --cmake-args -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release
