// BuildViews (fusion/kernels/build_views.cl) against the double-precision references in
// tests/reference/build_views_reference.h, one kernel at a time (each reference is fed the device's
// output of the previous stage), plus property tests on synthetic scenes.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <random>

#include "capture/image_io.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"
#include "reference/build_views_reference.h"
#include "support/test_env.h"
#include "support/tolerances.h"

namespace holocap::fusion {
namespace {

// Tolerances (tests/support/tolerances.h style) for float32 kernels against double references.
// Depth, vertices, intensity: relative to the magnitude of the value.
constexpr double kDepthRelative = 1e-5;
constexpr double kVertexRelative = 1e-5;
constexpr double kIntensityAbsolute = 1e-6;  // intensity in [0, 1]; gradients are halved differences
// Normals are cross products of differences of nearby points, so float rounding of the points
// (ε·z) is amplified by z/|t| (|t| ≈ the pixel footprint) and by 1/sin(angle between tangents).
// The bound per pixel is kNormalPerCondition · κ with κ = (z/min|t|) / sin∠(tx, ty), capped below
// by kNormalAbsolute.
constexpr double kNormalAbsolute = 1e-5;
constexpr double kNormalPerCondition = 2e-7;
// Ties: a colour sample whose projection lands within float rounding of a pixel border may pick
// the neighbouring colour pixel. The maps' and pyramid's depth comparisons are exact (Sterbenz:
// the difference of two floats within a factor 2 is exact), so their masks must be identical.
constexpr double kMaxColorTieFraction = 1e-3;

// Per-level downloads.
struct Level {
  int width = 0, height = 0;
  cl::CameraParams camera{};
  std::vector<float> depth_m;
  std::vector<cl::Float4> vertex, normal;
  std::vector<float> intensity, gradient;
};
struct Downloaded {
  std::vector<uint32_t> color;
  std::array<Level, kPyramidLevels> levels;
};

reference::PinholeK K(const cl::CameraParams& c) { return {c.fx, c.fy, c.cx, c.cy}; }
reference::PinholeK K(const CameraModel& c) { return {c.fx, c.fy, c.cx, c.cy}; }

// The decimal value a float option stands for (0.04f → 0.04), to micrometres: the kernel compares
// depth differences in whole counts against max_delta_m / unit_m, which is 40 for 0.04f and 1 mm.
double Decimal(float metres) { return std::round(static_cast<double>(metres) * 1e6) / 1e6; }

std::vector<double> ToDouble(const std::vector<float>& v) { return {v.begin(), v.end()}; }

calib::Sensor MakeSensor(const CameraModel& depth, const CameraModel& color, double min_m = 0.25,
                         double max_m = 8.0, const Transform& color_T_depth = Transform::Identity()) {
  calib::Sensor s;
  s.id = "bar0";
  s.depth = depth;
  s.color = color;
  s.min_depth_m = min_m;
  s.max_depth_m = max_m;
  s.color_T_depth = color_T_depth;
  return s;
}

// Plane n·p = offset plus a sphere, in the depth camera frame; the nearest hit along a ray.
struct Scene {
  Eigen::Vector3d plane_n = Eigen::Vector3d(0.0, -0.25, -1.0).normalized();
  double plane_offset = 2.0 * Eigen::Vector3d(0.0, -0.25, -1.0).normalized().z();  // through (0, 0, 2)
  Eigen::Vector3d sphere_c{0.12, -0.05, 1.4};
  double sphere_r = 0.3;
  bool with_sphere = true;

  // Ray o + t·d → t of the nearest hit, or +inf.
  double Intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d) const {
    double best = std::numeric_limits<double>::infinity();
    const double denom = plane_n.dot(d);
    if (std::abs(denom) > 1e-12) {
      const double t = (plane_offset - plane_n.dot(o)) / denom;
      if (t > 0) best = t;
    }
    if (with_sphere) {
      const Eigen::Vector3d oc = o - sphere_c;
      const double b = oc.dot(d), c = oc.squaredNorm() - sphere_r * sphere_r, a = d.squaredNorm();
      const double disc = b * b - a * c;
      if (disc >= 0) {
        const double t = (-b - std::sqrt(disc)) / a;
        if (t > 0) best = std::min(best, t);
      }
    }
    return best;
  }
  static Rgb8 Texture(const Eigen::Vector3d& p) {
    const auto channel = [](double s) { return static_cast<uint8_t>(std::clamp(128.0 + 110.0 * std::sin(s), 1.0, 255.0)); };
    return {channel(23.0 * p.x()), channel(31.0 * p.y() + 1.0), channel(17.0 * (p.x() + p.z()))};
  }
};

// Depth image of `scene` seen by `cam` (distortion included: a distorted pixel's ray is found with
// Unproject), z along the optical axis in counts of `unit_m`.
DepthImage RenderDepth(const Scene& scene, const CameraModel& cam, double unit_m) {
  DepthImage depth{Image<uint16_t>(cam.width, cam.height), unit_m};
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const Eigen::Vector3d ray = cam.Unproject(Eigen::Vector2d(x, y), 1.0);
      const double t = scene.Intersect(Eigen::Vector3d::Zero(), ray);
      if (std::isfinite(t)) depth.counts.at(x, y) = static_cast<uint16_t>(std::min(65535.0, std::round(t / unit_m)));
    }
  return depth;
}

