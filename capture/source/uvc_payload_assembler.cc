#include "capture/source/uvc_payload_assembler.h"

#include <cstring>

namespace holocap::capture {

const char* UvcPayloadAssembler::CauseName(Cause c) {
  switch (c) {
    case Cause::kNone: return "none";
    case Cause::kErrBit: return "err_bit";
    case Cause::kLostPacket: return "lost_packet";
    case Cause::kBadHeader: return "bad_header";
    case Cause::kOverflow: return "overflow";
    case Cause::kOverrun: return "overrun";
    case Cause::kShort: return "short";
    case Cause::kFidToggle: return "fid_toggle";
  }
  return "unknown";
}

void UvcPayloadAssembler::MarkLost(Cause cause) { Taint(cause); }

void UvcPayloadAssembler::Reset() {
  frame_ = Frame{};
  in_frame_ = false;
  fid_ = -1;
  done_fid_ = -1;
  cause_ = Cause::kNone;
}

bool UvcPayloadAssembler::ParseScr(std::span<const uint8_t> p, uint32_t* stc, uint16_t* sof) {
  if (p.size() < 2 || p[0] < 2 || p[0] > p.size() || (p[1] & 0x08) == 0) return false;
  const size_t at = (p[1] & 0x04) != 0 ? 6 : 2;
  if (p[0] < at + 6) return false;
  std::memcpy(stc, p.data() + at, 4);
  uint16_t s = 0;
  std::memcpy(&s, p.data() + at + 4, 2);
  *sof = s & 0x7ff;
  return true;
}

void UvcPayloadAssembler::Feed(std::span<const uint8_t> p, std::vector<Frame>* done, int64_t received_ns) {
  if (p.empty()) {
    ++counters_["uvc_empty_packets"];
    return;
  }
  if (p.size() < 2 || p[0] < 2 || p[0] > p.size()) {
    ++counters_["usb_bad_headers"];
    Taint(Cause::kBadHeader);
    return;
  }
  const size_t hlen = p[0];
  const uint8_t flags = p[1];
  const int fid = flags & 0x01;
  const bool eof = (flags & 0x02) != 0, has_pts = (flags & 0x04) != 0, err = (flags & 0x40) != 0;
  const std::span<const uint8_t> data = p.subspan(hlen);
  if (!in_frame_ && fid == done_fid_) {
    // The rest of a frame that an EOF already ended (or header-only filler): stale until FID
    // toggles.
    if (!data.empty()) ++counters_["uvc_stale_payloads"];
    return;
  }
  if (in_frame_ && fid != fid_) Finish(/*by_toggle=*/true, done);  // FID toggled without EOF
  fid_ = fid;
  if (!in_frame_ && data.empty() && !eof && !err) return;  // header-only filler between frames
  if (!in_frame_) frame_.received_ns = received_ns;
  in_frame_ = true;
  if (has_pts && hlen >= 6 && !frame_.has_pts) {
    frame_.has_pts = true;
    std::memcpy(&frame_.pts, p.data() + 2, 4);
  }
  if (err) {
    ++counters_["uvc_err_payloads"];
    Taint(Cause::kErrBit);
  }
  if (frame_.bytes.size() + data.size() > max_bytes_) Taint(Cause::kOverflow);
  else frame_.bytes.insert(frame_.bytes.end(), data.begin(), data.end());
  if (eof) {
    Finish(/*by_toggle=*/false, done);
    done_fid_ = fid;
  }
}

void UvcPayloadAssembler::Finish(bool by_toggle, std::vector<Frame>* done) {
  Cause c = cause_;
  if (c == Cause::kNone && exact_bytes_ > 0 && frame_.bytes.size() != exact_bytes_)
    c = by_toggle ? Cause::kFidToggle : Cause::kShort;
  if (c == Cause::kNone) {
    ++delivered_;
    done->push_back(std::move(frame_));
  } else {
    ++dropped_;
    ++counters_[std::string("uvc_dropped_") + CauseName(c)];
  }
  frame_ = Frame{};
  in_frame_ = false;
  done_fid_ = -1;
  cause_ = Cause::kNone;
}

}  // namespace holocap::capture
