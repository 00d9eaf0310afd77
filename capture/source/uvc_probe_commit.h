// UVC probe/commit negotiation (UVC 1.5 §4.3.1.1, "Video Probe and Commit Controls"): before a
// VideoStreaming interface streams, the host proposes a format, frame and frame interval with
// SET_CUR(VS_PROBE_CONTROL), reads back what the device accepted with GET_CUR(VS_PROBE_CONTROL)
// (it may change the interval and fills in dwMaxVideoFrameSize and dwMaxPayloadTransferSize),
// and fixes it with SET_CUR(VS_COMMIT_CONTROL). Only then may the host select a non-zero
// alternate setting (isochronous: the one whose bytes per interval cover
// dwMaxPayloadTransferSize) or start bulk reads.
//
// The control block is little-endian, 26 bytes in UVC 1.0, 34 in 1.1 and 48 in 1.5 (Table
// 4-75); fields past the length the device uses are left at zero. Negotiate() proposes
// `length` bytes, or when it is 0 tries 48, then 34, then 26 as long as the device STALLs the
// SET_CUR (a UVC 1.0 device refuses a block of the wrong size), and takes GET_CUR's length.
//
// Example usage:
//   UvcProbeCommit::Request want;   // format 1, frame 1, 333333 × 100 ns (30 fps)
//   HOLOCAP_ASSIGN_OR_RETURN(UvcProbeControl got, UvcProbeCommit::Negotiate(want, interface, transport));
//   // got.max_video_frame_size, got.max_payload_transfer_size, got.frame_interval
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "capture/source/usb_transport.h"
#include "core/status.h"

namespace holocap::capture {

// The fields of Table 4-75 (offsets in the comments), and the length actually used.
struct UvcProbeControl {
  uint16_t hint = 0;                     // 0  bmHint (bit 0: keep dwFrameInterval)
  uint8_t format_index = 0;              // 2  bFormatIndex
  uint8_t frame_index = 0;               // 3  bFrameIndex
  uint32_t frame_interval = 0;           // 4  dwFrameInterval, 100 ns units
  uint16_t key_frame_rate = 0;           // 8  wKeyFrameRate
  uint16_t p_frame_rate = 0;             // 10 wPFrameRate
  uint16_t comp_quality = 0;             // 12 wCompQuality
  uint16_t comp_window_size = 0;         // 14 wCompWindowSize
  uint16_t delay = 0;                    // 16 wDelay, ms
  uint32_t max_video_frame_size = 0;     // 18 dwMaxVideoFrameSize, bytes
  uint32_t max_payload_transfer_size = 0;  // 22 dwMaxPayloadTransferSize, bytes
  // UVC 1.1 (34 bytes)
  uint32_t clock_frequency = 0;          // 26 dwClockFrequency, Hz of the PTS/SCR clock
  uint8_t framing_info = 0;              // 30 bmFramingInfo (bit 0: FID required, bit 1: EOF)
  uint8_t preferred_version = 0;         // 31 bPreferedVersion
  uint8_t min_version = 0;               // 32 bMinVersion
  uint8_t max_version = 0;               // 33 bMaxVersion
  // UVC 1.5 (48 bytes)
  uint8_t usage = 0;                     // 34 bUsage
  uint8_t bit_depth_luma = 0;            // 35 bBitDepthLuma
  uint8_t settings = 0;                  // 36 bmSettings
  uint8_t max_ref_frames_plus1 = 0;      // 37 bMaxNumberOfRefFramesPlus1
  uint16_t rate_control_modes = 0;       // 38 bmRateControlModes
  uint64_t layout_per_stream = 0;        // 40 bmLayoutPerStream
  size_t length = 26;                    // 26, 34 or 48
};

class UvcProbeCommit {
 public:
  // Class-specific requests (UVC 1.5 Table A-8) and VideoStreaming control selectors.
  static constexpr uint8_t kSetCur = 0x01, kGetCur = 0x81, kGetMin = 0x82, kGetMax = 0x83, kGetLen = 0x85;
  static constexpr uint8_t kProbeControl = 0x01, kCommitControl = 0x02;
  // bmRequestType: class request to an interface, host to device / device to host.
  static constexpr uint8_t kRequestOut = 0x21, kRequestIn = 0xa1;

  struct Request {
    uint8_t format_index = 1;
    uint8_t frame_index = 1;
    uint32_t frame_interval = 333333;  // 100 ns units
    size_t length = 0;                 // 0: 48, else 34, else 26 (see above)
  };

  // `c.length` bytes (26, 34 or 48), little-endian per Table 4-75.
  static std::vector<uint8_t> Pack(const UvcProbeControl& c);
  // 26..48 bytes (a length between the sizes keeps the fields it covers whole); kDataLoss
  // under 26.
  static Result<UvcProbeControl> Unpack(std::span<const uint8_t> bytes);

  // SET_CUR probe, GET_CUR probe, SET_CUR commit on `interface_number` (wIndex; wValue is the
  // selector << 8). The device may change the frame interval and the sizes: its values are
  // returned. kInvalidArgument naming both when it changes the format or frame index (the rig's
  // size and pixel format would not hold); kDeviceError naming the request when it STALLs one.
  static Result<UvcProbeControl> Negotiate(const Request& want, int interface_number, UsbTransport* transport);
};

}  // namespace holocap::capture
