// Opens the SensorSource a rig.yaml `source:` map names (capture_rig.h). Sources that share state
// across sensors (the simulator of sim:) find it in the SourceContext.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <string>

#include "calib/rig.h"
#include "capture/source/capture_rig.h"
#include "capture/source/sensor_source.h"

namespace holocap::capture {

class SimHub;

struct SourceContext {
  std::filesystem::path source_dir;  // the source tree (configs/ for sim subjects)
  std::map<std::string, std::shared_ptr<SimHub>> sim_hubs;  // by config path
};

// kInvalidArgument for a URI whose scheme is not built in (aravis without libaravis, ...) or
// whose keys are wrong; open errors of the source pass through naming the URI.
Result<std::unique_ptr<SensorSource>> OpenSensorSource(const SensorSourceSpec& spec, const calib::Rig& rig,
                                                       int sensor_index, SourceContext* context);

}  // namespace holocap::capture
