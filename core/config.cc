#include "core/config.h"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

namespace holocap {

struct ConfigSource {
  std::string file;
  std::set<std::string> overridden;  // key paths set by ApplyOverride
};

struct ConfigNodeImpl {
  YAML::Node node;
};

namespace {

std::vector<std::string> SplitKey(std::string_view key) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (start <= key.size()) {
    const size_t dot = key.find('.', start);
    const size_t end = dot == std::string_view::npos ? key.size() : dot;
    parts.emplace_back(key.substr(start, end - start));
    if (dot == std::string_view::npos) break;
    start = dot + 1;
  }
  return parts;
}

std::string JoinPath(const std::string& base, std::string_view key) {
  if (base.empty()) return std::string(key);
  return base + "." + std::string(key);
}

std::string ScalarText(const YAML::Node& n) {
  if (n.IsScalar()) return n.Scalar();
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a map";
  return "nothing";
}

const char* TypeName(const bool*) { return "a boolean (true/false)"; }
const char* TypeName(const int*) { return "an integer"; }
const char* TypeName(const int64_t*) { return "an integer"; }
const char* TypeName(const uint64_t*) { return "a non-negative integer"; }
const char* TypeName(const double*) { return "a number"; }
const char* TypeName(const float*) { return "a number"; }
const char* TypeName(const std::string*) { return "a string"; }

template <class T>
bool ConvertScalar(const YAML::Node& n, T* out) {
  if (!n.IsScalar()) return false;
  try {
    *out = n.as<T>();
  } catch (const YAML::Exception&) {
    return false;
  }
  if constexpr (std::is_floating_point_v<T>) {
    if (!std::isfinite(*out)) return false;
  }
  return true;
}

}  // namespace

ConfigNode::ConfigNode() : impl_(std::make_unique<ConfigNodeImpl>()) {}
ConfigNode::~ConfigNode() = default;
ConfigNode::ConfigNode(const ConfigNode& o)
    : impl_(std::make_unique<ConfigNodeImpl>(*o.impl_)), source_(o.source_), path_(o.path_) {}
ConfigNode& ConfigNode::operator=(const ConfigNode& o) {
  if (this != &o) {
    impl_ = std::make_unique<ConfigNodeImpl>(*o.impl_);
    source_ = o.source_;
    path_ = o.path_;
  }
  return *this;
}

const std::string& ConfigNode::file() const {
  static const std::string kEmpty;
  return source_ ? source_->file : kEmpty;
}

std::string ConfigNode::Where() const {
  if (source_ && source_->overridden.count(path_)) return "--set " + path_;
  const YAML::Mark mark = impl_->node.Mark();
  if (mark.is_null()) return file();
  return fmt::format("{}:{}:{}", file(), mark.line + 1, mark.column + 1);
}

Status ConfigNode::Locate(const Status& status) const {
  if (status.ok()) return status;
  const std::string& m = status.message();
  // The key path the message starts with ("refine.steps = 99: …"), relative to this node or not.
  const size_t end = m.find_first_of(" :=");
  const std::string key = m.substr(0, end);
  if (!key.empty() && key.find('.') != std::string::npos) {
    std::string relative = key;
    if (!path_.empty() && key.rfind(path_ + ".", 0) == 0) relative = key.substr(path_.size() + 1);
    if (Has(relative)) {
      if (Result<ConfigNode> child = Child(relative); child.ok())
        return Status(status.code(), fmt::format("{}: {}", child->Where(), m));
    }
  }
  // Not a key of this config (a default, or a field named by its struct): the --set keys under
  // this node when there are any (the value may be one of them), else this node's place.
  std::string overrides;
  if (source_)
    for (const std::string& k : source_->overridden)
      if (path_.empty() || k.rfind(path_ + ".", 0) == 0) overrides += (overrides.empty() ? "" : ", ") + k;
  if (!overrides.empty()) return Status(status.code(), fmt::format("{} (with --set {}): {}", file(), overrides, m));
  if (path_.empty()) return Status(status.code(), fmt::format("{}: {}", file(), m));
  return Error(m, status.code());
}

Status ConfigNode::Error(std::string_view message, StatusCode code) const {
  if (path_.empty()) return Status(code, fmt::format("{}: {}", Where(), message));
  return Status(code, fmt::format("{}: key '{}': {}", Where(), path_, message));
}

