// The build-time embedding of OpenCL sources (cmake/EmbedKernels.cmake): each program is its
// shared headers in declared order followed by its .cl file. No OpenCL header needed here.
#pragma once

#include <span>
#include <string_view>

namespace holocap::cl {

struct EmbeddedSourcePart {
  std::string_view path;  // relative to the source root, e.g. "core/kernels/depth_to_vertex.cl"
  std::string_view text;
};

struct EmbeddedProgram {
  std::string_view name;                        // the .cl file stem, e.g. "depth_to_vertex"
  std::span<const EmbeddedSourcePart> parts;    // headers first, then the program
  std::string_view sha256;                      // of the concatenated part texts
};

}  // namespace holocap::cl
