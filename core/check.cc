#include "core/check.h"

#include <spdlog/spdlog.h>

#include <cstdlib>

namespace holocap::internal {

void CheckFailed(std::string_view condition, std::string_view message,
                 const std::source_location& where) {
  spdlog::critical("CHECK failed at {}:{} in {}: {}{}{}", where.file_name(), where.line(),
                   where.function_name(), condition, message.empty() ? "" : ": ", message);
  spdlog::shutdown();
  std::abort();
}

}  // namespace holocap::internal
