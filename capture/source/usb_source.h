// usb:<vid>:<pid>[:<serial>][?endpoint=0x81&width=W&height=H&max_payload=N&reset_after=N]: a
// UVC-style depth device through a UsbTransport. Each payload starts with a UVC payload header
// (byte 0: header length >= 2; byte 1: bit 0 FID, toggles per frame; bit 1 EOF; bit 2 PTS
// present, then a 32-bit little-endian PTS in µs of the device clock at bytes 2..5; bit 6
// ERR); the payload data of one frame is the frame's Mono16 depth, row-major little-endian, in
// the rig's depth size and unit_m. A frame is delivered on EOF (or on an FID toggle) when it has
// exactly width·height·2 bytes; otherwise it is counted as incomplete and dropped. No colour.
//
// Trouble: `reset_after` (default 3) transfer errors in a row → a device reset (counted); a
// removal (hotplug event or kNoDevice) → kDisconnected until a device with the same vid:pid
// (and serial, when given) arrives, then it is reopened (reconnects counted).
#pragma once

#include <memory>
#include <mutex>

#include "calib/rig.h"
#include "capture/source/capture_rig.h"
#include "capture/source/sensor_source.h"
#include "capture/source/usb_transport.h"

namespace holocap::capture {

class UsbSource final : public SensorSource {
 public:
  static Result<std::unique_ptr<UsbSource>> Open(const SourceUri& uri, const calib::Sensor& sensor, int sensor_index,
                                                 std::unique_ptr<UsbTransport> transport);
  Status Start() override;
  void Stop() override;
  Result<SourceRead> Read(std::chrono::milliseconds timeout) override;
  SourceHealth health() const override;
  const std::string& uri() const override { return uri_.text; }

 private:
  bool Matches(const UsbDeviceInfo& d) const;
  Status OpenDevice();
  void Lose();

  SourceUri uri_;
  std::unique_ptr<UsbTransport> transport_;
  uint16_t vid_ = 0, pid_ = 0;
  std::string serial_;
  uint8_t endpoint_ = 0x81;
  size_t max_payload_ = 16384;
  int reset_after_ = 3;
  int sensor_index_ = 0;
  int width_ = 0, height_ = 0;
  double unit_m_ = 0.001;
  bool open_ = false;
  int errors_in_row_ = 0;
  std::vector<uint8_t> frame_;  // payload bytes of the frame being assembled
  int fid_ = -1;
  uint32_t pts_ = 0;
  bool frame_error_ = false;
  mutable std::mutex mu_;
  SourceHealth health_;
};

}  // namespace holocap::capture
