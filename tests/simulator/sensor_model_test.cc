// The depth sensor model on analytic scenes: noise statistics, quantisation, incidence cut-off,
// dropouts, flying pixels and seeded determinism.
#include "capture/simulator/sensor_model.h"

#include <gtest/gtest.h>

#include <cmath>

#include "capture/simulator/rasterizer.h"
#include "tests/support/test_env.h"

namespace holocap::capture {
namespace {

const CameraModel kCamera = CameraModel::Pinhole(320, 288, 252, 252, 160, 144);

// A clean render of a single plane: z from the analytic formula, one triangle id, the plane's
// normal in the camera frame.
struct PlaneScene {
  RasterBuffer buffer;
  std::vector<Eigen::Vector3f> normals;
};

PlaneScene MakePlane(const Eigen::Vector3d& normal, double distance_m) {
  PlaneScene s;
  s.buffer.Reset(kCamera.width, kCamera.height);
  const Eigen::Vector3d n = normal.normalized();
  const Eigen::Vector3d p0(0, 0, distance_m);
  for (int y = 0; y < kCamera.height; ++y)
    for (int x = 0; x < kCamera.width; ++x) {
      const Eigen::Vector3d ray((x - kCamera.cx) / kCamera.fx, (y - kCamera.cy) / kCamera.fy, 1);
      const double z = n.dot(p0) / n.dot(ray);
      if (!(z > 0)) continue;
      s.buffer.z[s.buffer.index(x, y)] = static_cast<float>(z);
      s.buffer.triangle[s.buffer.index(x, y)] = 0;
    }
  s.normals = {n.cast<float>()};
  return s;
}

DepthImage Simulate(const PlaneScene& s, const SensorModelOptions& o, uint64_t seed, double unit_m = 0.001) {
  std::mt19937_64 rng(seed);
  DepthImage out;
  SimulateDepth(s.buffer, s.normals, PinholeIntrinsics::Of(kCamera), {unit_m, 0.25, 5.0}, o, &rng, &out);
  return out;
}

TEST(SensorModelTest, AxialNoiseAtTwoMetresHasSigmaSixMillimetres) {
  const PlaneScene plane = MakePlane({0, 0, -1}, 2.0);
  SensorModelOptions o;
  o.dropout_probability = 0;
  const DepthImage d = Simulate(plane, o, 7);
  double sum = 0, sum2 = 0;
  int n = 0;
  for (int y = 0; y < d.height(); ++y)
    for (int x = 0; x < d.width(); ++x) {
      ASSERT_TRUE(d.Valid(x, y));
      const double e = d.DepthM(x, y) - plane.buffer.z_at(x, y);
      sum += e;
      sum2 += e * e;
      ++n;
    }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(AxialNoiseSigmaM(2.0, o), 0.006, 1e-12);
  EXPECT_NEAR(sd, 0.006, 0.006 * 0.15);
  EXPECT_NEAR(sd, 0.006, 0.006 * 0.03) << "the 1 mm quantisation adds only 0.3 mm^2 of variance";
  EXPECT_LT(std::abs(mean), 0.0002);
}

TEST(SensorModelTest, DepthsAreWholeMultiplesOfTheUnit) {
  // With a 2.5 mm unit every value, converted back to metres, is k * 2.5 mm and within half a
  // unit plus noise of the truth; noise off: within half a unit exactly.
  const PlaneScene plane = MakePlane({0.2, 0.1, -1}, 1.3);
  SensorModelOptions ideal;
  ideal.enabled = false;
  const DepthImage d = Simulate(plane, ideal, 1, 0.0025);
  EXPECT_EQ(d.unit_m, 0.0025);
  int valid = 0;
  for (int y = 0; y < d.height(); ++y)
    for (int x = 0; x < d.width(); ++x) {
      if (!d.Valid(x, y)) continue;
      ++valid;
      const double m = d.DepthM(x, y);
      EXPECT_NEAR(m / 0.0025, std::round(m / 0.0025), 1e-9);
      ASSERT_LE(std::abs(m - plane.buffer.z_at(x, y)), 0.0025 / 2 + 1e-6);
    }
  EXPECT_EQ(valid, kCamera.width * kCamera.height);
}

TEST(SensorModelTest, SurfacesSeenBeyondEightyDegreesAreDropped) {
  // A plane whose normal makes 85 deg with the optical axis: rays near the plane's vanishing
  // line meet it beyond 80 deg, rays towards the left edge at well under 70 deg. Each pixel is
  // judged by its own ray.
  const Eigen::Vector3d n = Eigen::Vector3d(std::sin(85 * M_PI / 180), 0, -std::cos(85 * M_PI / 180));
  const PlaneScene plane = MakePlane(n, 2.0);
  const DepthImage d = Simulate(plane, SensorModelOptions{}, 3);
  int steep = 0, shallow_kept = 0, shallow = 0;
  for (int y = 0; y < d.height(); ++y)
    for (int x = 0; x < d.width(); ++x) {
      if (plane.buffer.triangle_at(x, y) < 0) continue;
      const Eigen::Vector3d ray = Eigen::Vector3d((x - kCamera.cx) / kCamera.fx, (y - kCamera.cy) / kCamera.fy, 1).normalized();
      const double angle = std::acos(std::abs(n.dot(ray))) * 180 / M_PI;
      if (angle > 80) {
        ++steep;
        EXPECT_FALSE(d.Valid(x, y)) << "pixel " << x << "," << y << " at " << angle << " deg kept";
      } else if (angle < 70 && plane.buffer.z_at(x, y) > 0.3 && plane.buffer.z_at(x, y) < 4.5) {
        ++shallow;
        shallow_kept += d.Valid(x, y);
      }
    }
  EXPECT_GT(steep, 1000);
  // Where the angle is moderate, the surface is still measured (only random dropouts).
  ASSERT_GT(shallow, 100);
  EXPECT_GT(shallow_kept, 0.99 * shallow);
}

TEST(SensorModelTest, DropoutRateMatchesTheOption) {
  const PlaneScene plane = MakePlane({0, 0, -1}, 1.5);
  SensorModelOptions o;
  o.dropout_probability = 0.05;
  const DepthImage d = Simulate(plane, o, 11);
  int missing = 0;
  for (uint16_t c : d.counts.pixels()) missing += c == 0;
  const double n = d.counts.size(), rate = missing / n;
  // Binomial: 3 sigma of sqrt(p(1-p)/n) ~ 0.0012.
  EXPECT_NEAR(rate, 0.05, 0.0015);
}

TEST(SensorModelTest, FlyingPixelsLieBetweenTheTwoSurfacesOfAnEdge) {
  // Left half at 1 m, right half at 2 m: edge pixels get mixed depths in (1, 2) m.
  RasterBuffer buf;
  buf.Reset(kCamera.width, kCamera.height);
  for (int y = 0; y < kCamera.height; ++y)
    for (int x = 0; x < kCamera.width; ++x) {
      buf.z[buf.index(x, y)] = x < 160 ? 1.0f : 2.0f;
      buf.triangle[buf.index(x, y)] = 0;
    }
  std::vector<Eigen::Vector3f> normals = {{0, 0, -1}};
  SensorModelOptions o;
  o.flying_pixel_probability = 1.0;
  o.dropout_probability = 0;
  o.noise_sigma_at_1m_m = 0;
  std::mt19937_64 rng(5);
  DepthImage d;
  SimulateDepth(buf, normals, PinholeIntrinsics::Of(kCamera), {}, o, &rng, &d);
  int mixed = 0;
  for (int y = 0; y < kCamera.height; ++y) {
    for (int x = 0; x < kCamera.width; ++x) {
      const double m = d.DepthM(x, y);
      if (x == 159 || x == 160) {
        EXPECT_GE(m, 1.0 - 1e-9);
        EXPECT_LE(m, 2.0 + 1e-9);
        mixed += m > 1.01 && m < 1.99;
      } else {
        EXPECT_EQ(m, x < 160 ? 1.0 : 2.0) << "a pixel away from the edge changed";
      }
    }
  }
  EXPECT_GT(mixed, kCamera.height);  // most of the 2 x 288 edge pixels
}

TEST(SensorModelTest, SameSeedGivesIdenticalBytesAndAnotherSeedDoesNot) {
  const PlaneScene plane = MakePlane({0.1, 0, -1}, 2.2);
  const DepthImage a = Simulate(plane, {}, SensorStreamSeed(42, 3, 1));
  const DepthImage b = Simulate(plane, {}, SensorStreamSeed(42, 3, 1));
  const DepthImage c = Simulate(plane, {}, SensorStreamSeed(42, 3, 2));
  EXPECT_EQ(a.counts.pixels(), b.counts.pixels());
  EXPECT_NE(a.counts.pixels(), c.counts.pixels());
  EXPECT_NE(SensorStreamSeed(1, 0, 0), SensorStreamSeed(1, 1, 0));
  EXPECT_NE(SensorStreamSeed(1, 0, 0), SensorStreamSeed(2, 0, 0));
}

TEST(SensorModelTest, ColorNoiseHasTheConfiguredSigma) {
  ColorImage img(256, 256, Rgb8{100, 120, 140});
  SensorModelOptions o;
  o.color_noise_sigma = 3.0;
  std::mt19937_64 rng(9);
  AddColorNoise(o, &rng, &img);
  double sum = 0, sum2 = 0;
  for (const Rgb8& p : img.pixels()) {
    const double e = p.g - 120.0;
    sum += e;
    sum2 += e * e;
  }
  const double n = img.size(), mean = sum / n;
  // Rounding to integers adds 1/12 to the variance.
  EXPECT_NEAR(std::sqrt(sum2 / n - mean * mean), std::sqrt(9.0 + 1.0 / 12), 0.05);
  EXPECT_NEAR(mean, 0, 0.05);
}

TEST(SensorModelTest, OptionsValidateNamesTheField) {
  SensorModelOptions o;
  o.max_incidence_deg = 120;
  const Status s = o.Validate();
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("max_incidence_deg"), std::string::npos);
}

}  // namespace
}  // namespace holocap::capture
