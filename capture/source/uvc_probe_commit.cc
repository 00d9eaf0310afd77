#include "capture/source/uvc_probe_commit.h"

#include <fmt/format.h>

#include <array>

namespace holocap::capture {
namespace {

template <typename T>
void Put(std::vector<uint8_t>* out, size_t offset, T v) {
  if (offset + sizeof(T) > out->size()) return;
  for (size_t i = 0; i < sizeof(T); ++i) (*out)[offset + i] = static_cast<uint8_t>(static_cast<uint64_t>(v) >> (8 * i));
}

template <typename T>
void Get(std::span<const uint8_t> in, size_t offset, T* v) {
  if (offset + sizeof(T) > in.size()) return;  // past the device's length: stays 0
  uint64_t x = 0;
  for (size_t i = 0; i < sizeof(T); ++i) x |= static_cast<uint64_t>(in[offset + i]) << (8 * i);
  *v = static_cast<T>(x);
}

const char* SelectorName(uint8_t cs) { return cs == UvcProbeCommit::kProbeControl ? "VS_PROBE_CONTROL" : "VS_COMMIT_CONTROL"; }

}  // namespace

std::vector<uint8_t> UvcProbeCommit::Pack(const UvcProbeControl& c) {
  std::vector<uint8_t> b(c.length, 0);
  Put(&b, 0, c.hint);
  Put(&b, 2, c.format_index);
  Put(&b, 3, c.frame_index);
  Put(&b, 4, c.frame_interval);
  Put(&b, 8, c.key_frame_rate);
  Put(&b, 10, c.p_frame_rate);
  Put(&b, 12, c.comp_quality);
  Put(&b, 14, c.comp_window_size);
  Put(&b, 16, c.delay);
  Put(&b, 18, c.max_video_frame_size);
  Put(&b, 22, c.max_payload_transfer_size);
  Put(&b, 26, c.clock_frequency);
  Put(&b, 30, c.framing_info);
  Put(&b, 31, c.preferred_version);
  Put(&b, 32, c.min_version);
  Put(&b, 33, c.max_version);
  Put(&b, 34, c.usage);
  Put(&b, 35, c.bit_depth_luma);
  Put(&b, 36, c.settings);
  Put(&b, 37, c.max_ref_frames_plus1);
  Put(&b, 38, c.rate_control_modes);
  Put(&b, 40, c.layout_per_stream);
  return b;
}

Result<UvcProbeControl> UvcProbeCommit::Unpack(std::span<const uint8_t> b) {
  if (b.size() < 26)
    return DataLossError(fmt::format(
        "UVC probe/commit control: {} bytes, a UVC 1.0 block has 26 (the device answered short; check its firmware)",
        b.size()));
  if (b.size() > 48) b = b.first(48);
  UvcProbeControl c;
  c.length = b.size();
  Get(b, 0, &c.hint);
  Get(b, 2, &c.format_index);
  Get(b, 3, &c.frame_index);
  Get(b, 4, &c.frame_interval);
  Get(b, 8, &c.key_frame_rate);
  Get(b, 10, &c.p_frame_rate);
  Get(b, 12, &c.comp_quality);
  Get(b, 14, &c.comp_window_size);
  Get(b, 16, &c.delay);
  Get(b, 18, &c.max_video_frame_size);
  Get(b, 22, &c.max_payload_transfer_size);
  Get(b, 26, &c.clock_frequency);
  Get(b, 30, &c.framing_info);
  Get(b, 31, &c.preferred_version);
  Get(b, 32, &c.min_version);
  Get(b, 33, &c.max_version);
  Get(b, 34, &c.usage);
  Get(b, 35, &c.bit_depth_luma);
  Get(b, 36, &c.settings);
  Get(b, 37, &c.max_ref_frames_plus1);
  Get(b, 38, &c.rate_control_modes);
  Get(b, 40, &c.layout_per_stream);
  return c;
}

Result<UvcProbeControl> UvcProbeCommit::Negotiate(const Request& want, int interface_number, UsbTransport* transport) {
  if (want.length != 0 && want.length != 26 && want.length != 34 && want.length != 48)
    return InvalidArgumentError(fmt::format("probe_len={}: a UVC probe/commit block is 26 (UVC 1.0), 34 (1.1) or 48 (1.5) "
                                            "bytes; leave it out to try 48, 34, 26",
                                            want.length));
  auto request = [&](uint8_t type, uint8_t req, uint8_t selector) {
    UsbControlRequest r;
    r.request_type = type;
    r.request = req;
    r.value = static_cast<uint16_t>(selector << 8);
    r.index = static_cast<uint16_t>(interface_number);
    return r;
  };
  UvcProbeControl proposal;
  proposal.hint = 0x0001;  // keep dwFrameInterval
  proposal.format_index = want.format_index;
  proposal.frame_index = want.frame_index;
  proposal.frame_interval = want.frame_interval;
  std::vector<size_t> lengths = want.length != 0 ? std::vector<size_t>{want.length} : std::vector<size_t>{48, 34, 26};
  // SET_CUR(probe): the first length the device does not STALL.
  Status set = OkStatus();
  size_t length = 0;
  for (size_t l : lengths) {
    proposal.length = l;
    std::vector<uint8_t> b = Pack(proposal);
    Result<int> n = transport->Control(request(kRequestOut, kSetCur, kProbeControl), b);
    if (n.ok() && *n == static_cast<int>(l)) {
      length = l;
      set = OkStatus();
      break;
    }
    set = n.ok() ? DeviceError(fmt::format("SET_CUR(VS_PROBE_CONTROL) sent {} of {} bytes", *n, l)) : n.status();
    if (set.code() != StatusCode::kDeviceError) break;  // gone or timed out: no use trying shorter
  }
  if (length == 0)
    return set.WithContext(fmt::format(
        "UVC probe of interface {} (format {}, frame {}, interval {} × 100 ns; block of {} bytes refused): the device "
        "rejects the proposal; check format_index=/frame_index=/interval= against `lsusb -v` or set probe_len=",
        interface_number, want.format_index, want.frame_index, want.frame_interval,
        lengths.size() == 1 ? fmt::format("{}", lengths[0]) : std::string("48, 34 and 26")));
  // GET_CUR(probe): what the device made of it.
  std::array<uint8_t, 48> got{};
  Result<int> n = transport->Control(request(kRequestIn, kGetCur, kProbeControl), std::span<uint8_t>(got.data(), length));
  if (!n.ok())
    return n.status().WithContext(fmt::format("UVC GET_CUR({}) on interface {}", SelectorName(kProbeControl),
                                              interface_number));
  HOLOCAP_ASSIGN_OR_RETURN(UvcProbeControl c, Unpack(std::span<const uint8_t>(got.data(), static_cast<size_t>(*n))));
  if (c.format_index != want.format_index || c.frame_index != want.frame_index)
    return InvalidArgumentError(fmt::format(
        "UVC probe of interface {}: asked for format {} frame {}, the device answered format {} frame {}; pick "
        "format_index=/frame_index= of a format and frame size the device lists (`lsusb -v`, VS_FORMAT_* / VS_FRAME_*)",
        interface_number, want.format_index, want.frame_index, c.format_index, c.frame_index));
  if (c.frame_interval == 0) c.frame_interval = want.frame_interval;
  // SET_CUR(commit) with the negotiated block, as long as the probe's.
  UvcProbeControl commit = c;
  commit.length = length;
  std::vector<uint8_t> b = Pack(commit);
  Result<int> w = transport->Control(request(kRequestOut, kSetCur, kCommitControl), b);
  if (!w.ok())
    return w.status().WithContext(fmt::format("UVC SET_CUR({}) on interface {}", SelectorName(kCommitControl),
                                              interface_number));
  c.length = length;
  return c;
}

}  // namespace holocap::capture
