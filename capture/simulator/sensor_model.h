// The depth-sensor model of the studio simulator: what a time-of-flight bar does to the ideal
// depth of a surface. Documented and seeded; every effect can be switched off.
//
// Applied per pixel of a noise-free render (RasterBuffer), in this order:
//   1. no surface, or a surface seen at more than `max_incidence_deg` from its normal → 0 (no data);
//   2. flying pixels: at a depth edge (a 4-neighbour differs by more than `depth_edge_m`) the pixel
//      is, with probability `flying_pixel_probability`, moved to a uniformly random depth between
//      itself and that neighbour (mixed returns);
//   3. random dropouts with probability `dropout_probability` → 0;
//   4. axial Gaussian noise σ(z) = noise_sigma_at_1m_m · (z / 1 m)² (1.5 mm at 1 m, 6 mm at 2 m);
//   5. outside the sensor's range [min_depth_m, max_depth_m] → 0;
//   6. quantisation: counts = round(z / unit_m), 0 when that does not fit 16 bits.
// Colour: additive Gaussian noise of `color_noise_sigma` 8-bit levels per channel, clamped (drawn
// from a splitmix64 stream keyed by one draw of the sensor's generator).
// With `enabled = false` the sensor is ideal: only steps 1 (no surface), 5 and 6 remain.
//
// Gaussian samples come from a 65536-entry inverse-CDF table indexed by a std::mt19937_64 stream
// (about 1 ns a sample instead of ~15 ns for std::normal_distribution; tails end at ±4.3σ). Each
// sensor of each frame has its own stream seeded from (seed, frame, sensor), so results do not
// depend on the number of threads.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <random>
#include <span>

#include "capture/simulator/rasterizer.h"
#include "core/image.h"
#include "core/status.h"

namespace holocap::capture {

struct SensorModelOptions {
  bool enabled = true;
  double noise_sigma_at_1m_m = 0.0015;   // σ of axial noise at 1 m, metres
  double max_incidence_deg = 75.0;       // beyond this angle between ray and normal: no data
  double flying_pixel_probability = 0.5;  // per depth-edge pixel
  double depth_edge_m = 0.05;            // a neighbour jump larger than this marks a depth edge
  double dropout_probability = 0.002;    // per valid pixel
  double color_noise_sigma = 2.0;        // 8-bit levels, per channel

  // kInvalidArgument naming the field when a value is out of range.
  Status Validate() const;
};

// σ(z) of the axial noise, metres, for a depth `z_m` in metres.
inline double AxialNoiseSigmaM(double z_m, const SensorModelOptions& options) {
  return options.noise_sigma_at_1m_m * z_m * z_m;
}

// The seed of one sensor's stream in one frame (a splitmix64 mix of the three numbers).
uint64_t SensorStreamSeed(uint64_t seed, int64_t frame, int sensor_index);

// A standard-normal sample from the inverse-CDF table; `bits16` picks the entry.
float GaussianFromBits(uint32_t bits16);

// Depth range and unit of the simulated sensor.
struct DepthSensorSpec {
  double unit_m = 0.001;
  double min_depth_m = 0.25;
  double max_depth_m = 5.0;
};

// Turns the noise-free render `clean` into sensor counts in `out` (resized to the render).
// `triangle_normals_cam` holds the unit normal of every triangle id of `clean` in the camera
// frame; `intrinsics` gives pixel rays (the pinhole part of the camera).
void SimulateDepth(const RasterBuffer& clean, std::span<const Eigen::Vector3f> triangle_normals_cam,
                   const PinholeIntrinsics& intrinsics, const DepthSensorSpec& spec,
                   const SensorModelOptions& options, std::mt19937_64* rng, DepthImage* out);

// Adds the colour noise to `image` in place (nothing when disabled or σ = 0).
void AddColorNoise(const SensorModelOptions& options, std::mt19937_64* rng, ColorImage* image);

}  // namespace holocap::capture