// Colour image of `scene` seen by the colour camera at color_T_depth.
ColorImage RenderColor(const Scene& scene, const CameraModel& cam, const Transform& color_T_depth) {
  ColorImage out(cam.width, cam.height);
  const Transform depth_T_color = color_T_depth.inverse();
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const Eigen::Vector3d o = depth_T_color.translation();
      const Eigen::Vector3d d = depth_T_color.linear() * cam.Unproject(Eigen::Vector2d(x, y), 1.0);
      const double t = scene.Intersect(o, d);
      if (std::isfinite(t)) out.at(x, y) = Scene::Texture(o + t * d);
    }
  return out;
}

class BuildViewsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  const cl::Context& ctx() const { return registry_->context(); }

  // Builds one view of one sensor and downloads every image.
  void BuildOne(const calib::Sensor& sensor, const capture::Frame& frame, const BuildViewsOptions& options,
                Downloaded* out, DeviceViews* views_out = nullptr) {
    calib::Rig rig{{sensor}};
    capture::FrameSet set;
    set.frames = {frame};
    DeviceViews local;
    DeviceViews* views = views_out ? views_out : &local;
    ASSERT_OK(BuildViews(*registry_, set, rig, options, views));
    ASSERT_EQ(views->views.size(), 1u);
    const DeviceView& view = views->views[0];
    ASSERT_OK_AND_ASSIGN(out->color, view.color.Download(ctx()));
    for (int l = 0; l < kPyramidLevels; ++l) {
      const ViewLevel& level = view.levels[l];
      Level& d = out->levels[l];
      d.width = level.width;
      d.height = level.height;
      d.camera = level.camera;
      ASSERT_OK_AND_ASSIGN(d.depth_m, level.depth_m.Download(ctx()));
      ASSERT_OK_AND_ASSIGN(d.vertex, level.vertex.Download(ctx()));
      ASSERT_OK_AND_ASSIGN(d.normal, level.normal.Download(ctx()));
      ASSERT_OK_AND_ASSIGN(d.intensity, level.intensity.Download(ctx()));
      ASSERT_OK_AND_ASSIGN(d.gradient, level.gradient.Download(ctx()));
    }
  }

  // Every kernel against its reference. `host_depth` is the depth as uploaded (masked, undistorted);
  // `rgb` the colour as uploaded (empty: none).
  void ExpectMatchesReference(const calib::Sensor& sensor, const capture::Frame& frame, const DepthImage& host_depth,
                              const ColorImage& rgb, const BuildViewsOptions& options) {
    Downloaded dev;
    ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, options, &dev));
    const int w0 = dev.levels[0].width, h0 = dev.levels[0].height;

    // bilateral_filter: validity is exact integer arithmetic on counts, so masks must be identical.
    const std::vector<double> ref_depth = reference::BilateralFilter(
        host_depth, sensor.min_depth_m, sensor.max_depth_m, options.bilateral ? options.bilateral_radius_px : 0,
        options.bilateral_sigma_range_m, options.bilateral_sigma_space_px, Decimal(options.bilateral_max_delta_m));
    ExpectDepthNear(dev.levels[0].depth_m, ref_depth, "bilateral_filter");

    for (int l = 0; l < kPyramidLevels; ++l) {
      const Level& level = dev.levels[l];
      SCOPED_TRACE(::testing::Message() << "level " << l);
      if (l > 0) {
        const Level& fine = dev.levels[l - 1];
        const std::vector<double> ref =
            reference::PyramidDown(ToDouble(fine.depth_m), fine.width, fine.height, options.pyramid_max_delta_m);
        ExpectDepthNear(level.depth_m, ref, "pyramid_down");
        const std::vector<double> ref_i = reference::PyramidDownIntensity(ToDouble(fine.intensity), fine.width,
                                                                          fine.height, ToDouble(level.depth_m));
        ExpectIntensityNear(level.intensity, ref_i, "pyramid_down_intensity");
      }
      ExpectMapsMatch(level, options);
      const std::vector<Eigen::Vector2d> ref_g =
          reference::IntensityGradient(ToDouble(level.intensity), level.width, level.height);
      double worst = 0;
      for (size_t i = 0; i < ref_g.size(); ++i)
        worst = std::max({worst, std::abs(level.gradient[2 * i] - ref_g[i].x()),
                          std::abs(level.gradient[2 * i + 1] - ref_g[i].y())});
      EXPECT_LE(worst, kIntensityAbsolute) << "intensity_gradient";
    }

    // register_color: ties at colour pixel borders are counted and bounded.
    const size_t n0 = static_cast<size_t>(w0) * h0;
    if (!rgb.empty()) {
      const std::vector<uint32_t> ref_color =
          reference::RegisterColor(ToDouble(dev.levels[0].depth_m), w0, h0, K(dev.levels[0].camera), rgb,
                                   K(sensor.color), sensor.color_T_depth);
      size_t mismatches = 0, with_color = 0;
      for (size_t i = 0; i < n0; ++i) {
        mismatches += dev.color[i] != ref_color[i];
        with_color += ref_color[i] != 0;
      }
      EXPECT_GT(with_color, n0 / 20) << "too few registered pixels for a meaningful comparison";
      EXPECT_LE(static_cast<double>(mismatches), kMaxColorTieFraction * n0)
          << "register_color: " << mismatches << " of " << n0 << " pixels differ (allowed: colour-border ties)";
      std::printf("[ register_color ] %zu tie(s) over %zu registered pixels\n", mismatches, with_color);
    } else {
      EXPECT_TRUE(std::all_of(dev.color.begin(), dev.color.end(), [](uint32_t c) { return c == 0; }));
    }
    const std::vector<double> ref_i = reference::ColorToIntensity(dev.color);
    ExpectIntensityNear(dev.levels[0].intensity, ref_i, "color_to_intensity");
  }

  static void ExpectDepthNear(const std::vector<float>& dev, const std::vector<double>& ref, const char* what) {
    ASSERT_EQ(dev.size(), ref.size()) << what;
    size_t valid = 0, mask_mismatch = 0;
    double worst = 0;
    for (size_t i = 0; i < ref.size(); ++i) {
      if ((dev[i] > 0) != (ref[i] > 0)) {
        ++mask_mismatch;
        continue;
      }
      if (ref[i] > 0) {
        ++valid;
        worst = std::max(worst, std::abs(dev[i] - ref[i]) / ref[i]);
      }
    }
    EXPECT_EQ(mask_mismatch, 0u) << what << ": validity differs";
    EXPECT_GT(valid, 0u) << what;
    EXPECT_LE(worst, kDepthRelative) << what << ": worst relative error over " << valid << " pixels";
  }

  static void ExpectIntensityNear(const std::vector<float>& dev, const std::vector<double>& ref, const char* what) {
    ASSERT_EQ(dev.size(), ref.size()) << what;
    double worst = 0;
    for (size_t i = 0; i < ref.size(); ++i) worst = std::max(worst, std::abs(dev[i] - ref[i]));
    EXPECT_LE(worst, kIntensityAbsolute) << what;
  }

  // depth_to_maps against the reference fed the device's depth of the same level.
  static void ExpectMapsMatch(const Level& level, const BuildViewsOptions& options) {
    const int w = level.width, h = level.height;
    // The kernel compares float differences with float thresholds; the reference uses the same
    // thresholds as doubles, so both decide identically.
    const reference::Maps ref = reference::DepthToMaps(
        ToDouble(level.depth_m), w, h, K(level.camera), static_cast<double>(options.normal_central_max_delta_m),
        static_cast<double>(options.normal_one_sided_max_delta_m));
    size_t vertex_mismatch = 0, normal_mismatch = 0, normals = 0;
    double worst_vertex = 0, worst_normal_ratio = 0;
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        const size_t i = static_cast<size_t>(v) * w + u;
        const cl::Float4& p = level.vertex[i];
        const cl::Float4& n = level.normal[i];
        if ((p.w == 1.0f) != ref.vertex_valid[i] || (p.w != 1.0f && p.w != 0.0f)) ++vertex_mismatch;
        if ((n.w == 1.0f) != ref.normal_valid[i] || (n.w != 1.0f && n.w != 0.0f)) ++normal_mismatch;
        if (ref.vertex_valid[i] && p.w == 1.0f)
          worst_vertex = std::max(worst_vertex, (Eigen::Vector3d(p.x, p.y, p.z) - ref.vertex[i]).norm() / ref.vertex[i].norm());
        if (!(ref.normal_valid[i] && n.w == 1.0f)) continue;
        ++normals;
        const double err = (Eigen::Vector3d(n.x, n.y, n.z) - ref.normal[i]).norm();
        // Conditioning from the neighbouring reference vertices (footprint of one pixel).
        const double z = ref.vertex[i].z();
        const double footprint = z / std::max(level.camera.fx, level.camera.fy);
        const double sin_angle = std::max(1e-6, std::abs(ref.normal[i].z()));  // tangents ⟂ to the normal
        const double bound = std::max(kNormalAbsolute, kNormalPerCondition * (z / footprint) / sin_angle);
        worst_normal_ratio = std::max(worst_normal_ratio, err / bound);
      }
    }
    EXPECT_EQ(vertex_mismatch, 0u) << "depth_to_maps: vertex validity differs";
    EXPECT_EQ(normal_mismatch, 0u) << "depth_to_maps: normal validity differs";
    EXPECT_LE(worst_vertex, kVertexRelative) << "depth_to_maps: vertices";
    EXPECT_GT(normals, 0u);
    EXPECT_LE(worst_normal_ratio, 1.0) << "depth_to_maps: worst normal error / its bound over " << normals;
    std::printf("[ depth_to_maps ] %dx%d: worst normal error = %.2f of its bound over %zu normals\n", w, h,
                worst_normal_ratio, normals);
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
};

