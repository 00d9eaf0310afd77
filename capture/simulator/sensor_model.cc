#include "capture/simulator/sensor_model.h"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

namespace holocap::capture {
namespace {

// Inverse of the standard normal CDF, by P. J. Acklam's rational approximation (relative error
// below 1.2e-9). Written by hand: neither the C++ standard library nor Eigen has one.
double InverseNormalCdf(double p) {
  static constexpr double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                                 1.383577518672690e+02,  -3.066479806614716e+01, 2.506628277459239e+00};
  static constexpr double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                                 6.680131188771972e+01,  -1.328068155288572e+01};
  static constexpr double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                                 -2.549732539343734e+00, 4.374664141464968e+00,  2.938163982698783e+00};
  static constexpr double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                                 3.754408661907416e+00};
  constexpr double p_low = 0.02425;
  if (p < p_low) {
    const double q = std::sqrt(-2 * std::log(p));
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  }
  if (p > 1 - p_low) {
    const double q = std::sqrt(-2 * std::log(1 - p));
    return -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  }
  const double q = p - 0.5, r = q * q;
  return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
         (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1);
}

const std::array<float, 65536>& GaussianTable() {
  static const std::array<float, 65536> table = [] {
    std::array<float, 65536> t{};
    for (size_t i = 0; i < t.size(); ++i) t[i] = static_cast<float>(InverseNormalCdf((i + 0.5) / 65536.0));
    return t;
  }();
  return table;
}

uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

constexpr double kInv24 = 1.0 / 16777216.0;

}  // namespace

Status SensorModelOptions::Validate() const {
  auto bad = [](const char* field, double v, const char* range) {
    return InvalidArgumentError(fmt::format("sensor model: {} = {} is out of range; use {}", field, v, range));
  };
  if (!(noise_sigma_at_1m_m >= 0 && noise_sigma_at_1m_m < 1)) return bad("noise_sigma_at_1m_m", noise_sigma_at_1m_m, "[0, 1) m");
  if (!(max_incidence_deg > 0 && max_incidence_deg <= 90)) return bad("max_incidence_deg", max_incidence_deg, "(0, 90]");
  if (!(flying_pixel_probability >= 0 && flying_pixel_probability <= 1))
    return bad("flying_pixel_probability", flying_pixel_probability, "[0, 1]");
  if (!(depth_edge_m > 0)) return bad("depth_edge_m", depth_edge_m, "a positive number of metres");
  if (!(dropout_probability >= 0 && dropout_probability <= 1)) return bad("dropout_probability", dropout_probability, "[0, 1]");
  if (!(color_noise_sigma >= 0 && color_noise_sigma < 128)) return bad("color_noise_sigma", color_noise_sigma, "[0, 128)");
  return OkStatus();
}

uint64_t SensorStreamSeed(uint64_t seed, int64_t frame, int sensor_index) {
  return SplitMix64(SplitMix64(SplitMix64(seed) ^ static_cast<uint64_t>(frame)) ^ static_cast<uint64_t>(sensor_index));
}

float GaussianFromBits(uint32_t bits16) { return GaussianTable()[bits16 & 0xffffu]; }