bool ConfigNode::Has(std::string_view key) const { return Child(key).ok(); }

Result<ConfigNode> ConfigNode::Child(std::string_view key) const {
  ConfigNode current = *this;
  for (const std::string& part : SplitKey(key)) {
    const YAML::Node& n = current.impl_->node;
    const std::string child_path = JoinPath(current.path_, part);
    if (!n.IsMap()) {
      if (n.IsDefined() && !n.IsNull())
        return current.Error(fmt::format("expected a map containing '{}', got {}", part, ScalarText(n)));
      return Status(StatusCode::kNotFound,
                    fmt::format("{}: missing key '{}'", current.Where(), child_path));
    }
    const YAML::Node child = static_cast<const YAML::Node&>(n)[part];
    if (!child.IsDefined())
      return Status(StatusCode::kNotFound, fmt::format("{}: missing key '{}'", current.Where(), child_path));
    ConfigNode next;
    next.impl_->node = child;
    next.source_ = source_;
    next.path_ = child_path;
    current = std::move(next);
  }
  return current;
}

Result<ConfigNode> ConfigNode::Element(size_t index) const {
  const YAML::Node& n = impl_->node;
  if (!n.IsSequence()) return Error("expected a list, got " + ScalarText(n));
  if (index >= n.size())
    return Error(fmt::format("has {} elements, element {} was asked for", n.size(), index), StatusCode::kNotFound);
  ConfigNode next;
  next.impl_->node = n[index];
  next.source_ = source_;
  next.path_ = fmt::format("{}[{}]", path_, index);
  return next;
}

bool ConfigNode::IsMap() const { return impl_->node.IsMap(); }
bool ConfigNode::IsSequence() const { return impl_->node.IsSequence(); }
bool ConfigNode::IsScalar() const { return impl_->node.IsScalar(); }
size_t ConfigNode::size() const { return impl_->node.size(); }

std::vector<std::string> ConfigNode::Keys() const {
  std::vector<std::string> keys;
  if (!impl_->node.IsMap()) return keys;
  for (const auto& kv : impl_->node) keys.push_back(kv.first.Scalar());
  return keys;
}

Status ConfigNode::CheckKnownKeys(const std::vector<std::string_view>& allowed) const {
  if (!impl_->node.IsMap()) return OkStatus();
  for (const auto& kv : impl_->node) {
    const std::string& key = kv.first.Scalar();
    bool known = false;
    for (std::string_view a : allowed) known |= (a == key);
    if (!known) {
      std::string list;
      for (std::string_view a : allowed) list += (list.empty() ? "" : ", ") + std::string(a);
      const std::string full = JoinPath(path_, key);
      const YAML::Mark mark = kv.first.Mark();
      const std::string where = source_ && source_->overridden.count(full) ? "--set " + full
                                : mark.is_null() ? file()
                                                 : fmt::format("{}:{}:{}", file(), mark.line + 1, mark.column + 1);
      return InvalidArgumentError(fmt::format("{}: unknown key '{}' (expected one of: {})", where, full, list));
    }
  }
  return OkStatus();
}

template <class T>
Result<T> ConfigNode::As() const {
  const YAML::Node& n = impl_->node;
  if constexpr (std::is_same_v<T, std::vector<double>> || std::is_same_v<T, std::vector<int>> ||
                std::is_same_v<T, std::vector<std::string>>) {
    using E = typename T::value_type;
    if (!n.IsSequence()) return Error(fmt::format("expected a list of {}s, got {}",
                                                  std::is_same_v<E, std::string> ? "string" : "number",
                                                  ScalarText(n)));
    T out;
    for (size_t i = 0; i < n.size(); ++i) {
      E v{};
      if (!ConvertScalar(n[i], &v)) {
        ConfigNode element;
        element.impl_->node = n[i];
        element.source_ = source_;
        element.path_ = fmt::format("{}[{}]", path_, i);
        return element.Error(fmt::format("expected {}, got '{}'", TypeName(&v), ScalarText(n[i])));
      }
      out.push_back(v);
    }
    return out;
  } else {
    T v{};
    if (!ConvertScalar(n, &v)) return Error(fmt::format("expected {}, got '{}'", TypeName(&v), ScalarText(n)));
    return v;
  }
}

