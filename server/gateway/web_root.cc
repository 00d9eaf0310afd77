#include "server/gateway/web_root.h"

#include <filesystem>

namespace holocap::server {

std::string FindWebRoot(const std::string& explicit_dir) {
  if (!explicit_dir.empty()) return explicit_dir;
  if (std::filesystem::is_regular_file("web/index.html")) return "web";
  const std::filesystem::path source = std::filesystem::path(HOLOCAP_SOURCE_DIR) / "web";
  if (std::filesystem::is_regular_file(source / "index.html")) return source.string();
  return "";
}

}  // namespace holocap::server
