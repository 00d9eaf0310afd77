// YAML configuration (yaml-cpp) whose every error names the file, the line and the key.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(Config config, Config::Load("configs/pipeline/default.yaml"));
//   HOLOCAP_RETURN_IF_ERROR(config.ApplyOverride("fusion.voxel_m=0.004"));   // --set
//   HOLOCAP_ASSIGN_OR_RETURN(double voxel_m, config.root().Get<double>("fusion.voxel_m"));
//   // a wrong type → "default.yaml:7:12: key 'fusion.voxel_m': expected a number, got 'big'"
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace holocap {

struct ConfigNodeImpl;
struct ConfigSource;

// A node of a loaded config: a YAML node plus where it came from (file and key path). Cheap to
// copy; shares the document.
class ConfigNode {
 public:
  ConfigNode();
  ~ConfigNode();
  ConfigNode(const ConfigNode&);
  ConfigNode& operator=(const ConfigNode&);

  // Dotted key paths ("depth.K") reach into maps. Missing intermediate maps count as missing.
  bool Has(std::string_view key) const;
  // kNotFound "<file>:<line>: missing key '<path>'" when absent.
  Result<ConfigNode> Child(std::string_view key) const;
  // Element `index` of a sequence node.
  Result<ConfigNode> Element(size_t index) const;

  // Required value. kNotFound when absent, kInvalidArgument on a wrong type or malformed value.
  // T: bool, int, int64_t, uint64_t, double, float, std::string, std::vector<double>,
  // std::vector<int>, std::vector<std::string>.
  template <class T>
  Result<T> Get(std::string_view key) const;
  // Optional value: `fallback` when absent, an error when present but of the wrong type.
  template <class T>
  Result<T> GetOr(std::string_view key, T fallback) const;
  // This node's own value.
  template <class T>
  Result<T> As() const;

  bool IsMap() const;
  bool IsSequence() const;
  bool IsScalar() const;
  size_t size() const;                 // elements of a sequence or entries of a map
  std::vector<std::string> Keys() const;  // keys of a map, in file order

  // kInvalidArgument naming the first key that is not in `allowed` (catches typos).
  Status CheckKnownKeys(const std::vector<std::string_view>& allowed) const;

  // "<file>:<line>:<column>" of this node, or "--set <path>" for overridden values.
  std::string Where() const;
  // The dotted key path of this node from the root ("" for the root, "sensors[1].depth").
  const std::string& path() const { return path_; }
  const std::string& file() const;

  // An error from validating options read under this node, placed where it came from: when the
  // message starts with a key path of the config ("refine.steps = 99: must be in [2, 16]"), that
  // key's Where() ("--set refine.steps: …", "reconstruct.yaml:12:10: …"); otherwise the file and
  // the --set keys applied. OK stays OK.
  Status Locate(const Status& status) const;
  // An error for this node: "<where>: key '<path>': <message>".
  Status Error(std::string_view message, StatusCode code = StatusCode::kInvalidArgument) const;

 private:
  friend class Config;
  std::unique_ptr<ConfigNodeImpl> impl_;
  std::shared_ptr<const ConfigSource> source_;
  std::string path_;
};

class Config {
 public:
  // kNotFound when the file cannot be read; kInvalidArgument with file and line when the YAML is
  // malformed.
  static Result<Config> Load(const std::string& path);
  // Parses YAML text; `name` stands for the file in messages.
  static Result<Config> Parse(const std::string& text, const std::string& name);

  // "a.b.c=value": sets (or creates) a key; the value is parsed as YAML ("[1, 2]", "0.5", "on").
  Status ApplyOverride(std::string_view assignment);

  ConfigNode root() const;
  const std::string& file() const;
  // The effective config as YAML text, for the log.
  std::string Dump() const;

 private:
  ConfigNode root_;
};

}  // namespace holocap
