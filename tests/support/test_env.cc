#include "support/test_env.h"

#include <sys/wait.h>

#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>

namespace holocap::testing {

namespace fs = std::filesystem;

// The build system bakes both trees in (tests/CMakeLists.txt); the environment may override.
fs::path SourceDir() {
  if (const char* s = std::getenv("HOLOCAP_SOURCE_DIR")) return s;
  return HOLOCAP_TEST_SOURCE_DIR;
}

fs::path BinaryDir() {
  if (const char* s = std::getenv("HOLOCAP_BINARY_DIR")) return s;
  return HOLOCAP_TEST_BINARY_DIR;
}

fs::path SharedDataDir() {
  if (const char* s = std::getenv("HOLOCAP_SHARED_DATA")) return s;
  return SourceDir().parent_path() / "shared" / "data";
}

ScratchDir::ScratchDir(const std::string& tag) {
  std::random_device rd;
  for (int attempt = 0; attempt < 100; ++attempt) {
    fs::path p = fs::temp_directory_path() / (tag + "-" + std::to_string(rd()));
    if (fs::create_directory(p)) {
      path_ = p;
      return;
    }
  }
  ADD_FAILURE() << "cannot create a scratch directory";
}

ScratchDir::~ScratchDir() {
  std::error_code ec;
  if (!path_.empty()) fs::remove_all(path_, ec);
}

void WriteFile(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary);
  out << text;
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

CommandRun RunHolocap(const std::string& args, const std::string& prefix) {
  ScratchDir dir("holocap-cli-run");
  const std::string cmd = (prefix.empty() ? "" : prefix + " ") + (BinaryDir() / "bin/holocap").string() + " " + args +
                          " >" + (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(cmd.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, ReadFile(dir / "out"), ReadFile(dir / "err")};
}

}  // namespace holocap::testing