DepthImage RandomDepth(int w, int h, double unit_m, int seed) {
  std::mt19937 prng(seed);
  std::uniform_int_distribution<int> count(0, 6000);
  std::uniform_int_distribution<int> hole(0, 19);
  DepthImage depth{Image<uint16_t>(w, h), unit_m};
  for (uint16_t& c : depth.counts.pixels()) c = static_cast<uint16_t>(hole(prng) == 0 ? 0 : count(prng));
  return depth;
}

ColorImage RandomColor(int w, int h, int seed) {
  std::mt19937 prng(seed);
  std::uniform_int_distribution<int> byte(0, 255);
  ColorImage c(w, h);
  for (Rgb8& p : c.pixels()) p = {static_cast<uint8_t>(byte(prng)), static_cast<uint8_t>(byte(prng)),
                                  static_cast<uint8_t>(byte(prng))};
  return c;
}

TEST_F(BuildViewsTest, MatchesReferenceOnRandomDepth) {
  const CameraModel depth_cam = CameraModel::Pinhole(161, 123, 150.0, 151.0, 80.3, 61.2);
  const CameraModel color_cam = CameraModel::Pinhole(200, 150, 180.0, 180.0, 99.5, 74.5);
  Transform color_T_depth = Transform::Identity();
  color_T_depth.linear() = Eigen::AngleAxisd(0.02, Eigen::Vector3d(0.3, 1, 0.1).normalized()).toRotationMatrix();
  color_T_depth.translation() = Eigen::Vector3d(-0.025, 0.002, 0.001);
  const calib::Sensor sensor = MakeSensor(depth_cam, color_cam, 0.5, 5.5, color_T_depth);
  for (int seed : {1, 2, 3}) {
    SCOPED_TRACE(::testing::Message() << "seed " << seed);
    capture::Frame frame;
    frame.depth = RandomDepth(161, 123, 0.001, seed);
    frame.color = RandomColor(200, 150, seed + 100);
    ExpectMatchesReference(sensor, frame, frame.depth, frame.color, {});
    BuildViewsOptions no_filter;
    no_filter.bilateral = false;
    ExpectMatchesReference(sensor, frame, frame.depth, frame.color, no_filter);
  }
}

