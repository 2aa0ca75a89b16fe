#!/usr/bin/env bash
# Builds the interface packages of interfaces/ (control_msgs' actions the hand serves) into a
# pip environment, as a ROS install tree whose prefix is the venv itself: the libraries go to
# VENV/lib (on the wheels' library path), the Python package to its site-packages, the type
# descriptions and the ament index to VENV/share.
#
#   interfaces/build_into_venv.sh VENV        (make's install step runs it)
#
# PyPI's rosidl and ament_cmake wheels carry CMake exports that name the Python and numpy
# include directories of the machine that built them; the build points them at this venv's
# (TCP_PYTHON_INCLUDE_DIRS, read by each interface package's CMakeLists.txt). A ROS install
# never runs this: colcon skips interfaces/ (COLCON_IGNORE) and rosdep installs the
# distribution's control_msgs, which nothing here shadows.
set -euo pipefail
venv=$(cd "${1:?usage: build_into_venv.sh VENV}" && pwd)
here=$(cd "$(dirname "$0")" && pwd)
py="$venv/bin/python"
python_inc=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
numpy_inc=$("$py" -c 'import numpy; print(numpy.get_include())')
for pkg in control_msgs tf2_msgs moveit_msgs; do
  build="$venv/build/$pkg"
  mkdir -p "$build"
  PATH="$venv/bin:$PATH" cmake -S "$here/$pkg" -B "$build" -Wno-dev \
    -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
    -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
    -DPython3_EXECUTABLE="$py" -DTCP_PYTHON_INCLUDE_DIRS="$python_inc;$numpy_inc" \
    > "$build/configure.log" || { tail -40 "$build/configure.log"; exit 1; }
  PATH="$venv/bin:$PATH" cmake --build "$build" --parallel 2 > "$build/build.log" \
    || { tail -40 "$build/build.log"; exit 1; }
  cmake --install "$build" > "$build/install.log"
done
"$py" -c 'from control_msgs.action import FollowJointTrajectory, GripperCommand, ParallelGripperCommand'
