#include "capture/source/uvc_clock.h"

#include <algorithm>
#include <cmath>

namespace holocap::capture {

void UvcClock::Reset() {
  samples_.clear();
  fitted_ = false;
}

void UvcClock::AddSample(uint32_t stc, int64_t host_ns) {
  const int64_t ticks =
      samples_.empty() ? static_cast<int64_t>(stc) : last_ticks_ + static_cast<int32_t>(stc - last_stc_);
  last_stc_ = stc;
  last_ticks_ = ticks;
  samples_.push_back({ticks, host_ns});
  while (samples_.size() > window_) samples_.pop_front();
  fitted_ = false;
}

bool UvcClock::Fit() const {
  if (fitted_) return true;
  const size_t n = samples_.size();
  if (n < std::max<size_t>(2, min_samples_)) return false;
  // Two passes, centred on the first sample so the sums stay small (exact in int64, then double).
  const Sample& o = samples_.front();
  int64_t sx = 0, sy = 0;
  for (const Sample& s : samples_) {
    sx += s.ticks - o.ticks;
    sy += s.host_ns - o.host_ns;
  }
  const double mx = static_cast<double>(sx) / n, my = static_cast<double>(sy) / n;
  double sxx = 0, sxy = 0;
  for (const Sample& s : samples_) {
    const double dx = static_cast<double>(s.ticks - o.ticks) - mx, dy = static_cast<double>(s.host_ns - o.host_ns) - my;
    sxx += dx * dx;
    sxy += dx * dy;
  }
  if (!(sxx > 0)) return false;  // every sample at one device time
  slope_ = sxy / sxx;
  mean_ticks_ = o.ticks + static_cast<int64_t>(std::llround(mx));
  // The mean's rounding moved along the line.
  mean_host_ = o.host_ns + static_cast<int64_t>(std::llround(my + slope_ * (static_cast<double>(mean_ticks_ - o.ticks) - mx)));
  fitted_ = true;
  return true;
}

std::optional<int64_t> UvcClock::ToHost(uint32_t ticks) const {
  if (!Fit()) return std::nullopt;
  const int64_t t = last_ticks_ + static_cast<int32_t>(ticks - last_stc_);
  return mean_host_ + static_cast<int64_t>(std::llround(slope_ * static_cast<double>(t - mean_ticks_)));
}

double UvcClock::ticks_per_second() const { return Fit() && slope_ > 0 ? 1e9 / slope_ : 0; }

}  // namespace holocap::capture