TEST_F(BuildViewsTest, MatchesReferenceOnSyntheticPlaneAndSphere) {
  const CameraModel depth_cam = CameraModel::Pinhole(320, 240, 290.0, 290.0, 159.5, 119.5);
  const CameraModel color_cam = CameraModel::Pinhole(400, 300, 350.0, 352.0, 201.0, 149.0);
  Transform color_T_depth = Transform::Identity();
  color_T_depth.linear() = Eigen::AngleAxisd(-0.03, Eigen::Vector3d(0.1, 1, 0).normalized()).toRotationMatrix();
  color_T_depth.translation() = Eigen::Vector3d(-0.032, 0.0, 0.004);
  const calib::Sensor sensor = MakeSensor(depth_cam, color_cam, 0.25, 5.0, color_T_depth);
  const Scene scene;
  capture::Frame frame;
  frame.depth = RenderDepth(scene, depth_cam, 0.001);
  frame.color = RenderColor(scene, color_cam, color_T_depth);
  ExpectMatchesReference(sensor, frame, frame.depth, frame.color, {});
}

TEST_F(BuildViewsTest, MatchesReferenceOnRealKinectFrame) {
  const auto dir = testing::SharedDataDir() / "7scenes-redkitchen/frames";
  ASSERT_OK_AND_ASSIGN(DepthImage depth, capture::ReadDepthPng(dir / "frame-000000.depth.png", 0.001));
  for (uint16_t& c : depth.counts.pixels())
    if (c == 65535) c = 0;  // 7-Scenes marks invalid depth with 65535
  ASSERT_OK_AND_ASSIGN(ColorImage color, capture::ReadColorImage(dir / "frame-000000.color.jpg"));
  const CameraModel cam = CameraModel::Pinhole(640, 480, 585, 585, 320, 240);
  const calib::Sensor sensor = MakeSensor(cam, cam, 0.1, 8.0);
  capture::Frame frame;
  frame.depth = depth;
  frame.color = color;
  ExpectMatchesReference(sensor, frame, frame.depth, frame.color, {});
}

