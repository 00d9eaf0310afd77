// A UsbTransport that plays a script: what Next() returns, hotplug events, whether the device
// is present, the endpoint's descriptor; and counts what the source asked of it. For the usb:
// source tests (usb_source_test.cc, uvc_color_test.cc).
#pragma once

#include <gtest/gtest.h>

#include <cstring>
#include <deque>
#include <memory>

#include "capture/source/usb_transport.h"

namespace holocap::capture {

struct UsbScript {
  std::deque<UsbTransfer> transfers;  // what Next() returns, in order (empty: kTimedOut)
  std::deque<UsbHotplugEvent> hotplug;
  bool present = true;  // Enumerate() lists the device
  bool reset_fails = false;
  uint8_t endpoint = 0x82;  // the streaming endpoint the descriptor has
  UsbEndpointInfo endpoint_info;  // what DescribeEndpoint(endpoint) says (bulk by default)
  int opens = 0, closes = 0, resets = 0, streams = 0;
  bool open = false;
  UsbStreamConfig last_config;
};

class ScriptedUsbTransport final : public UsbTransport {
 public:
  explicit ScriptedUsbTransport(std::shared_ptr<UsbScript> s) : s_(std::move(s)) {}
  std::vector<UsbDeviceInfo> Enumerate() override {
    if (!s_->present) return {{0x1234, 0x0001, "OTHER", 1, 2}};
    return {{0x1234, 0x0001, "OTHER", 1, 2}, {0x2bc5, 0x0401, "AY42", 1, 7}};
  }
  Status Open(const UsbDeviceInfo& d) override {
    if (!s_->present) return NotFoundError("gone");
    EXPECT_EQ(d.serial, "AY42");
    ++s_->opens;
    s_->open = true;
    return OkStatus();
  }
  void Close() override {
    if (s_->open) ++s_->closes;
    s_->open = false;
  }
  Status Reset() override {
    ++s_->resets;
    return s_->reset_fails ? NotFoundError("re-enumerated") : OkStatus();
  }
  Result<UsbEndpointInfo> DescribeEndpoint(uint8_t endpoint) override {
    if (endpoint != s_->endpoint) return NotFoundError("no such endpoint");
    return s_->endpoint_info;
  }
  Status StartStream(const UsbStreamConfig& config) override {
    EXPECT_EQ(config.endpoint, s_->endpoint);
    ++s_->streams;
    s_->last_config = config;
    return OkStatus();
  }
  UsbTransfer Next(std::chrono::milliseconds) override {
    if (!s_->open) return {UsbTransfer::Result::kNoDevice, {}, {}};
    if (s_->transfers.empty()) return {UsbTransfer::Result::kTimedOut, {}, {}};
    UsbTransfer t = std::move(s_->transfers.front());
    s_->transfers.pop_front();
    return t;
  }
  std::vector<UsbHotplugEvent> TakeHotplugEvents() override {
    std::vector<UsbHotplugEvent> out(s_->hotplug.begin(), s_->hotplug.end());
    s_->hotplug.clear();
    return out;
  }

 private:
  std::shared_ptr<UsbScript> s_;
};

// A UVC payload: a 12-byte header (FID, EOF, PTS; ERR when asked) and `data`.
inline std::vector<uint8_t> UvcPayload(int fid, bool eof, uint32_t pts, const uint8_t* data, size_t n,
                                       bool err = false) {
  std::vector<uint8_t> p = {12, static_cast<uint8_t>((fid & 1) | 0x04 | (eof ? 0x02 : 0) | (err ? 0x40 : 0)), 0, 0, 0,
                            0, 0, 0, 0, 0, 0, 0};
  std::memcpy(&p[2], &pts, 4);
  p.insert(p.end(), data, data + n);
  return p;
}

// Bytes of a frame cut into bulk transfers of `chunks` payloads (EOF on the last).
inline void PushBulkFrame(UsbScript* s, int fid, uint32_t pts, const std::vector<uint8_t>& bytes, int chunks = 3,
                          bool err_on_second = false) {
  const size_t chunk = (bytes.size() + chunks - 1) / chunks;
  for (int c = 0; c < chunks; ++c) {
    const size_t from = std::min(bytes.size(), c * chunk), to = std::min(bytes.size(), (c + 1) * chunk);
    UsbTransfer t;
    t.data = UvcPayload(fid, c == chunks - 1, pts, bytes.data() + from, to - from, err_on_second && c == 1);
    s->transfers.push_back(std::move(t));
  }
}

}  // namespace holocap::capture
