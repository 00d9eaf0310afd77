#include "capture/source/capture_rig.h"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "calib/rig_io.h"
#include "core/config.h"

namespace holocap::capture {
namespace {

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::string line;
  std::istringstream in(text);
  while (std::getline(in, line)) lines.push_back(line);
  return lines;
}

int Indent(const std::string& line) {
  const size_t p = line.find_first_not_of(' ');
  return p == std::string::npos ? -1 : static_cast<int>(p);  // -1: blank line
}

// Comments out the `source:` entry starting at (line, column) and its block continuation lines.
Status BlankOut(const std::string& name, int line, int column, std::vector<std::string>* lines) {
  std::string& first = (*lines)[line];
  if (first.substr(0, column).find('-') != std::string::npos)
    return InvalidArgumentError(fmt::format("{}:{}: key 'source' is the first key of its sensor; put it after 'id:'",
                                            name, line + 1));
  first.insert(static_cast<size_t>(column), "#");
  for (size_t l = line + 1; l < lines->size(); ++l) {
    std::string& s = (*lines)[l];
    const int indent = Indent(s);
    if (indent < 0) continue;
    if (indent <= column) break;
    s.insert(static_cast<size_t>(indent), "#");
  }
  return OkStatus();
}

Result<SourceUri> UriAt(const std::string& name, const YAML::Node& node, const std::string& key, int sensor) {
  const YAML::Mark m = node.Mark();
  if (!node.IsScalar())
    return InvalidArgumentError(fmt::format("{}:{}:{}: key 'sensors[{}].source.{}': expected a URI string", name,
                                            m.line + 1, m.column + 1, sensor, key));
  Result<SourceUri> uri = ParseSourceUri(node.as<std::string>());
  if (!uri.ok())
    return uri.status().WithContext(
        fmt::format("{}:{}:{}: key 'sensors[{}].source.{}'", name, m.line + 1, m.column + 1, sensor, key));
  return uri;
}

}  // namespace

Result<CaptureRig> ParseCaptureRig(const std::string& text, const std::string& name) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    return InvalidArgumentError(fmt::format("{}:{}:{}: {}", name, e.mark.line + 1, e.mark.column + 1, e.msg));
  }
  const YAML::Node sensors = root.IsMap() ? root["sensors"] : YAML::Node();
  if (!sensors || !sensors.IsSequence())
    return InvalidArgumentError(fmt::format("{}: expected a map with a 'sensors' list", name));
  std::vector<std::string> lines = Lines(text);
  CaptureRig out;
  for (size_t i = 0; i < sensors.size(); ++i) {
    const YAML::Node s = sensors[i];
    const YAML::Mark sm = s.Mark();
    if (!s.IsMap()) continue;  // ParseRig reports it
    YAML::Node key_node, value;
    bool found = false;
    for (auto it = s.begin(); it != s.end(); ++it)
      if (it->first.IsScalar() && it->first.as<std::string>() == "source") {
        key_node = it->first;
        value = it->second;
        found = true;
      }
    if (!found)
      return InvalidArgumentError(fmt::format(
          "{}:{}:{}: key 'sensors[{}].source': missing (add e.g. source: {{depth: \"replay:takes/walk\"}})", name,
          sm.line + 1, sm.column + 1, i));
    const YAML::Mark km = key_node.Mark();
    if (!value.IsMap())
      return InvalidArgumentError(fmt::format("{}:{}:{}: key 'sensors[{}].source': expected a map {{depth: URI, "
                                              "color: URI}}",
                                              name, km.line + 1, km.column + 1, i));
    SensorSourceSpec spec;
    bool has_depth = false;
    for (auto it = value.begin(); it != value.end(); ++it) {
      const std::string k = it->first.as<std::string>();
      if (k == "depth") {
        HOLOCAP_ASSIGN_OR_RETURN(spec.depth, UriAt(name, it->second, k, static_cast<int>(i)));
        has_depth = true;
      } else if (k == "color") {
        HOLOCAP_ASSIGN_OR_RETURN(SourceUri c, UriAt(name, it->second, k, static_cast<int>(i)));
        spec.color = std::move(c);
      } else {
        const YAML::Mark m = it->first.Mark();
        return InvalidArgumentError(fmt::format("{}:{}:{}: key 'sensors[{}].source.{}': unknown key (valid: depth, "
                                                "color)",
                                                name, m.line + 1, m.column + 1, i, k));
      }
    }
    if (!has_depth)
      return InvalidArgumentError(fmt::format("{}:{}:{}: key 'sensors[{}].source.depth': missing (every sensor needs "
                                              "a depth source)",
                                              name, km.line + 1, km.column + 1, i));
    if (spec.color && (spec.depth.scheme == "replay" || spec.depth.scheme == "sim"))
      return InvalidArgumentError(fmt::format("{}:{}:{}: key 'sensors[{}].source.color': {} sources carry colour "
                                              "with depth (remove 'color')",
                                              name, km.line + 1, km.column + 1, i, spec.depth.scheme));
    if (km.line < 0 || km.line >= static_cast<int>(lines.size()) || km.column < 0)
      return InvalidArgumentError(fmt::format("{}: cannot locate key 'sensors[{}].source' in the text", name, i));
    HOLOCAP_RETURN_IF_ERROR(BlankOut(name, km.line, km.column, &lines));
    out.sources.push_back(std::move(spec));
  }
  std::string rest;
  for (const std::string& l : lines) rest += l + "\n";
  HOLOCAP_ASSIGN_OR_RETURN(Config config, Config::Parse(rest, name));
  HOLOCAP_ASSIGN_OR_RETURN(out.rig, calib::ParseRig(config.root()));
  if (out.rig.sensors.size() != out.sources.size())
    return InternalError(fmt::format("{}: {} sensors but {} sources", name, out.rig.sensors.size(), out.sources.size()));
  return out;
}

Result<CaptureRig> LoadCaptureRig(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(fmt::format("{}: cannot open the rig file (check the path)", path));
  std::stringstream ss;
  ss << in.rdbuf();
  HOLOCAP_ASSIGN_OR_RETURN(CaptureRig rig, ParseCaptureRig(ss.str(), path));
  // replay: and sim: paths are relative to the rig file's folder unless absolute.
  const std::filesystem::path base = std::filesystem::path(path).parent_path();
  for (SensorSourceSpec& s : rig.sources)
    if ((s.depth.scheme == "replay" || s.depth.scheme == "sim") && std::filesystem::path(s.depth.target).is_relative() &&
        !base.empty())
      s.depth.target = (base / s.depth.target).lexically_normal().string();
  return rig;
}

}  // namespace holocap::capture
