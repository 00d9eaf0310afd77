// usb:<vid>:<pid>[:<serial>][?endpoint=0x81&transfer=auto|bulk|iso&...]: a UVC-style depth
// device (Mono16, `depth.unit_m` counts at the rig's depth size), optionally with a colour
// stream given as the sensor's `source.color` usb: URI (YUYV 4:2:2 or MJPEG at the colour size,
// delivered as RGB8), each stream on its own UsbTransport (a UVC device streams each format on
// its own VideoStreaming interface). The streams are UvcStreams: bulk or isochronous transfers
// (from the endpoint descriptor, or `transfer=`), UVC payload headers (FID/EOF/PTS/ERR), frames
// handed out whole or dropped and counted by cause (uvc_payload_assembler.h), a reset after
// `reset_after` failed transfers in a row, removal and reconnection on arrival. The URI keys and
// their defaults are in docs/formats.md ("rig.yaml source").
//
// A frame's stamp: when the stream's payloads carry an SCR, the host steady-clock time of its
// PTS through a least-squares fit of the device clock (uvc_clock.h; before the fit has 16
// samples, its first payload's receive time); else its PTS in µs of the device clock (×1000
// ns); without either, the host's steady clock at assembly. Colour pairs with the depth frame whose stamp is nearest, within half
// a period (`fps` of the depth URI, default 30); a depth frame without one has no colour.
//
// Health: frames / incomplete / disconnects / reconnects / connected are the depth stream's;
// counters hold its transfer and assembly counters (usb_*, uvc_*), the colour stream's with a
// color_ prefix, and color_paired, color_unpaired (colour frames no depth frame took),
// color_decode_errors.
#pragma once

#include <deque>
#include <memory>
#include <mutex>

#include "calib/rig.h"
#include "capture/source/capture_rig.h"
#include "capture/source/sensor_source.h"
#include "capture/source/usb_transport.h"
#include "capture/source/uvc_stream.h"

namespace holocap::capture {

class UsbSource final : public SensorSource {
 public:
  // Depth only.
  static Result<std::unique_ptr<UsbSource>> Open(const SourceUri& uri, const calib::Sensor& sensor, int sensor_index,
                                                 std::unique_ptr<UsbTransport> transport);
  // Depth, and colour when spec.color is set (its own transport, `color_transport`).
  static Result<std::unique_ptr<UsbSource>> Open(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                 int sensor_index, std::unique_ptr<UsbTransport> depth_transport,
                                                 std::unique_ptr<UsbTransport> color_transport);
  Status Start() override;
  void Stop() override;
  Result<SourceRead> Read(std::chrono::milliseconds timeout) override;
  SourceHealth health() const override;
  const std::string& uri() const override { return uri_; }

 private:
  struct ColorFrame {
    int64_t stamp_ns = 0;
    std::vector<uint8_t> bytes;
  };
  static int64_t StampNs(const UvcPayloadAssembler::Frame& f);
  void TakeColor(std::chrono::milliseconds timeout);  // a colour frame into colors_, if one comes
  void PairColor(Frame* f);

  std::string uri_;
  int sensor_index_ = 0;
  double unit_m_ = 0.001;
  int64_t half_period_ns_ = 0;
  std::unique_ptr<UvcStream> depth_, color_;
  std::deque<ColorFrame> colors_;  // assembled colour frames not yet paired
  mutable std::mutex mu_;
  SourceHealth health_;  // frames and the color_* pairing counters
};

}  // namespace holocap::capture
