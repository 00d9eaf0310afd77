// A UsbTransport that plays a script: what Next() returns, hotplug events, whether the device
// is present, the endpoint's descriptor, the answers to control transfers; and counts what the
// source asked of it. For the usb: source tests (usb_source_test.cc, uvc_color_test.cc,
// uvc_probe_commit_test.cc, uvc_clock_test.cc, device_listing_test.cc).
//
// Control transfers: `on_control` answers them when set; else the device takes every SET_CUR
// and answers a GET_CUR with the last block set for that selector (a UVC device that accepts
// any proposal unchanged, and leaves the sizes at 0).
#pragma once

#include <gtest/gtest.h>

#include <cstring>
#include <deque>
#include <functional>
#include <map>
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
  struct Control {
    UsbControlRequest request;
    std::vector<uint8_t> data;  // sent (host to device) or answered (device to host)
  };
  std::vector<Control> controls;  // every control transfer, in order
  std::function<Result<int>(const UsbControlRequest&, std::span<uint8_t>)> on_control;
  std::map<uint16_t, std::vector<uint8_t>> control_state;  // the default device: wValue → last SET_CUR
};

class ScriptedUsbTransport final : public UsbTransport {
 public:
  explicit ScriptedUsbTransport(std::shared_ptr<UsbScript> s) : s_(std::move(s)) {}
  std::vector<UsbDeviceInfo> Enumerate() override {
    if (!s_->present) return {{0x1234, 0x0001, "OTHER", 1, 2}};
    return {{0x1234, 0x0001, "OTHER", 1, 2}, {0x2bc5, 0x0401, "AY42", 1, 7, /*uvc_streaming=*/true, "Depth Bar"}};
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
  Result<int> Control(const UsbControlRequest& q, std::span<uint8_t> data) override {
    if (!s_->open) return NotFoundError("control transfer: no device open");
    const bool in = (q.request_type & 0x80) != 0;
    Result<int> r = 0;
    if (s_->on_control) {
      r = s_->on_control(q, data);
    } else if (!in) {
      s_->control_state[q.value].assign(data.begin(), data.end());
      r = static_cast<int>(data.size());
    } else {
      const std::vector<uint8_t>& b = s_->control_state[q.value];
      const size_t n = std::min(b.size(), data.size());
      std::copy(b.begin(), b.begin() + n, data.begin());
      r = static_cast<int>(n);
    }
    const size_t logged = in ? (r.ok() ? static_cast<size_t>(*r) : 0) : data.size();
    s_->controls.push_back({q, std::vector<uint8_t>(data.begin(), data.begin() + std::min(logged, data.size()))});
    return r;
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
