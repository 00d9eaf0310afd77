#include "calib/rig.h"

#include <fmt/format.h>

#include <set>

namespace holocap::calib {

const Sensor* Rig::Find(const std::string& id) const {
  for (const Sensor& s : sensors)
    if (s.id == id) return &s;
  return nullptr;
}

int Rig::IndexOf(const std::string& id) const {
  for (size_t i = 0; i < sensors.size(); ++i)
    if (sensors[i].id == id) return static_cast<int>(i);
  return -1;
}

namespace {
bool ValidId(const std::string& id) {
  if (id.empty()) return false;
  for (char c : id)
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-')) return false;
  return true;
}
}  // namespace

Status Rig::Validate() const {
  if (sensors.empty()) return InvalidArgumentError("the rig has no sensors");
  std::set<std::string> seen;
  for (const Sensor& s : sensors) {
    if (!ValidId(s.id))
      return InvalidArgumentError(fmt::format("sensor id '{}' must match [a-z0-9_-]+ (it is also a folder name)", s.id));
    if (!seen.insert(s.id).second) return InvalidArgumentError(fmt::format("sensor id '{}' appears twice", s.id));
    HOLOCAP_RETURN_IF_ERROR(s.depth.Validate().WithContext(fmt::format("sensor '{}' depth", s.id)));
    HOLOCAP_RETURN_IF_ERROR(s.color.Validate().WithContext(fmt::format("sensor '{}' color", s.id)));
    if (!(s.depth_unit_m > 0))
      return InvalidArgumentError(fmt::format("sensor '{}': depth unit_m must be positive", s.id));
    if (!(s.min_depth_m >= 0 && s.max_depth_m > s.min_depth_m))
      return InvalidArgumentError(fmt::format("sensor '{}': depth range_m [{}, {}] must satisfy 0 <= min < max", s.id,
                                              s.min_depth_m, s.max_depth_m));
    if (!IsRigid(s.world_T_depth.matrix(), 1e-5))
      return InvalidArgumentError(fmt::format("sensor '{}': world_T_depth is not a rigid transform", s.id));
    if (!IsRigid(s.color_T_depth.matrix(), 1e-5))
      return InvalidArgumentError(fmt::format("sensor '{}': color_T_depth is not a rigid transform", s.id));
  }
  return OkStatus();
}

}  // namespace holocap::calib