TEST_F(BuildViewsTest, MaskZeroesDepthOutsideItBeforeFiltering) {
  const CameraModel cam = CameraModel::Pinhole(160, 120, 150.0, 150.0, 79.5, 59.5);
  const calib::Sensor sensor = MakeSensor(cam, cam);
  const Scene scene;
  capture::Frame frame;
  frame.depth = RenderDepth(scene, cam, 0.001);
  frame.mask = Mask(160, 120, 0);
  for (int y = 20; y < 100; ++y)
    for (int x = 30 + y / 4; x < 130; ++x) frame.mask.at(x, y) = 255;
  DepthImage masked = frame.depth;
  for (size_t i = 0; i < masked.counts.size(); ++i)
    if (frame.mask.pixels()[i] == 0) masked.counts.pixels()[i] = 0;
  ExpectMatchesReference(sensor, frame, masked, {}, {});
  // use_masks = false ignores the mask.
  BuildViewsOptions ignore;
  ignore.use_masks = false;
  ExpectMatchesReference(sensor, frame, frame.depth, {}, ignore);
}

// The silhouette is the mask as 0/1 on the depth grid, undistorted with the depth's own nearest
// lookup; no mask (or use_masks off) gives none.
TEST_F(BuildViewsTest, SilhouetteIsTheMaskOnTheUndistortedDepthGrid) {
  const CameraModel plain = CameraModel::Pinhole(160, 120, 150.0, 150.0, 79.5, 59.5);
  const CameraModel distorted =
      CameraModel::Pinhole(160, 120, 150.0, 150.0, 80.5, 58.5, Distortion::BrownConrady(-0.25, 0.08, 0.001, -0.0008, 0.0));
  for (const CameraModel& cam : {plain, distorted}) {
    SCOPED_TRACE(cam.distortion.IsNone() ? "pinhole" : "distorted");
    const calib::Sensor sensor = MakeSensor(cam, cam.WithoutDistortion());
    const Scene scene;
    capture::Frame frame;
    frame.depth = RenderDepth(scene, cam, 0.001);
    frame.mask = Mask(160, 120, 0);
    for (int y = 20; y < 100; ++y)
      for (int x = 30 + y / 4; x < 130; ++x) frame.mask.at(x, y) = 200;
    Mask expected(160, 120, 0);
    for (size_t i = 0; i < expected.size(); ++i) expected.pixels()[i] = frame.mask.pixels()[i] != 0;
    if (!cam.distortion.IsNone()) expected = RemapMaskNearest(expected, cam.BuildUndistortMap());
    DeviceViews views;
    Downloaded dev;
    ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &dev, &views));
    ASSERT_TRUE(views.views[0].has_silhouette);
    ASSERT_OK_AND_ASSIGN(std::vector<cl_uchar> sil, views.views[0].silhouette.Download(ctx()));
    ASSERT_EQ(sil.size(), expected.size());
    size_t ones = 0, differ = 0;
    for (size_t i = 0; i < sil.size(); ++i) {
      ones += sil[i] == 1;
      differ += sil[i] != expected.pixels()[i];
    }
    EXPECT_EQ(differ, 0u);
    EXPECT_GT(ones, 5000u);
    EXPECT_LT(ones, sil.size() / 2);
    BuildViewsOptions ignore;
    ignore.use_masks = false;
    ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, ignore, &dev, &views));
    EXPECT_FALSE(views.views[0].has_silhouette);
    frame.mask = Mask();
    ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &dev, &views));
    EXPECT_FALSE(views.views[0].has_silhouette);
  }
}

TEST_F(BuildViewsTest, PlaneNormalsEqualTheTrueNormal) {
  // Depth counts quantise the plane; the normal's error from it is about unit·f/z (the rounding of
  // two points over a tangent of 2z/f), at least f/65535 with 16-bit counts. Fine counts (10 µm)
  // near the top of the 16-bit range and a short focal length keep it under 1e-3 even without
  // the filter.
  const CameraModel cam = CameraModel::Pinhole(96, 72, 40.0, 40.0, 47.5, 35.5);
  const calib::Sensor sensor = MakeSensor(cam, cam, 0.1, 0.65);
  Scene scene;
  scene.with_sphere = false;
  scene.plane_n = Eigen::Vector3d(0.1, -0.08, -1.0).normalized();  // z in [0.42, 0.62] m: all in range
  scene.plane_offset = scene.plane_n.dot(Eigen::Vector3d(0, 0, 0.5));
  capture::Frame frame;
  frame.depth = RenderDepth(scene, cam, 1e-5);
  ASSERT_TRUE(std::none_of(frame.depth.counts.pixels().begin(), frame.depth.counts.pixels().end(),
                           [](uint16_t c) { return c == 0 || c > 65000; }));
  for (bool bilateral : {false, true}) {
    BuildViewsOptions options;
    options.bilateral = bilateral;
    Downloaded dev;
    ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, options, &dev));
    for (int l = 0; l < kPyramidLevels; ++l) {
      const Level& level = dev.levels[l];
      // Interior pixels: within `margin` of the image border the filter window and the 2×2
      // blocks are one-sided, which biases depth on a slanted plane (and the normal falls back to
      // a one-sided difference with twice the quantisation noise).
      const int margin = 4;
      size_t valid = 0, interior = 0;
      double worst = 0;
      for (int v = margin; v < level.height - margin; ++v)
        for (int u = margin; u < level.width - margin; ++u) {
          ++interior;
          const cl::Float4& n = level.normal[static_cast<size_t>(v) * level.width + u];
          if (n.w != 1.0f) continue;
          ++valid;
          worst = std::max(worst, (Eigen::Vector3d(n.x, n.y, n.z) - scene.plane_n).norm());
        }
      EXPECT_EQ(valid, interior) << "level " << l;
      std::printf("[ plane normals ] bilateral %d level %d: worst |n - n_true| = %.2e over %zu pixels\n", bilateral, l,
                  worst, valid);
      EXPECT_LT(worst, 1e-3) << "bilateral " << bilateral << ", level " << l;
    }
  }
}