void SimulateDepth(const RasterBuffer& clean, std::span<const Eigen::Vector3f> normals,
                   const PinholeIntrinsics& k, const DepthSensorSpec& spec, const SensorModelOptions& options,
                   std::mt19937_64* rng, DepthImage* out) {
  const int w = clean.width, h = clean.height;
  out->unit_m = spec.unit_m;
  if (out->counts.width() != w || out->counts.height() != h) out->counts = Image<uint16_t>(w, h);
  uint16_t* counts = out->counts.data();
  const auto& table = GaussianTable();
  const bool model = options.enabled;
  const float cos_max = static_cast<float>(std::cos(options.max_incidence_deg * M_PI / 180.0));
  const double inv_unit = 1.0 / spec.unit_m;
  const float edge = static_cast<float>(options.depth_edge_m);
  const bool flying = model && options.flying_pixel_probability > 0;
  const double sigma1 = options.noise_sigma_at_1m_m;
  // As in AddColorNoise: one Mersenne Twister draw keys a splitmix64 counter stream per image,
  // much cheaper per pixel and still seeded per (seed, frame, sensor).
  const uint64_t key = model ? (*rng)() : 0;
  uint64_t counter = 0;
  auto next = [&] { return SplitMix64(key + 0x9e3779b97f4a7c15ull * ++counter); };

  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const size_t i = clean.index(x, y);
      counts[i] = 0;
      const int32_t tri = clean.triangle[i];
      if (tri < 0) continue;
      double z = clean.z[i];
      if (!model) {
        if (z < spec.min_depth_m || z > spec.max_depth_m) continue;
        const double c = std::round(z * inv_unit);
        if (c >= 1 && c <= 65535) counts[i] = static_cast<uint16_t>(c);
        continue;
      }
      const uint64_t r = next();
      // 1. Incidence: |cos| between the pixel ray and the surface normal.
      const Eigen::Vector3f ray = k.Ray(x, y);
      const float cos_inc = std::abs(normals[tri].dot(ray)) / ray.norm();
      if (cos_inc < cos_max) continue;
      // 2. Flying pixels at depth edges.
      if (flying) {
        float best_jump = edge, neighbour_z = 0;
        const float zc = clean.z[i];
        auto consider = [&](int nx, int ny) {
          if (nx < 0 || ny < 0 || nx >= w || ny >= h) return;
          const float zn = clean.z[clean.index(nx, ny)];
          if (!std::isfinite(zn)) return;
          const float jump = std::abs(zn - zc);
          if (jump > best_jump) { best_jump = jump; neighbour_z = zn; }
        };
        consider(x - 1, y); consider(x + 1, y); consider(x, y - 1); consider(x, y + 1);
        if (neighbour_z > 0) {
          const uint64_t r2 = next();
          if ((r2 & 0xffffff) * kInv24 < options.flying_pixel_probability)
            z += ((r2 >> 24) & 0xffffff) * kInv24 * (neighbour_z - z);
        }
      }
      // 3. Dropouts.
      if (((r >> 16) & 0xffffff) * kInv24 < options.dropout_probability) continue;
      // 4. Axial noise.
      z += sigma1 * z * z * table[r & 0xffff];
      // 5. Range, 6. quantisation.
      if (z < spec.min_depth_m || z > spec.max_depth_m) continue;
      const double c = std::round(z * inv_unit);
      if (c >= 1 && c <= 65535) counts[i] = static_cast<uint16_t>(c);
    }
  }
}

void AddColorNoise(const SensorModelOptions& options, std::mt19937_64* rng, ColorImage* image) {
  if (!options.enabled || options.color_noise_sigma <= 0) return;
  // The Gaussian table scaled by sigma and rounded to whole counts once per image, so the per
  // pixel work is three integer lookups and saturating adds.
  const auto& table = GaussianTable();
  const float sigma = static_cast<float>(options.color_noise_sigma);
  static thread_local std::vector<int16_t> scaled;
  static thread_local float scaled_sigma = -1.0f;
  if (scaled_sigma != sigma) {
    scaled.resize(table.size());
    for (size_t i = 0; i < table.size(); ++i) scaled[i] = static_cast<int16_t>(std::lround(sigma * table[i]));
    scaled_sigma = sigma;
  }
  const int16_t* noise = scaled.data();
  auto add = [](uint8_t v, int n) { return static_cast<uint8_t>(std::clamp(v + n, 0, 255)); };
  // One mt19937_64 draw keys a splitmix64 counter stream (a 64-bit hash per pixel): about 4x
  // cheaper than drawing every pixel from the Mersenne Twister, still seeded per sensor.
  const uint64_t key = (*rng)();
  uint64_t counter = 0;
  for (Rgb8& p : image->pixels()) {
    const uint64_t r = SplitMix64(key + 0x9e3779b97f4a7c15ull * ++counter);
    p.r = add(p.r, noise[r & 0xffff]);
    p.g = add(p.g, noise[(r >> 16) & 0xffff]);
    p.b = add(p.b, noise[(r >> 32) & 0xffff]);
  }
}

}  // namespace holocap::capture
