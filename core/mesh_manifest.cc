#include "core/mesh_manifest.h"
#include "core/file_io.h"

#include <fmt/format.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>

namespace holocap {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kFormat = "holocap-meshes";
constexpr int kVersion = 1;

// Empty when `file` is an acceptable relative path inside the output folder, else why not.
std::string CheckRelativeFile(const std::string& file) {
  if (file.empty()) return "is empty";
  const fs::path p(file);
  if (p.is_absolute()) return fmt::format("'{}' is absolute; use a path relative to the manifest's folder", file);
  for (const fs::path& part : p)
    if (part == "..") return fmt::format("'{}' leaves the output folder ('..')", file);
  return "";
}

const char* JsonTypeName(const json& j) { return j.type_name(); }

}  // namespace

Status WriteMeshManifest(const MeshManifest& manifest, const std::string& path) {
  if (!(manifest.fps > 0) || !std::isfinite(manifest.fps))
    return InvalidArgumentError(fmt::format("{}: fps is {}; it must be positive", path, manifest.fps));
  json frames = json::array();
  std::set<int64_t> seen;
  for (size_t i = 0; i < manifest.frames.size(); ++i) {
    const MeshManifestFrame& f = manifest.frames[i];
    if (const std::string why = CheckRelativeFile(f.file); !why.empty())
      return InvalidArgumentError(fmt::format("{}: frames[{}].file {}", path, i, why));
    if (f.frame < 0 || !seen.insert(f.frame).second)
      return InvalidArgumentError(fmt::format("{}: frames[{}].frame {} is negative or repeated", path, i, f.frame));
    frames.push_back({{"frame", f.frame}, {"file", f.file}});
  }
  // Units and axes as glTF and sequence.yaml have them (metres, +Y up, right-handed), so players
  // and DCC importers need no guess (libraries.md §3).
  const json j = {{"format", kFormat},  {"version", kVersion},        {"fps", manifest.fps},
                  {"units", "m"},       {"up", "+y"},                 {"handedness", "right"},
                  {"frame_count", frames.size()}, {"frames", frames}};
  return WriteFileAtomically(path, j.dump(2) + "\n");
}

Result<MeshManifest> ReadMeshManifest(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec))
    return NotFoundError(fmt::format("{}: no such manifest (a reconstruction output folder holds manifest.json)", path));
  HOLOCAP_ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path));
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    const int line = LineOfOffset(text, e.byte > 0 ? e.byte - 1 : 0);  // e.byte is 1-based
    return InvalidArgumentError(fmt::format("{}:{}: malformed JSON: {}", path, line, e.what()));
  }
  auto error = [&](const std::string& field, const std::string& what) {
    return InvalidArgumentError(fmt::format("{}: {}: {}", path, field, what));
  };
  if (!j.is_object()) return error("(top level)", fmt::format("expected an object, found {}", JsonTypeName(j)));
  if (!j.contains("format")) return error("format", "missing (expected \"holocap-meshes\")");
  if (!j["format"].is_string() || j["format"].get<std::string>() != kFormat)
    return error("format", fmt::format("expected \"{}\", found {}", kFormat, j["format"].dump()));
  if (!j.contains("version")) return error("version", "missing (expected 1)");
  if (!j["version"].is_number_integer() || j["version"].get<int64_t>() != kVersion)
    return error("version", fmt::format("expected {}, found {} (this holocap reads version 1)", kVersion,
                                        j["version"].dump()));
  MeshManifest m;
  if (!j.contains("fps")) return error("fps", "missing (expected a positive number)");
  if (!j["fps"].is_number() || !(j["fps"].get<double>() > 0))
    return error("fps", fmt::format("expected a positive number, found {}", j["fps"].dump()));
  m.fps = j["fps"].get<double>();
  if (!j.contains("frames")) return error("frames", "missing (expected an array of {\"frame\", \"file\"})");
  const json& frames = j["frames"];
  if (!frames.is_array()) return error("frames", fmt::format("expected an array, found {}", JsonTypeName(frames)));
  std::set<int64_t> seen;
  for (size_t i = 0; i < frames.size(); ++i) {
    const json& f = frames[i];
    const std::string at = fmt::format("frames[{}]", i);
    if (!f.is_object()) return error(at, fmt::format("expected an object, found {}", JsonTypeName(f)));
    if (!f.contains("frame")) return error(at + ".frame", "missing (expected a frame number)");
    if (!f["frame"].is_number_integer() || f["frame"].get<int64_t>() < 0)
      return error(at + ".frame", fmt::format("expected a non-negative integer, found {}", f["frame"].dump()));
    if (!f.contains("file")) return error(at + ".file", "missing (expected a string)");
    if (!f["file"].is_string())
      return error(at + ".file", fmt::format("expected a string, found {}", f["file"].dump()));
    MeshManifestFrame entry{f["frame"].get<int64_t>(), f["file"].get<std::string>()};
    if (const std::string why = CheckRelativeFile(entry.file); !why.empty()) return error(at + ".file", why);
    if (!seen.insert(entry.frame).second)
      return error(at + ".frame", fmt::format("frame {} is listed twice", entry.frame));
    m.frames.push_back(std::move(entry));
  }
  return m;
}

}  // namespace holocap