TEST_F(BuildViewsTest, BilateralFilterOfConstantDepthIsIdentity) {
  const CameraModel cam = CameraModel::Pinhole(64, 48, 60.0, 60.0, 31.5, 23.5);
  const calib::Sensor sensor = MakeSensor(cam, cam);
  capture::Frame frame;
  frame.depth = DepthImage{Image<uint16_t>(64, 48, 1234), 0.001};
  std::mt19937 prng(5);
  std::uniform_int_distribution<int> px(0, 64 * 48 - 1);
  for (int k = 0; k < 200; ++k) frame.depth.counts.pixels()[px(prng)] = 0;  // holes stay holes
  Downloaded dev;
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &dev));
  const float expected = 1234 * 0.001f;
  for (size_t i = 0; i < dev.levels[0].depth_m.size(); ++i) {
    if (frame.depth.counts.pixels()[i] == 0) {
      EXPECT_EQ(dev.levels[0].depth_m[i], 0.0f) << "pixel " << i;
    } else {
      EXPECT_NEAR(dev.levels[0].depth_m[i], expected, 2e-7 * expected) << "pixel " << i;
    }
  }
}

TEST_F(BuildViewsTest, PyramidSizesAndIntrinsicsFollowTheHalvingRule) {
  const CameraModel cam = CameraModel::Pinhole(641, 577, 504.0, 505.0, 320.3, 288.7);
  const calib::Sensor sensor = MakeSensor(cam, cam);
  capture::Frame frame;
  frame.depth = DepthImage{Image<uint16_t>(641, 577, 1500), 0.001};  // a fronto-parallel plane
  Downloaded dev;
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &dev));
  const int widths[] = {641, 320, 160}, heights[] = {577, 288, 144};
  for (int l = 0; l < kPyramidLevels; ++l) {
    const Level& level = dev.levels[l];
    EXPECT_EQ(level.width, widths[l]);
    EXPECT_EQ(level.height, heights[l]);
    EXPECT_EQ(level.camera.width, widths[l]);
    EXPECT_EQ(level.camera.height, heights[l]);
    EXPECT_EQ(level.depth_m.size(), static_cast<size_t>(widths[l]) * heights[l]);
    EXPECT_EQ(level.gradient.size(), 2 * level.depth_m.size());
    const double scale = std::ldexp(1.0, -l);
    EXPECT_NEAR(level.camera.fx, cam.fx * scale, 1e-4);
    EXPECT_NEAR(level.camera.fy, cam.fy * scale, 1e-4);
    // c_l = (c + 0.5)/2^l − 0.5: the coarse pixel centre is the centre of its block.
    EXPECT_NEAR(level.camera.cx, (cam.cx + 0.5) * scale - 0.5, 1e-4);
    EXPECT_NEAR(level.camera.cy, (cam.cy + 0.5) * scale - 0.5, 1e-4);
    if (l == 0) continue;
    // On a fronto-parallel plane a coarse vertex is the mean of its block's four fine vertices.
    const Level& fine = dev.levels[l - 1];
    double worst = 0;
    for (int v = 0; v < level.height; ++v)
      for (int u = 0; u < level.width; ++u) {
        Eigen::Vector3d mean = Eigen::Vector3d::Zero();
        for (int dv = 0; dv < 2; ++dv)
          for (int du = 0; du < 2; ++du) {
            const cl::Float4& p = fine.vertex[static_cast<size_t>(2 * v + dv) * fine.width + 2 * u + du];
            mean += Eigen::Vector3d(p.x, p.y, p.z) / 4;
          }
        const cl::Float4& q = level.vertex[static_cast<size_t>(v) * level.width + u];
        worst = std::max(worst, (Eigen::Vector3d(q.x, q.y, q.z) - mean).norm());
      }
    EXPECT_LT(worst, 1e-5) << "level " << l;
  }
}

