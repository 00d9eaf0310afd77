// Durable, atomic file writes: every writer of holocap output (meshes, manifests, trajectories,
// rigs, images, reports) goes through here, so a crash or a full disk never leaves a half-written
// file under the final name.
#pragma once

#include <string>
#include <string_view>

#include "core/status.h"

namespace holocap {

// Writes `bytes` to `path.tmp`, fsyncs it, renames it over `path` and fsyncs the directory.
// On any failure the temporary file is removed, `path` keeps its previous content, and the error
// is kDataLoss naming the path, the step and errno's text (e.g. "No space left on device").
Status WriteFileAtomically(const std::string& path, std::string_view bytes);

// The whole file as bytes. Errors: kNotFound "PATH: cannot open" (missing or unreadable).
Result<std::string> ReadFileToString(const std::string& path);

// The 1-based line of byte `offset` in `text` (clamped to its end): for "FILE:LINE" messages from
// a parser that reports byte offsets (nlohmann::json's parse_error::byte is offset + 1).
int LineOfOffset(std::string_view text, size_t offset);

}  // namespace holocap
