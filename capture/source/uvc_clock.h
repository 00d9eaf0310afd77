// Device clock → host clock for UVC frame stamps. A UVC payload header with the SCR bit carries
// the device's 32-bit source time clock (STC, the same clock as the PTS, dwClockFrequency Hz)
// sampled when the payload left the device, and an 11-bit USB SOF counter. Each (STC, host
// receive time) pair is a noisy sample of the device → host line: the host time is late by
// whatever the USB scheduling and the transfer completion added. A least-squares line over a
// sliding window of the last `window` pairs averages that jitter out; a frame's PTS mapped
// through it gives a host stamp that does not jitter with USB scheduling and that follows the
// drift between the two crystals (the slope is fitted, not taken from dwClockFrequency).
//
// The 32-bit STC wraps (at 48 MHz every 89 s): samples and PTS are unwrapped by signed 32-bit
// differences to the newest sample, so a PTS up to 2^31 ticks before or after it maps right.
// The SOF counter is not used (it would only refine the host side when the host controller's
// frame numbers are known, which libusb does not expose).
//
// Example usage:
//   UvcClock clock;
//   clock.AddSample(scr_stc, received_ns);       // per payload with an SCR
//   std::optional<int64_t> t = clock.ToHost(pts);  // once min_samples have come
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <optional>

namespace holocap::capture {

class UvcClock {
 public:
  explicit UvcClock(size_t window = 2048, size_t min_samples = 16) : window_(window), min_samples_(min_samples) {}

  void AddSample(uint32_t stc, int64_t host_ns);
  // The host time (ns) of device clock value `ticks` (a PTS or an STC); nullopt until
  // min_samples samples are in the window.
  std::optional<int64_t> ToHost(uint32_t ticks) const;
  // The fitted device clock rate (ticks per host second); 0 before the fit.
  double ticks_per_second() const;
  size_t samples() const { return samples_.size(); }
  bool full() const { return samples_.size() >= window_; }
  // Forgets every sample (the device restarted, its clock with it).
  void Reset();

 private:
  struct Sample {
    int64_t ticks;  // unwrapped STC
    int64_t host_ns;
  };
  bool Fit() const;  // refreshes the cached line; false with too few samples

  size_t window_, min_samples_;
  std::deque<Sample> samples_;
  uint32_t last_stc_ = 0;
  int64_t last_ticks_ = 0;
  // The cached fit host = mean_host + slope · (ticks − mean_ticks), valid until the next sample.
  mutable bool fitted_ = false;
  mutable int64_t mean_ticks_ = 0, mean_host_ = 0;
  mutable double slope_ = 0;  // ns per tick
};

}  // namespace holocap::capture
