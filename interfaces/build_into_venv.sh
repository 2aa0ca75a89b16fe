#!/usr/bin/env bash
# Builds the interface packages of interfaces/ (control_msgs' actions the hand serves) into a
# pip environment, as a ROS install tree whose prefix is the venv itself: the libraries go to
# VENV/lib (on the wheels' library path), the Python package to its site-packages, the type
# descriptions and the ament index to VENV/share.
#
#   interfaces/build_into_venv.sh VENV        (make's install step runs it)
#
# Each package is built once per set of inputs: its install tree is cached under a content
# hash of them (interfaces/cache.py: the package's folder, this script, the pinned
# generators, the Python, cmake and the compiler) in XDG_CACHE_HOME (or ~/.cache), and a
# later install with the same hash, of this clone or another, copies the tree from there
# after checking every file of it; a corrupt or half-written entry is removed and built
# again. TCP_INTERFACES_CACHE=0 builds without the cache.
#
# Only the typesupports rclpy uses are generated (C, Fast DDS C, introspection C and the
# Python package; interfaces/cmake/rosidl_default_generators/ says why): the build points
# rosidl_default_generators at that subset, for every package here.
#
# PyPI's rosidl and ament_cmake wheels carry CMake exports that name the Python and numpy
# include directories of the machine that built them; the build points them at this venv's
# (TCP_PYTHON_INCLUDE_DIRS, read by each interface package's CMakeLists.txt). A ROS install
# never runs this: colcon skips interfaces/ (COLCON_IGNORE) and rosdep installs the
# distribution's control_msgs, which nothing here shadows.
#
# With PHASES=FILE, each package's time and origin (built, or from the cache) is appended
# to FILE (scripts/install.sh's phase report).
set -euo pipefail
venv=$(cd "${1:?usage: build_into_venv.sh VENV}" && pwd)
here=$(cd "$(dirname "$0")" && pwd)
py="$venv/bin/python"
cache() { PATH="$venv/bin:$PATH" "$py" "$here/cache.py" "$@"; }
ms() { echo $(( $(date +%s%N) / 1000000 )); }
report() {
  local secs
  secs=$(awk "BEGIN { printf \"%.1f\", ($(ms) - $2) / 1000 }")
  printf 'install: %-13s %6s s  %s\n' "$1" "$secs" "$3"
  [ -z "${PHASES:-}" ] || printf '%s\t%s\t%s\n' "$1" "$secs" "$3" >> "$PHASES"
}
site=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
# cmake's install compiles the Python package at the prefix, not under DESTDIR, so an entry
# has no bytecode: it is compiled once installed (the Makefile's processes write none).
compile_py() { "$py" -m compileall -q "$site/$1" > /dev/null; }
python_inc=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
numpy_inc=$("$py" -c 'import numpy; print(numpy.get_include())')
for pkg in control_msgs tf2_msgs moveit_msgs; do
  build="$venv/build/$pkg"
  start=$(ms)
  key=$(cache key "$here/$pkg")
  if [ "${TCP_INTERFACES_CACHE:-1}" != 0 ] && cache install "$pkg" "$key" "$venv"; then
    compile_py "$pkg"
    report "$pkg" "$start" "from the cache (${key:0:12})"
    continue
  fi
  stage="$venv/build/$pkg-stage"
  rm -rf "$stage"
  mkdir -p "$build"
  PATH="$venv/bin:$PATH" cmake -S "$here/$pkg" -B "$build" -Wno-dev \
    -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
    -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
    -Drosidl_default_generators_DIR="$here/cmake/rosidl_default_generators" \
    -DPython3_EXECUTABLE="$py" -DTCP_PYTHON_INCLUDE_DIRS="$python_inc;$numpy_inc" \
    > "$build/configure.log" || { tail -40 "$build/configure.log"; exit 1; }
  PATH="$venv/bin:$PATH" cmake --build "$build" --parallel "$(nproc)" > "$build/build.log" \
    || { tail -40 "$build/build.log"; exit 1; }
  DESTDIR="$stage" cmake --install "$build" > "$build/install.log"
  if [ "${TCP_INTERFACES_CACHE:-1}" != 0 ] \
      && cache store "$pkg" "$key" "$venv" "$stage$venv" > /dev/null \
      && cache install "$pkg" "$key" "$venv"; then
    compile_py "$pkg"
    report "$pkg" "$start" "built, cached (${key:0:12})"
  else
    cp -a "$stage$venv/." "$venv/"
    compile_py "$pkg"
    report "$pkg" "$start" "built (not cached)"
  fi
  rm -rf "$stage"
done
"$py" -c 'from control_msgs.action import FollowJointTrajectory, GripperCommand, ParallelGripperCommand'
