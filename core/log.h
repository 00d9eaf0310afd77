// Logging with spdlog: human text on stderr (colour only on a TTY without NO_COLOR), plus an
// optional JSON-lines file sink for daemons: one object per line with time, level, logger and
// message.
#pragma once

#include <string>

#include "core/status.h"

namespace holocap {

struct LogOptions {
  std::string level = "info";  // trace, debug, info, warn, error, critical, off
  std::string json_path;       // empty: no JSON sink
  bool quiet = false;          // stderr shows warnings and errors only
};

// Replaces the default logger. kInvalidArgument for an unknown level, kNotFound when the JSON
// file cannot be opened.
Status InitLogging(const LogOptions& options);

}  // namespace holocap
