#include "capture/source/source_factory.h"

#include <fmt/format.h>

#include "capture/source/replay_source.h"
#include "capture/source/sim_source.h"

namespace holocap::capture {

// Defined in aravis_source.cc / usb_source.cc when those are built (HOLOCAP_CAPTURE_ARAVIS,
// HOLOCAP_CAPTURE_USB: capture/CMakeLists.txt, when pkg-config finds the library).
#ifdef HOLOCAP_CAPTURE_ARAVIS
Result<std::unique_ptr<SensorSource>> OpenAravisSource(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                       int sensor_index);
#else
Result<std::unique_ptr<SensorSource>> OpenAravisSource(const SensorSourceSpec& spec, const calib::Sensor&, int) {
  return InvalidArgumentError(fmt::format(
      "source '{}': this holocap was built without Aravis (install libaravis-dev: scripts/install-deps.sh, then "
      "reconfigure)", spec.depth.text));
}
#endif
#ifdef HOLOCAP_CAPTURE_USB
Result<std::unique_ptr<SensorSource>> OpenUsbSource(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                    int sensor_index);
#else
Result<std::unique_ptr<SensorSource>> OpenUsbSource(const SensorSourceSpec& spec, const calib::Sensor&, int) {
  return InvalidArgumentError(fmt::format(
      "source '{}': this holocap was built without libusb (install libusb-1.0-0-dev: scripts/install-deps.sh, then "
      "reconfigure)", spec.depth.text));
}
#endif

Result<std::unique_ptr<SensorSource>> OpenSensorSource(const SensorSourceSpec& spec, const calib::Rig& rig,
                                                       int sensor_index, SourceContext* context) {
  if (sensor_index < 0 || sensor_index >= static_cast<int>(rig.sensors.size()))
    return InvalidArgumentError(fmt::format("sensor index {} is not in the rig", sensor_index));
  const calib::Sensor& sensor = rig.sensors[sensor_index];
  const std::string& scheme = spec.depth.scheme;
  if (scheme == "replay") {
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<ReplaySource> s, ReplaySource::Open(spec.depth, sensor, sensor_index));
    return std::unique_ptr<SensorSource>(std::move(s));
  }
  if (scheme == "sim") {
    std::shared_ptr<SimHub>& hub = context->sim_hubs[spec.depth.target];
    if (!hub) {
      Result<std::shared_ptr<SimHub>> created = SimHub::Create(spec.depth.target, rig, context->source_dir);
      if (!created.ok()) {
        context->sim_hubs.erase(spec.depth.target);
        return created.status().WithContext(fmt::format("source '{}'", spec.depth.text));
      }
      hub = std::move(*created);
    }
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SimSource> s, SimSource::Open(spec.depth, hub, sensor_index));
    return std::unique_ptr<SensorSource>(std::move(s));
  }
  if (scheme == "aravis") return OpenAravisSource(spec, sensor, sensor_index);
  if (scheme == "usb") return OpenUsbSource(spec, sensor, sensor_index);
  return InvalidArgumentError(fmt::format("source '{}': unknown scheme '{}'", spec.depth.text, scheme));
}

}  // namespace holocap::capture
