// One UVC-style stream of a usb: source: finds the device by vid:pid[:serial], opens it through
// a UsbTransport, picks bulk or isochronous from the endpoint's descriptor (or checks the URI's
// `transfer=`), picks the isochronous alternate setting for the bandwidth, assembles frames from
// the payloads (UvcPayloadAssembler), resets the device after `reset_after` failed transfers in
// a row, and survives removal: while the device is gone Next() tries to reopen it every 50 ms,
// and at once after a hotplug arrival.
//
// Threading: Next() from one thread; stats() from any.
#pragma once

#include <chrono>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "capture/source/source_uri.h"
#include "capture/source/usb_transport.h"
#include "capture/source/uvc_clock.h"
#include "capture/source/uvc_format.h"
#include "capture/source/uvc_payload_assembler.h"
#include "capture/source/uvc_probe_commit.h"

namespace holocap::capture {

struct UvcStreamOptions {
  uint16_t vid = 0, pid = 0;
  std::string serial;  // empty: any
  uint8_t endpoint = 0x81;
  std::string transfer = "auto";  // auto (the endpoint descriptor's type), bulk, iso
  size_t max_payload = 16384;     // bulk: bytes per read
  int transfers = 4;              // iso: transfers in flight
  int packets = 32;               // iso: packets per transfer
  int alt_setting = -1;           // iso: -1 = the smallest that carries the bandwidth
  int reset_after = 3;
  UvcFormat format = UvcFormat::kMono16;
  int width = 0, height = 0;
  double fps = 30;  // for the isochronous bandwidth and for pairing colour with depth
  // UVC probe/commit: bFormatIndex, bFrameIndex (1-based, as `lsusb -v` lists them),
  // dwFrameInterval in 100 ns units (default 1e7 / fps), the block length (0: 48, 34, 26).
  bool probe = true;
  int format_index = 1, frame_index = 1;
  uint32_t interval = 0;
  size_t probe_len = 0;
  size_t clock_window = 2048;  // SCR samples in the clock fit
};

// usb:<vid>:<pid>[:<serial>][?endpoint=&transfer=&max_payload=&transfers=&packets=&alt=&
// reset_after=&fps=&format=&probe=&format_index=&frame_index=&interval=&probe_len=&clock_window=] for a stream of width x height (format: mono16 for depth; yuyv or
// mjpeg for colour). kInvalidArgument naming the URI.
Result<UvcStreamOptions> ParseUvcStreamOptions(const SourceUri& uri, int width, int height, bool color);

class UvcStream {
 public:
  UvcStream(std::string uri_text, UvcStreamOptions options, std::unique_ptr<UsbTransport> transport);
  ~UvcStream() { Close(); }

  // Finds, opens and starts the device; kNotFound naming the URI when it is not there.
  Status Open();
  void Close();

  enum class Outcome { kFrame, kTimeout, kDisconnected };
  // The next whole frame within `timeout` (one transport wait at least); kDisconnected while
  // the device is gone (after trying to reopen it, and waiting `timeout`).
  Outcome Next(std::chrono::milliseconds timeout, UvcPayloadAssembler::Frame* out);

  struct Stats {
    int64_t frames = 0, dropped = 0, disconnects = 0, reconnects = 0;
    bool connected = false;
    std::map<std::string, int64_t> counters;  // transfer and assembler counters
  };
  Stats stats() const;
  const UvcStreamOptions& options() const { return o_; }
  // What the last probe/commit settled on (probe=0: nothing).
  std::optional<UvcProbeControl> negotiated() const {
    std::lock_guard lock(mu_);
    return negotiated_;
  }
  const std::string& uri() const { return uri_; }

 private:
  bool Matches(const UsbDeviceInfo& d) const;
  Result<UsbStreamConfig> ChooseConfig();
  Status Restart();  // Reset(), then probe/commit and StartStream again
  void Lose();
  void Process(const UsbTransfer& t);  // under mu_

  std::string uri_;
  UvcStreamOptions o_;
  std::unique_ptr<UsbTransport> transport_;
  UsbStreamConfig config_;
  bool open_ = false;
  UsbDeviceInfo device_;  // the open one
  int errors_in_row_ = 0;
  std::chrono::steady_clock::time_point next_retry_{};  // while disconnected
  std::deque<UvcPayloadAssembler::Frame> ready_;
  std::vector<UvcPayloadAssembler::Frame> done_;  // scratch
  mutable std::mutex mu_;                         // guards the members below
  UvcPayloadAssembler assembler_;
  UvcClock clock_;
  bool clock_seen_ = false;  // a payload had an SCR since the last (re)start
  std::optional<UvcProbeControl> negotiated_;
  Stats stats_;
};

}  // namespace holocap::capture
