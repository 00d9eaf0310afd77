// Frames out of UVC payloads (UVC 1.5 payload header: byte 0 bHeaderLength >= 2; byte 1
// bmHeaderInfo: bit 0 FID, toggles per frame; bit 1 EOF; bit 2 PTS present, then a 32-bit
// little-endian PTS at bytes 2..5 (µs of the device clock here); bit 3 SCR present, then 6 bytes:
// a 32-bit source clock and an 11-bit SOF counter, after the PTS; bit 6 ERR). A frame ends on EOF
// or on an FID toggle, and is handed out only when nothing was lost: no payload with ERR, no
// lost packet or transfer (MarkLost), no bad header, no overflow past `max_bytes`, and, when
// `exact_bytes` > 0 (Mono16, YUYV), exactly that many bytes. Every other frame is dropped whole
// and counted under the first thing that broke it.
//
// A loss between frames (after EOF, before the next payload) taints the next frame: the lost
// packet may have been its start. Zero-length packets are skipped and counted (isochronous
// streams send them when they have nothing); so are header-only payloads between frames. After
// an EOF, payloads with the same FID are stale and skipped until FID toggles (as Linux uvcvideo
// does). Joining a stream mid-frame drops the first frame (short, or an MJPEG without its start).
//
// Example usage:
//   UvcPayloadAssembler a(/*exact_bytes=*/w * h * 2, /*max_bytes=*/w * h * 2);
//   std::vector<UvcPayloadAssembler::Frame> done;
//   a.Feed(payload, &done);   // 0, 1 or 2 frames (a toggle closes one, an EOF another)
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <vector>

namespace holocap::capture {

class UvcPayloadAssembler {
 public:
  struct Frame {
    std::vector<uint8_t> bytes;
    bool has_pts = false;
    uint32_t pts = 0;  // of the frame's first payload with a PTS
    int64_t received_ns = 0;  // host receive time of its first payload (Feed's), 0: not given
    // Host steady-clock stamp from the SCR clock fit (UvcStream, uvc_clock.h); 0: none (the
    // stream carries no SCR).
    int64_t host_ns = 0;
  };
  // Why a frame was dropped; the counter names are in CauseName().
  enum class Cause { kNone, kErrBit, kLostPacket, kBadHeader, kOverflow, kOverrun, kShort, kFidToggle };
  static const char* CauseName(Cause c);

  UvcPayloadAssembler(size_t exact_bytes, size_t max_bytes) : exact_bytes_(exact_bytes), max_bytes_(max_bytes) {}

  // One payload (a bulk transfer or one isochronous packet), received by the host at
  // `received_ns` (steady clock; 0: unknown).
  void Feed(std::span<const uint8_t> payload, std::vector<Frame>* done, int64_t received_ns = 0);
  // The SCR of a payload whose header has one: source clock and SOF counter (11 bits).
  static bool ParseScr(std::span<const uint8_t> payload, uint32_t* stc, uint16_t* sof);
  // The largest frame accepted (the negotiated dwMaxVideoFrameSize, uvc_probe_commit.h).
  void set_max_bytes(size_t max_bytes) { max_bytes_ = max_bytes; }
  size_t max_bytes() const { return max_bytes_; }
  size_t exact_bytes() const { return exact_bytes_; }
  // A packet or transfer was lost (an errored isochronous packet, a failed transfer): the frame
  // in progress, or the next one, cannot be whole.
  void MarkLost(Cause cause = Cause::kLostPacket);
  // Forgets the frame in progress without counting it (stream restart, reset, reconnect).
  void Reset();

  int64_t delivered() const { return delivered_; }
  int64_t dropped() const { return dropped_; }
  // uvc_dropped_<cause> per dropped frame, plus payload events: uvc_empty_packets,
  // uvc_err_payloads, uvc_stale_payloads, usb_bad_headers (losses are the caller's to count).
  const std::map<std::string, int64_t>& counters() const { return counters_; }

 private:
  void Taint(Cause c) {
    if (cause_ == Cause::kNone) cause_ = c;
  }
  void Finish(bool by_toggle, std::vector<Frame>* done);

  size_t exact_bytes_, max_bytes_;
  Frame frame_;
  bool in_frame_ = false;  // a payload of the current frame was seen
  int fid_ = -1;
  int done_fid_ = -1;  // FID of the frame an EOF ended; -1: none (or ended by a toggle)
  Cause cause_ = Cause::kNone;
  int64_t delivered_ = 0, dropped_ = 0;
  std::map<std::string, int64_t> counters_;
};

}  // namespace holocap::capture
