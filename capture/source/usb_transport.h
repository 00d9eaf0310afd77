// The USB side of usb: sources, behind an interface so the protocol can be tested with scripted
// transfers: enumeration, open/close, device reset, a streaming endpoint (bulk or isochronous,
// the transport's business), and hotplug arrival/removal events. LibusbTransport (libusb 1.0)
// is the real one; tests script their own.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/status.h"

namespace holocap::capture {

struct UsbDeviceInfo {
  uint16_t vid = 0;
  uint16_t pid = 0;
  std::string serial;  // may be empty when it cannot be read
  int bus = 0;
  int address = 0;
};

struct UsbTransfer {
  enum class Result { kCompleted, kTimedOut, kNoDevice, kError };
  Result result = Result::kCompleted;
  std::vector<uint8_t> data;  // one payload (a bulk transfer, or one isochronous packet)
};

struct UsbHotplugEvent {
  bool arrived = true;  // false: removed
  UsbDeviceInfo device;
};

class UsbTransport {
 public:
  virtual ~UsbTransport() = default;
  virtual std::vector<UsbDeviceInfo> Enumerate() = 0;
  // kNotFound when the device is gone, kUnavailable when it cannot be claimed.
  virtual Status Open(const UsbDeviceInfo& device) = 0;
  virtual void Close() = 0;
  // USB port reset of the open device; kNotFound when it re-enumerated away (treat as removal).
  virtual Status Reset() = 0;
  // Starts streaming from `endpoint` (bit 7 set: IN) in payloads of up to `max_payload` bytes.
  virtual Status StartStream(uint8_t endpoint, size_t max_payload) = 0;
  // The next payload, or kTimedOut after `timeout`; kNoDevice once the device is gone.
  virtual UsbTransfer Next(std::chrono::milliseconds timeout) = 0;
  virtual std::vector<UsbHotplugEvent> TakeHotplugEvents() = 0;
};

// libusb 1.0: synchronous bulk reads on the stream endpoint, hotplug callbacks where the platform
// has them (else enumeration on demand). kUnavailable when libusb cannot be initialised.
Result<std::unique_ptr<UsbTransport>> MakeLibusbTransport();

}  // namespace holocap::capture
