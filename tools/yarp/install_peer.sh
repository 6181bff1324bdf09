#!/usr/bin/env bash
# Install a real YARP 3.5 peer (yarpserver, yarp, yarpdev and the `yarp` Python bindings)
# from PyPI's yarp-middleware 3.5.0 source package into a separate venv (default .venv-yarp),
# for `make test-yarp`. Took 23 min here (2 cores shared, load ~10); re-running is a no-op.
#
# What the sdist needs on a current Debian/GCC 12 toolchain:
#   * cmake < 4 (CMake 4 refuses its cmake_minimum_required),
#   * swig 4.0.2 (from PyPI; the release current with YARP 3.5) for the bindings,
#   * SKIP_ACE (ACE is not on PyPI; set in toolchain.cmake),
#   * CXXFLAGS="-include fix_gcc12.h" (standard headers GCC 12 no longer pulls in),
#   * CMAKE_TOOLCHAIN_FILE=toolchain.cmake (extra CMake options; setup.py fixes the rest).
# The build runs without pip's build isolation so that these pinned build tools are used.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
VENV="${YARP_VENV:-$ROOT/.venv-yarp}"
PYTHON="${PYTHON:-python3}"
JOBS="${YARP_BUILD_JOBS:-2}"

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "import yarp" 2>/dev/null \
   && [ -x "$VENV/bin/yarpserver" ]; then
  echo "YARP peer already installed in $VENV"
  exit 0
fi

"$PYTHON" -m venv "$VENV"
export PATH="$VENV/bin:$PATH"
CONSTRAINTS="$(mktemp)"
trap 'rm -f "$CONSTRAINTS"' EXIT
echo 'cmake<4' > "$CONSTRAINTS"
export PIP_CONSTRAINT="$CONSTRAINTS"

"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q wheel 'setuptools>=45' 'setuptools_scm[toml]>=6.0' \
  'cmake-build-extension>=0.3.2' 'cmake>=3.18.2,<4' ninja ycm_cmake_modules 'swig==4.0.2' numpy pytest

export CXXFLAGS="-include $HERE/fix_gcc12.h ${CXXFLAGS:-}"
export CMAKE_TOOLCHAIN_FILE="$HERE/toolchain.cmake"
export CMAKE_BUILD_PARALLEL_LEVEL="$JOBS"
export MAKEFLAGS="-j$JOBS"
nice -n 10 "$VENV/bin/python" -m pip install -v --no-build-isolation \
  --no-binary yarp-middleware 'yarp-middleware==3.5.0'

"$VENV/bin/python" -c "import yarp; print('import yarp OK, YARP', yarp.getYarpVersion() if hasattr(yarp, 'getYarpVersion') else '?')"
test -x "$VENV/bin/yarpserver"
echo "YARP peer installed in $VENV"