// A step of more than 4 cm between two fronto-parallel planes, with a column of "flying pixels"
// half way (as time-of-flight sensors produce at edges). The rule never differences across the
// step: the flying pixels (both neighbours more than 2 cm away) have invalid normals, and the
// pixels on both sides of the step fall back to one-sided differences along their own plane, so
// their normals are exactly the planes' (0, 0, −1), never tilted by the step.
TEST_F(BuildViewsTest, DepthDiscontinuityNeverYieldsANormalAcrossIt) {
  const CameraModel cam = CameraModel::Pinhole(64, 48, 60.0, 60.0, 31.5, 23.5);
  const calib::Sensor sensor = MakeSensor(cam, cam);
  capture::Frame frame;
  frame.depth = DepthImage{Image<uint16_t>(64, 48), 0.001};
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) frame.depth.counts.at(x, y) = x < 30 ? 1000 : (x == 30 ? 1050 : 1100);
  BuildViewsOptions options;
  options.bilateral = false;
  Downloaded dev;
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, options, &dev));
  const Level& l0 = dev.levels[0];
  for (int y = 0; y < 48; ++y) {
    const cl::Float4& flying = l0.normal[y * 64 + 30];
    EXPECT_EQ(flying.w, 0.0f) << "row " << y << ": a normal across a > 4 cm step";
    for (int x : {29, 31}) {
      const cl::Float4& n = l0.normal[y * 64 + x];
      ASSERT_EQ(n.w, 1.0f) << "row " << y << " column " << x;
      EXPECT_NEAR(n.x, 0.0f, 1e-6);
      EXPECT_NEAR(n.y, 0.0f, 1e-6);
      EXPECT_NEAR(n.z, -1.0f, 1e-6);
    }
  }
}

TEST_F(BuildViewsTest, DistortedDepthIsUndistortedBeforeTheMaps) {
  const CameraModel cam =
      CameraModel::Pinhole(640, 480, 525.0, 525.0, 321.0, 238.0, Distortion::BrownConrady(-0.25, 0.08, 0.001, -0.0008, 0.0));
  const calib::Sensor sensor = MakeSensor(cam, cam.WithoutDistortion());
  Scene scene;
  scene.with_sphere = false;
  scene.plane_n = Eigen::Vector3d(0.25, 0.15, -1.0).normalized();
  scene.plane_offset = scene.plane_n.dot(Eigen::Vector3d(0, 0, 1.2));
  capture::Frame frame;
  frame.depth = RenderDepth(scene, cam, 1e-4);
  BuildViewsOptions options;
  options.bilateral = false;
  Downloaded dev;
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, options, &dev));
  size_t valid = 0;
  double worst = 0;
  for (const cl::Float4& p : dev.levels[0].vertex) {
    if (p.w != 1.0f) continue;
    ++valid;
    worst = std::max(worst, std::abs(scene.plane_n.dot(Eigen::Vector3d(p.x, p.y, p.z)) - scene.plane_offset));
  }
  EXPECT_GT(valid, dev.levels[0].vertex.size() * 8 / 10);
  EXPECT_LT(worst, 1e-3) << "vertex map of a plane seen through a distorted camera, metres off the plane";
  // Control: the same depth taken as pinhole (no undistortion) is visibly not planar, so the
  // bound above does test the undistortion.
  double naive_worst = 0;
  for (int y = 0; y < cam.height; ++y)
    for (int x = 0; x < cam.width; ++x) {
      const double z = frame.depth.DepthM(x, y);
      if (z <= 0) continue;
      const Eigen::Vector3d p((x - cam.cx) / cam.fx * z, (y - cam.cy) / cam.fy * z, z);
      naive_worst = std::max(naive_worst, std::abs(scene.plane_n.dot(p) - scene.plane_offset));
    }
  EXPECT_GT(naive_worst, 1e-2);
}

TEST_F(BuildViewsTest, FrameWithoutColorHasNoColorOrIntensity) {
  const CameraModel cam = CameraModel::Pinhole(80, 60, 75.0, 75.0, 39.5, 29.5);
  const calib::Sensor sensor = MakeSensor(cam, cam);
  capture::Frame frame;
  frame.depth = RenderDepth(Scene{}, cam, 0.001);
  ExpectMatchesReference(sensor, frame, frame.depth, {}, {});
  Downloaded dev;
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &dev));
  for (const Level& level : dev.levels) {
    EXPECT_TRUE(std::all_of(level.intensity.begin(), level.intensity.end(), [](float i) { return i == 0.0f; }));
    EXPECT_TRUE(std::all_of(level.gradient.begin(), level.gradient.end(), [](float g) { return g == 0.0f; }));
  }
}

