// `holocap devices [--cameras] [--json]`: the OpenCL platforms and devices, with the default
// marked; with --cameras also the capture devices (Aravis, USB; capture/source/device_listing.h)
// with the `source:` URI of each.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <cstdio>

#include "capture/source/device_listing.h"
#include "core/cl/context.h"
#include "server/cli/command.h"

namespace holocap::server {
namespace {

std::string Bytes(uint64_t b) {
  if (b >= (1ull << 30)) return fmt::format("{:.1f} GiB", b / double(1ull << 30));
  if (b >= (1ull << 20)) return fmt::format("{:.1f} MiB", b / double(1ull << 20));
  return fmt::format("{:.0f} KiB", b / 1024.0);
}

class DevicesCommand final : public Command {
 public:
  explicit DevicesCommand(CLI::App& app)
      : Command(app.add_subcommand("devices", "List OpenCL platforms and devices; * marks the default")) {
    subcommand_->add_flag("--json", json_, "Print JSON instead of a table (with --cameras: {opencl, cameras, notes})");
    subcommand_->add_flag("--cameras", cameras_,
                          "Also list capture devices (Aravis, USB) with the source: URI to paste into rig.yaml");
  }

  static nlohmann::json CamerasJson(const capture::DeviceListing& l) {
    nlohmann::json out = nlohmann::json::array();
    for (const capture::CaptureDeviceInfo& d : l.devices)
      out.push_back({{"kind", d.kind}, {"id", d.id}, {"vendor", d.vendor}, {"model", d.model}, {"serial", d.serial},
                     {"address", d.address}, {"protocol", d.protocol}, {"uvc", d.uvc}, {"uri", d.uri}});
    return out;
  }

  static void PrintCameras(const capture::DeviceListing& l) {
    std::printf("capture devices:\n");
    if (l.devices.empty()) std::printf("  none\n");
    for (const capture::CaptureDeviceInfo& d : l.devices) {
      if (d.kind == "usb")
        std::printf("  usb    %s  %s%s, %s, %s\n", d.id.c_str(), d.model.empty() ? "" : (d.model + ", ").c_str(),
                    d.serial.empty() ? "no serial" : ("serial " + d.serial).c_str(), d.address.c_str(),
                    d.uvc ? "UVC video streaming" : "no UVC streaming interface");
      else
        std::printf("  aravis %s  %s %s, serial %s, %s, %s\n", d.id.c_str(), d.vendor.c_str(), d.model.c_str(),
                    d.serial.c_str(), d.address.c_str(), d.protocol.c_str());
      std::printf("         source: %s\n", d.uri.c_str());
    }
    for (const std::string& n : l.notes) std::printf("  (%s)\n", n.c_str());
  }

  Status Run(const GlobalOptions& global) override {
    Result<std::vector<cl::DeviceInfo>> listed = cl::ListDevices();
    if (!listed.ok() && !cameras_) return listed.status();
    std::vector<cl::DeviceInfo> devices = listed.ok() ? *listed : std::vector<cl::DeviceInfo>{};
    capture::DeviceListing cams;
    if (cameras_) cams = capture::ListCaptureDevices();
    int selected = -1;
    if (!devices.empty()) {
      if (global.device >= 0) {
        if (global.device >= static_cast<int>(devices.size()))
          return NotFoundError(fmt::format("--device {}: there are {} devices", global.device, devices.size()));
        selected = global.device;
      } else {
        HOLOCAP_ASSIGN_OR_RETURN(selected, cl::DefaultDeviceIndex(devices));
      }
    }
    if (json_) {
      nlohmann::json out = nlohmann::json::array();
      for (const cl::DeviceInfo& d : devices) {
        out.push_back({{"index", d.index}, {"default", d.index == selected}, {"platform", d.platform_name},
                       {"platform_version", d.platform_version}, {"name", d.name}, {"vendor", d.vendor},
                       {"type", d.type}, {"compute_units", d.compute_units},
                       {"global_memory_bytes", d.global_memory_bytes}, {"local_memory_bytes", d.local_memory_bytes},
                       {"max_allocation_bytes", d.max_allocation_bytes}, {"opencl_c_version", d.opencl_c_version},
                       {"device_version", d.device_version}, {"driver_version", d.driver_version},
                       {"int64_atomics", d.int64_atomics}, {"fp64", d.fp64}});
      }
      if (cameras_) {
        nlohmann::json all = {{"opencl", out}, {"cameras", CamerasJson(cams)}, {"notes", cams.notes}};
        std::printf("%s\n", all.dump(2).c_str());
      } else {
        std::printf("%s\n", out.dump(2).c_str());
      }
      return OkStatus();
    }
    if (devices.empty() && cameras_) {
      std::printf("no OpenCL devices%s\n", listed.ok() ? "" : (": " + listed.status().message()).c_str());
      PrintCameras(cams);
      return OkStatus();
    }
    if (devices.empty()) {
      std::printf("no OpenCL devices (install pocl-opencl-icd or a GPU vendor's ICD)\n");
      return NotFoundError("no OpenCL device found");
    }
    int platform = -1;
    for (const cl::DeviceInfo& d : devices) {
      if (d.platform_index != platform) {
        platform = d.platform_index;
        std::printf("platform %d: %s (%s)\n", platform, d.platform_name.c_str(), d.platform_version.c_str());
      }
      std::printf("  %c [%d] %s\n", d.index == selected ? '*' : ' ', d.index, d.name.c_str());
      std::printf("        type %s, %u compute units, global %s, local %s, max alloc %s\n", d.type.c_str(),
                  d.compute_units, Bytes(d.global_memory_bytes).c_str(), Bytes(d.local_memory_bytes).c_str(),
                  Bytes(d.max_allocation_bytes).c_str());
      std::printf("        %s; %s; driver %s; int64 atomics %s\n", d.opencl_c_version.c_str(),
                  d.device_version.c_str(), d.driver_version.c_str(), d.int64_atomics ? "yes" : "no");
    }
    std::printf("* default device; choose another with --device N or HOLOCAP_DEVICE=N\n");
    if (cameras_) PrintCameras(cams);
    return OkStatus();
  }

 private:
  bool json_ = false;
  bool cameras_ = false;
};

}  // namespace

std::unique_ptr<Command> AddDevicesCommand(CLI::App& app) { return std::make_unique<DevicesCommand>(app); }

}  // namespace holocap::server
