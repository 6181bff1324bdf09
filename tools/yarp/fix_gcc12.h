/* Force-included (CXXFLAGS=-include this file) when building YARP 3.5 with GCC >= 12:
 * its sources use these standard headers without including them, relying on older
 * libstdc++ pulling them in transitively. */
#ifdef __cplusplus
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <functional>
#include <iterator>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#endif
