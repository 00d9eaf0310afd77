// The USB side of usb: sources, behind an interface so the protocol can be tested with scripted
// transfers: enumeration, open/close, device reset, the streaming endpoint's descriptor, a stream
// of bulk or isochronous transfers, and hotplug arrival/removal events. LibusbTransport
// (libusb 1.0) is the real one; tests script their own.
//
// A bulk transfer carries one UVC payload in `data`. An isochronous transfer carries `packets`:
// each has its own status and actual length, and each non-empty packet is one UVC payload
// (header + data). Zero-length packets are normal in isochronous streams (nothing to send in
// that (micro)frame).
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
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
  // An interface of class 0x0e (video) subclass 0x02 (VideoStreaming) in the active (else the
  // first) configuration: a UVC camera's streaming interface.
  bool uvc_streaming = false;
  std::string product;  // iProduct, may be empty
};

enum class UsbTransferType { kBulk, kIsochronous };

// What the device's descriptors say about a streaming endpoint.
struct UsbEndpointInfo {
  UsbTransferType type = UsbTransferType::kBulk;
  int interface_number = 0;
  // Isochronous: the largest bytes per service interval of each alternate setting that has the
  // endpoint, as {bAlternateSetting, bytes}; bulk: empty.
  std::vector<std::pair<int, int>> iso_alt_bytes;
  int max_packet_bytes = 0;  // bulk: wMaxPacketSize
  int intervals_per_second = 8000;  // 1000 at full speed, 8000 (micro)frames at high/super speed
};

struct UsbStreamConfig {
  uint8_t endpoint = 0x81;  // bit 7 set: IN
  UsbTransferType type = UsbTransferType::kBulk;
  int interface_number = 0;
  size_t max_payload = 16384;  // bulk: bytes per read
  // Isochronous: the alternate setting to select, its endpoint's bytes per service interval
  // (the packet length; 0: libusb_get_max_iso_packet_size's), `transfers` in flight, each of
  // `packets` packets.
  int alt_setting = 0;
  int packet_bytes = 0;
  int transfers = 4;
  int packets = 32;
};

struct UsbIsoPacket {
  enum class Status { kCompleted, kError };
  Status status = Status::kCompleted;
  std::vector<uint8_t> data;  // actual_length bytes; empty: a zero-length packet
};

struct UsbTransfer {
  // kOverrun: transfers were lost between the device and Next() (the consumer fell behind);
  // whatever frame was being assembled lost data.
  enum class Result { kCompleted, kTimedOut, kNoDevice, kError, kOverrun };
  Result result = Result::kCompleted;
  std::vector<uint8_t> data;         // bulk: one payload
  std::vector<UsbIsoPacket> packets;  // isochronous: the transfer's packets in order
  // When the host got it (steady clock; the completion callback or the end of the bulk read).
  // Unset (epoch): the caller takes its own now(). The SCR clock fit pairs it with the device
  // clock (uvc_clock.h).
  std::chrono::steady_clock::time_point received{};
};

// A control transfer on endpoint 0 (USB 2.0 §9.3): bmRequestType bit 7 set = device to host
// (`data` is filled), clear = host to device (`data` is sent).
struct UsbControlRequest {
  uint8_t request_type = 0;
  uint8_t request = 0;
  uint16_t value = 0;
  uint16_t index = 0;
  std::chrono::milliseconds timeout{1000};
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
  // Stops the stream (cancels and drains every transfer in flight), releases and closes.
  virtual void Close() = 0;
  // USB port reset of the open device (the stream is stopped first); kNotFound when it
  // re-enumerated away (treat as removal).
  virtual Status Reset() = 0;
  // The open device's descriptor of `endpoint`; kNotFound when no interface has it.
  virtual Result<UsbEndpointInfo> DescribeEndpoint(uint8_t endpoint) = 0;
  // Claims the config's interface (and for isochronous selects its alternate setting) and
  // starts streaming.
  virtual Status StartStream(const UsbStreamConfig& config) = 0;
  // The next transfer, or kTimedOut after `timeout`; kNoDevice once the device is gone.
  virtual UsbTransfer Next(std::chrono::milliseconds timeout) = 0;
  virtual std::vector<UsbHotplugEvent> TakeHotplugEvents() = 0;
  // A control transfer to the open device: the bytes transferred (device to host: at most
  // data.size(), the device may send fewer), kDeviceError naming the request on a STALL
  // (the device refused it), kNotFound when the device is gone, kDeadlineExceeded on a timeout.
  virtual Result<int> Control(const UsbControlRequest& request, std::span<uint8_t> data) = 0;
};

// libusb 1.0: synchronous bulk reads, or asynchronous isochronous transfers (N in flight of K
// packets, resubmitted on completion, events handled in Next()); hotplug callbacks where the
// platform has them (else enumeration on demand). kUnavailable when libusb cannot be
// initialised.
Result<std::unique_ptr<UsbTransport>> MakeLibusbTransport();

}  // namespace holocap::capture