template <class T>
Result<T> ConfigNode::Get(std::string_view key) const {
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode child, Child(key));
  return child.As<T>();
}

template <class T>
Result<T> ConfigNode::GetOr(std::string_view key, T fallback) const {
  Result<ConfigNode> child = Child(key);
  if (!child.ok()) {
    if (child.status().code() == StatusCode::kNotFound) return fallback;
    return child.status();
  }
  if (child->impl_->node.IsNull()) return fallback;
  return child->As<T>();
}

#define HOLOCAP_INSTANTIATE_CONFIG(T)                                       \
  template Result<T> ConfigNode::As<T>() const;                             \
  template Result<T> ConfigNode::Get<T>(std::string_view) const;            \
  template Result<T> ConfigNode::GetOr<T>(std::string_view, T) const;
HOLOCAP_INSTANTIATE_CONFIG(bool)
HOLOCAP_INSTANTIATE_CONFIG(int)
HOLOCAP_INSTANTIATE_CONFIG(int64_t)
HOLOCAP_INSTANTIATE_CONFIG(uint64_t)
HOLOCAP_INSTANTIATE_CONFIG(double)
HOLOCAP_INSTANTIATE_CONFIG(float)
HOLOCAP_INSTANTIATE_CONFIG(std::string)
HOLOCAP_INSTANTIATE_CONFIG(std::vector<double>)
HOLOCAP_INSTANTIATE_CONFIG(std::vector<int>)
HOLOCAP_INSTANTIATE_CONFIG(std::vector<std::string>)
#undef HOLOCAP_INSTANTIATE_CONFIG

Result<Config> Config::Parse(const std::string& text, const std::string& name) {
  Config config;
  auto source = std::make_shared<ConfigSource>();
  source->file = name;
  try {
    config.root_.impl_->node = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    return InvalidArgumentError(
        fmt::format("{}:{}:{}: malformed YAML: {}", name, e.mark.line + 1, e.mark.column + 1, e.msg));
  } catch (const YAML::Exception& e) {
    return InvalidArgumentError(fmt::format("{}: malformed YAML: {}", name, e.what()));
  }
  config.root_.source_ = std::move(source);
  return config;
}

Result<Config> Config::Load(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(fmt::format("{}: cannot open the config file (check the path)", path));
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return DataLossError(fmt::format("{}: read error", path));
  return Parse(ss.str(), path);
}

Status Config::ApplyOverride(std::string_view assignment) {
  const size_t eq = assignment.find('=');
  if (eq == std::string_view::npos || eq == 0)
    return InvalidArgumentError(fmt::format("--set '{}': expected key=value, e.g. fusion.voxel_m=0.005", assignment));
  const std::string key(assignment.substr(0, eq));
  const std::string value_text(assignment.substr(eq + 1));
  YAML::Node value;
  try {
    value = YAML::Load(value_text);
  } catch (const YAML::Exception& e) {
    return InvalidArgumentError(fmt::format("--set {}: value '{}' is not valid YAML", key, value_text));
  }
  const std::vector<std::string> parts = SplitKey(key);
  for (const std::string& p : parts)
    if (p.empty()) return InvalidArgumentError(fmt::format("--set '{}': empty key component", key));
  // yaml-cpp nodes are references: walk down, creating maps as needed.
  if (!root_.impl_->node.IsMap()) root_.impl_->node.reset(YAML::Node(YAML::NodeType::Map));
  YAML::Node node;
  node.reset(root_.impl_->node);
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    YAML::Node child;
    child.reset(node[parts[i]]);
    if (!child.IsMap()) {
      if (child.IsDefined() && !child.IsNull())
        return InvalidArgumentError(fmt::format("--set {}: '{}' is not a map", key, parts[i]));
      child.reset(YAML::Node(YAML::NodeType::Map));
      node[parts[i]] = child;
    }
    node.reset(child);
  }
  node[parts.back()] = value;
  auto source = std::make_shared<ConfigSource>(*root_.source_);
  source->overridden.insert(key);
  root_.source_ = std::move(source);
  return OkStatus();
}

ConfigNode Config::root() const { return root_; }
const std::string& Config::file() const { return root_.file(); }

std::string Config::Dump() const {
  YAML::Emitter out;
  out << root_.impl_->node;
  return out.c_str();
}

}  // namespace holocap