TEST_F(BuildViewsTest, ReusesBuffersAcrossFramesAndReallocatesOnResize) {
  const CameraModel cam = CameraModel::Pinhole(80, 60, 75.0, 75.0, 39.5, 29.5);
  calib::Sensor sensor = MakeSensor(cam, cam);
  capture::Frame frame;
  frame.depth = RenderDepth(Scene{}, cam, 0.001);
  frame.color = RenderColor(Scene{}, cam, Transform::Identity());
  DeviceViews views;
  Downloaded first, second;
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &first, &views));
  const cl_mem depth_mem = views.views[0].levels[0].depth_m.mem();
  const cl_mem normal_mem = views.views[0].levels[2].normal.mem();
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &second, &views));
  EXPECT_EQ(views.views[0].levels[0].depth_m.mem(), depth_mem);
  EXPECT_EQ(views.views[0].levels[2].normal.mem(), normal_mem);
  EXPECT_EQ(first.levels[1].depth_m, second.levels[1].depth_m);  // same input, same output
  // A smaller sensor: new buffers of the new size, and the new intrinsics on the device.
  const CameraModel small = CameraModel::Pinhole(40, 30, 37.5, 37.5, 19.5, 14.5);
  sensor = MakeSensor(small, small);
  frame.depth = RenderDepth(Scene{}, small, 0.001);
  frame.color = RenderColor(Scene{}, small, Transform::Identity());
  Downloaded third;
  ASSERT_NO_FATAL_FAILURE(BuildOne(sensor, frame, {}, &third, &views));
  EXPECT_EQ(views.views[0].levels[0].depth_m.count(), 40u * 30u);
  EXPECT_EQ(third.levels[2].width, 10);
  ASSERT_OK_AND_ASSIGN(std::vector<cl::CameraParams> on_device, views.views[0].levels[1].camera_buffer.Download(ctx()));
  EXPECT_EQ(on_device[0].width, 20);
  EXPECT_FLOAT_EQ(on_device[0].fx, 18.75f);
}

TEST_F(BuildViewsTest, BuildsEveryFrameOfAMultiSensorFrameSet) {
  const CameraModel a = CameraModel::Pinhole(80, 60, 75.0, 75.0, 39.5, 29.5);
  const CameraModel b = CameraModel::Pinhole(64, 48, 60.0, 60.0, 31.5, 23.5);
  calib::Rig rig{{MakeSensor(a, a), MakeSensor(b, b)}};
  rig.sensors[1].id = "bar1";
  rig.sensors[1].world_T_depth.translation() = Eigen::Vector3d(1, 2, 3);
  capture::FrameSet set;
  set.frames.resize(2);
  set.frames[0].sensor_index = 1;
  set.frames[0].depth = RenderDepth(Scene{}, b, 0.001);
  set.frames[1].sensor_index = 0;
  set.frames[1].depth = RenderDepth(Scene{}, a, 0.001);
  DeviceViews views;
  ASSERT_OK(BuildViews(*registry_, set, rig, {}, &views));
  ASSERT_EQ(views.views.size(), 2u);
  EXPECT_EQ(views.views[0].sensor_index, 1);
  EXPECT_EQ(views.views[0].levels[0].width, 64);
  EXPECT_TRUE(views.views[0].world_T_depth.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
  EXPECT_EQ(views.views[1].levels[0].width, 80);
  EXPECT_FALSE(views.views[1].has_color);
}

TEST_F(BuildViewsTest, RejectsBadInputWithAClearError) {
  const CameraModel cam = CameraModel::Pinhole(80, 60, 75.0, 75.0, 39.5, 29.5);
  calib::Rig rig{{MakeSensor(cam, cam)}};
  capture::FrameSet set;
  set.frames.resize(1);
  set.frames[0].depth = DepthImage{Image<uint16_t>(81, 60, 1000), 0.001};
  DeviceViews views;
  Status s = BuildViews(*registry_, set, rig, {}, &views);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("bar0"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("81x60"), std::string::npos) << s.message();

  set.frames[0].depth = DepthImage{Image<uint16_t>(80, 60, 1000), 0.001};
  set.frames[0].sensor_index = 3;
  EXPECT_EQ(BuildViews(*registry_, set, rig, {}, &views).code(), StatusCode::kInvalidArgument);

  set.frames[0].sensor_index = 0;
  set.frames[0].mask = Mask(10, 10, 1);
  EXPECT_EQ(BuildViews(*registry_, set, rig, {}, &views).code(), StatusCode::kInvalidArgument);
  set.frames[0].mask = Mask();
  set.frames[0].color = ColorImage(10, 10);
  EXPECT_EQ(BuildViews(*registry_, set, rig, {}, &views).code(), StatusCode::kInvalidArgument);
  set.frames[0].color = ColorImage();

  BuildViewsOptions bad;
  bad.bilateral_sigma_range_m = std::nanf("");
  s = BuildViews(*registry_, set, rig, bad, &views);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("bilateral_sigma_range_m"), std::string::npos) << s.message();
  bad = {};
  bad.bilateral_radius_px = -1;
  EXPECT_EQ(bad.Validate().code(), StatusCode::kInvalidArgument);

  // NaN intrinsics in the rig are reported, not computed with.
  rig.sensors[0].depth.fx = std::nan("");
  EXPECT_EQ(BuildViews(*registry_, set, rig, {}, &views).code(), StatusCode::kInvalidArgument);
  rig.sensors[0].depth.fx = 75.0;
  EXPECT_OK(BuildViews(*registry_, set, rig, {}, &views));
}

}  // namespace
}  // namespace holocap::fusion
