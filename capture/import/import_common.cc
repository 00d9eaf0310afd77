#include "capture/import/import_common.h"

#include <fmt/format.h>

#include <Eigen/LU>
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>

namespace holocap::capture::internal {

Result<std::vector<double>> ReadNumberFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return NotFoundError(fmt::format("{}: no such file", path.string()));
  std::vector<double> values;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line[0] == '#') continue;
    std::istringstream tokens(line);
    std::string token;
    while (tokens >> token) {
      double v = 0;
      auto [p, ec] = std::from_chars(token.data(), token.data() + token.size(), v);
      if (ec != std::errc() || p != token.data() + token.size() || !std::isfinite(v))
        return InvalidArgumentError(fmt::format("{}:{}: '{}' is not a number", path.string(), line_no, token));
      values.push_back(v);
    }
  }
  if (in.bad()) return DataLossError(fmt::format("{}: read error", path.string()));
  return values;
}

}  // namespace holocap::capture::internal
