# CMake options for building the yarp-middleware 3.5.0 sdist as a test peer for speakerloc
# (passed with the CMAKE_TOOLCHAIN_FILE environment variable, read by CMake >= 3.21).
# Static libraries (setup.py sets BUILD_SHARED_LIBS=OFF) need position-independent code to
# be linked into the Python extension module.
set(CMAKE_POSITION_INDEPENDENT_CODE ON CACHE BOOL "" FORCE)
set(YARP_COMPILE_EXECUTABLES ON CACHE BOOL "" FORCE)
set(YARP_COMPILE_GUIS OFF CACHE BOOL "" FORCE)
set(YARP_COMPILE_TESTS OFF CACHE BOOL "" FORCE)
set(YARP_COMPILE_EXAMPLES OFF CACHE BOOL "" FORCE)
# ACE is not on PyPI; YARP 3.5 runs without it on Linux.
set(SKIP_ACE ON CACHE BOOL "" FORCE)
# The device plugins would be compiled but not linked into the static yarpdev (see
# README/report); skipping them saves a quarter of the build. The test peer publishes
# sound, images and encoders from Python through the bindings instead.
set(YARP_COMPILE_DEVICE_PLUGINS OFF CACHE BOOL "" FORCE)
