// fusion/kernels/detail_layer.cl against the double-precision references in
// tests/reference/detail_layer_reference.h, on a patch with 2.5 mm relief (30 mm period) that the
// coarse 5 mm volume does not hold (it holds the smooth plane); plus the end properties: the
// superimposed mesh follows the relief, the layer survives a warp, and a full pool is counted.
#include "fusion/detail_layer.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "core_cl/core_cl_kernels.h"
#include "fusion/extract_mesh.h"
#include "fusion/fusion_kernels.h"
#include "reference/analytic_tsdf.h"
#include "reference/detail_layer_reference.h"
#include "reference/tsdf_reference.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

using reference::RefView;

constexpr int kWidth = 320, kHeight = 288;
constexpr double kF = 252.0;
constexpr double kZ0 = 1.2, kAmplitude = 0.0025, kPeriod = 0.030, kHalfPatch = 0.22;

// The relief in the patch's own frame: z = kZ0 + a sin(2πx/λ) sin(2πy/λ), |x|, |y| < kHalfPatch.
double Relief(double x, double y) {
  return kZ0 + kAmplitude * std::sin(2 * M_PI * x / kPeriod) * std::sin(2 * M_PI * y / kPeriod);
}

// A rigid motion of the patch (world = motion · patch frame).
struct Scene {
  Eigen::Isometry3d motion = Eigen::Isometry3d::Identity();
};

Eigen::Isometry3d CameraPose() {
  Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
  pose.linear() = Eigen::AngleAxisd(0.08, Eigen::Vector3d::UnitY()).toRotationMatrix() *
                  Eigen::AngleAxisd(-0.05, Eigen::Vector3d::UnitX()).toRotationMatrix();
  pose.translation() = Eigen::Vector3d(-0.09, 0.05, -0.02);
  return pose;
}

// Exact render of the relief. Per pixel centre the ray is solved in the patch's frame: bracketed
// from its intersection with the mean plane (the relief is within ±2.5 mm of it and its slope is
// below 0.6), 0.5 mm steps over ±8 mm, then bisection; the normal is the heightfield's analytic
// one, facing the camera. (Cheap enough for the sanitizer build: about 60 evaluations per pixel.)
RefView RenderRelief(const Scene& s) {
  RefView v;
  v.world_T_depth = CameraPose();
  v.fx = v.fy = kF;
  v.cx = (kWidth - 1) / 2.0;
  v.cy = (kHeight - 1) / 2.0;
  v.width = kWidth;
  v.height = kHeight;
  v.depth.assign(kWidth * kHeight, 0.0f);
  v.normal.assign(kWidth * kHeight, Eigen::Vector3f::Zero());
  v.color.assign(kWidth * kHeight, 0u);
  // Camera → patch frame, once.
  const Eigen::Isometry3d patch_T_camera = s.motion.inverse() * v.world_T_depth;
  const Eigen::Matrix3d rot = patch_T_camera.linear();
  const Eigen::Vector3d origin = patch_T_camera.translation();
  const double k = 2 * M_PI / kPeriod;
  for (int y = 0; y < kHeight; ++y)
    for (int x = 0; x < kWidth; ++x) {
      const Eigen::Vector3d dir = rot * Eigen::Vector3d((x - v.cx) / kF, (y - v.cy) / kF, 1.0);  // per unit depth
      if (!(dir.z() > 1e-6)) continue;
      auto f = [&](double z) {
        const Eigen::Vector3d p = origin + z * dir;
        return p.z() - Relief(p.x(), p.y());
      };
      const double z_plane = (kZ0 - origin.z()) / dir.z();
      double lo = z_plane - 0.008, f_lo = f(lo);
      if (!(f_lo < 0)) continue;
      bool found = false;
      double hi = lo;
      for (int step = 1; step <= 32; ++step) {
        hi = z_plane - 0.008 + 0.0005 * step;
        if (f(hi) >= 0) {
          found = true;
          break;
        }
        lo = hi;
      }
      if (!found) continue;
      for (int it = 0; it < 30; ++it) {
        const double mid = 0.5 * (lo + hi);
        (f(mid) < 0 ? lo : hi) = mid;
      }
      const double z = 0.5 * (lo + hi);
      const Eigen::Vector3d p = origin + z * dir;
      if (std::abs(p.x()) > kHalfPatch || std::abs(p.y()) > kHalfPatch) continue;
      // Gradient of p.z − h(p.x, p.y) in the patch frame; −gradient faces the camera.
      const double gx = -kAmplitude * k * std::cos(k * p.x()) * std::sin(k * p.y());
      const double gy = -kAmplitude * k * std::sin(k * p.x()) * std::cos(k * p.y());
      const Eigen::Vector3d n = rot.transpose() * (-Eigen::Vector3d(gx, gy, 1.0).normalized());
      v.depth[y * kWidth + x] = static_cast<float>(z);
      v.normal[y * kWidth + x] = n.cast<float>();
    }
  return v;
}

reference::RefDetailCamera RefCamera(const RefView& v) {
  reference::RefDetailCamera c;
  c.fx = v.fx;
  c.fy = v.fy;
  c.cx = v.cx;
  c.cy = v.cy;
  c.width = v.width;
  c.height = v.height;
  c.world_T_depth = v.world_T_depth;
  return c;
}

std::vector<double> ToDouble(const std::vector<float>& v) { return std::vector<double>(v.begin(), v.end()); }

reference::RefDetailLayer ToRef(const DetailLayer::ViewImages& img, int S) {
  reference::RefDetailLayer r;
  r.dbar = ToDouble(img.reference_depth);
  r.samples.resize(img.samples.size());
  for (size_t i = 0; i < img.samples.size(); ++i) r.samples[i] = {img.samples[i].x, img.samples[i].y};
  (void)S;
  return r;
}

class DetailLayerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  const cl::Context& ctx() const { return registry_->context(); }

  // The coarse surface: the smooth plane z = kZ0 of the patch, moved with it, meshed from a 5 mm
  // volume.
  TriangleMesh CoarseMesh(const Scene& s) {
    TsdfVolumeOptions vo;
    vo.max_bricks = 4096;
    auto volume = TsdfVolume::Create(*registry_, vo);
    EXPECT_TRUE(volume.ok()) << volume.status().ToString();
    const Eigen::Isometry3d inv = s.motion.inverse();
    const auto sdf = [&](const Eigen::Vector3d& p) { return kZ0 - (inv * p).z(); };
    const Eigen::Vector3d c = s.motion * Eigen::Vector3d(0, 0, kZ0);
    const Eigen::Vector3d half(kHalfPatch, kHalfPatch, 0.05);
    HostBricks bricks = reference::SampleSdf(
        sdf, [](const Eigen::Vector3d&) { return Eigen::Vector3d(128, 128, 128); }, c - half, c + half, vo.voxel_m,
        vo.truncation_m);
    EXPECT_OK(volume->Upload(bricks));
    auto mesh = ExtractMesh(*registry_, *volume, {});
    EXPECT_TRUE(mesh.ok()) << mesh.status().ToString();
    return std::move(mesh).value();
  }

  DeviceViews Upload(const RefView& v) {
    DeviceViews views;
    auto dv = reference::UploadView(ctx(), v);
    EXPECT_TRUE(dv.ok()) << dv.status().ToString();
    views.views.push_back(std::move(dv).value());
    return views;
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
};

TEST_F(DetailLayerTest, FreshLayerMatchesReferenceAndTheMeshFollowsTheReliefTheVolumeSmooths) {
  const Scene scene;
  const RefView view = RenderRelief(scene);
  const DeviceViews views = Upload(view);
  const TriangleMesh coarse = CoarseMesh(scene);
  DetailLayerOptions o;
  o.min_weight = 0.25f;  // one frame
  ASSERT_OK_AND_ASSIGN(DetailLayer layer, DetailLayer::Create(*registry_, o));
  DetailReport report;
  ASSERT_OK(layer.Update(views, coarse, nullptr, &report));
  ASSERT_OK_AND_ASSIGN(DetailLayer::ViewImages img, layer.Download(0));
  EXPECT_GT(report.rays, 7000);  // the patch covers about 92 × 92 pixels
  EXPECT_EQ(report.rays_dropped, 0);

  // detail_update and detail_extract against the reference, on the device's d̄.
  const auto ref = reference::RefDetailUpdate(RefCamera(view), ToDouble(img.reference_depth), view.depth,
                                              view.normal, nullptr, nullptr, o);
  const std::vector<double> ref_detail = reference::RefDetailExtract(ref, o);
  double max_dt = 0, max_dw = 0, max_dz = 0;
  int crossings = 0, mismatched = 0;
  for (size_t p = 0; p < img.reference_depth.size(); ++p) {
    for (int j = 0; j < o.samples; ++j) {
      max_dt = std::max(max_dt, std::abs(img.samples[p * o.samples + j].x - ref.samples[p * o.samples + j].x()));
      max_dw = std::max(max_dw, std::abs(img.samples[p * o.samples + j].y - ref.samples[p * o.samples + j].y()));
    }
    if ((img.detail_depth[p] > 0) != (ref_detail[p] > 0)) ++mismatched;
    if (img.detail_depth[p] > 0 && ref_detail[p] > 0) {
      ++crossings;
      max_dz = std::max(max_dz, std::abs(img.detail_depth[p] - ref_detail[p]));
    }
  }
  EXPECT_LT(max_dt, 1e-4);
  EXPECT_LT(max_dw, 1e-5);
  EXPECT_LT(max_dz, 1e-5);
  EXPECT_EQ(mismatched, 0);
  EXPECT_GT(crossings, 7000);

  // One exact frame: the zero crossing is the measured depth (the TSDF is linear between samples).
  double max_err = 0;
  for (size_t p = 0; p < view.depth.size(); ++p)
    if (img.detail_depth[p] > 0) max_err = std::max<double>(max_err, std::abs(img.detail_depth[p] - view.depth[p]));
  EXPECT_LT(max_err, 1e-4);

  // detail_offsets against the reference, then the surface error of the coarse mesh before and
  // after, in the patch's interior.
  const TriangleMesh& mesh = coarse;
  ASSERT_GT(mesh.vertices.size(), 1000u);
  std::vector<Eigen::Vector3d> v0, n0;
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    v0.push_back(mesh.vertices[i].cast<double>());
    n0.push_back(mesh.normals[i].cast<double>());
  }
  const std::vector<std::optional<double>> ref_h = reference::RefDetailOffsets(
      v0, n0, {{RefCamera(view), ToDouble(img.reference_depth), ToDouble(img.detail_depth)}}, o);
  TriangleMesh moved = mesh;
  ASSERT_OK(layer.Apply(views, &moved, &report));
  int compared = 0, disagree = 0;
  double max_dv = 0;
  for (size_t i = 0; i < v0.size(); ++i) {
    const double dv = (moved.vertices[i].cast<double>() - v0[i]).norm();
    if (!ref_h[i]) {
      if (dv > 0) ++disagree;
      continue;
    }
    ++compared;
    max_dv = std::max(max_dv, (moved.vertices[i].cast<double>() - (v0[i] + *ref_h[i] * n0[i])).norm());
  }
  EXPECT_GT(compared, static_cast<int>(v0.size()) / 2);
  EXPECT_LE(disagree, static_cast<int>(v0.size()) / 1000);
  EXPECT_LT(max_dv, 2e-5);
  EXPECT_EQ(report.moved_vertices, compared + disagree);

  auto rms_error = [&](const std::vector<Eigen::Vector3f>& vs) {
    double sum = 0;
    int n = 0;
    for (const Eigen::Vector3f& p : vs) {
      if (std::abs(p.x()) > kHalfPatch - 0.03 || std::abs(p.y()) > kHalfPatch - 0.03) continue;
      const double e = p.z() - Relief(p.x(), p.y());
      sum += e * e;
      ++n;
    }
    return std::sqrt(sum / std::max(n, 1));
  };
  const double before = rms_error(mesh.vertices), after = rms_error(moved.vertices);
  std::printf("relief 2.5 mm / 30 mm: coarse mesh RMS %.3f mm, with the detail layer %.3f mm; mean offset %.3f mm\n",
              1e3 * before, 1e3 * after, 1e3 * report.mean_offset_m);
  EXPECT_GT(before, 1e-3);
  EXPECT_LT(after, 0.4 * before);
}

TEST_F(DetailLayerTest, ResamplingThroughTheWarpMatchesReferenceAndKeepsTheRelief) {
  const Scene a;
  Scene b;
  // Node 0 at the patch centre: R (x − g) + g + t, a 3° turn about the view axis plus 7, −4, 5 mm.
  DeformationGraph graph;
  graph.node_positions = {Eigen::Vector3f(0, 0, static_cast<float>(kZ0))};
  graph.skin_sigma_m = 0.05f;
  WarpField previous = WarpField::Identity(1), current = WarpField::Identity(1);
  const Eigen::Matrix3d r = Eigen::AngleAxisd(0.05, Eigen::Vector3d(0.1, 0.2, 1.0).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(0.007, -0.004, 0.005), g(0, 0, kZ0);
  current.node_rotations[0] = r.cast<float>();
  current.node_translations[0] = t.cast<float>();
  b.motion.linear() = r;
  b.motion.translation() = g + t - r * g;
  const RefView va = RenderRelief(a), vb = RenderRelief(b);
  const DeviceViews views_a = Upload(va), views_b = Upload(vb);
  const TriangleMesh coarse_a = CoarseMesh(a), coarse_b = CoarseMesh(b);

  DetailLayerOptions o;
  o.min_weight = 0.25f;
  ASSERT_OK_AND_ASSIGN(DetailLayer layer, DetailLayer::Create(*registry_, o));
  ASSERT_OK(layer.Update(views_a, coarse_a, nullptr, nullptr));
  ASSERT_OK_AND_ASSIGN(DetailLayer::ViewImages img_a, layer.Download(0));

  // Pixel skinning of frame b: every measured pixel on node 0.
  const size_t n = static_cast<size_t>(kWidth) * kHeight;
  std::vector<cl_int4> nodes(n);
  std::vector<cl::Float4> weights(n);
  reference::RefDetailMotion ref_motion{&graph, &current, &previous, {}, {}};
  for (size_t p = 0; p < n; ++p) {
    const bool on = vb.depth[p] > 0;
    nodes[p] = cl_int4{{on ? 0 : -1, -1, -1, -1}};
    weights[p] = cl::Float4{on ? 1.0f : 0.0f, 0, 0, 0};
    ref_motion.pixel_nodes.push_back({on ? 0 : -1, -1, -1, -1});
    ref_motion.pixel_weights.push_back({on ? 1.0 : 0.0, 0, 0, 0});
  }
  ASSERT_OK_AND_ASSIGN(auto node_buf, cl::Buffer<cl_int4>::Create(ctx(), n));
  ASSERT_OK_AND_ASSIGN(auto weight_buf, cl::Buffer<cl::Float4>::Create(ctx(), n));
  ASSERT_OK(node_buf.Write(ctx(), std::span<const cl_int4>(nodes)));
  ASSERT_OK(weight_buf.Write(ctx(), std::span<const cl::Float4>(weights)));
  const DetailMotion motion{&graph, &current, &previous, {&node_buf}, {&weight_buf}};
  DetailReport report;
  ASSERT_OK(layer.Update(views_b, coarse_b, &motion, &report));
  EXPECT_EQ(report.resampled_rays, report.rays);
  ASSERT_OK_AND_ASSIGN(DetailLayer::ViewImages img_b, layer.Download(0));

  const reference::RefDetailLayer prev = ToRef(img_a, o.samples);
  const auto ref = reference::RefDetailUpdate(RefCamera(vb), ToDouble(img_b.reference_depth), vb.depth, vb.normal,
                                              &prev, &ref_motion, o);
  // Bilinear lookups whose projection lands on a pixel boundary can pick other neighbours in float
  // than in double: a handful of samples, so the bound is on all but 0.1 %.
  int far = 0, total = 0;
  double max_dt = 0;
  for (size_t i = 0; i < ref.samples.size(); ++i) {
    if (!(ref.samples[i].y() > 0) && !(img_b.samples[i].y > 0)) continue;
    ++total;
    const double dt = std::abs(img_b.samples[i].x - ref.samples[i].x()), dw = std::abs(img_b.samples[i].y - ref.samples[i].y());
    if (dt > 1e-3 || dw > 1e-3) ++far;
    else max_dt = std::max(max_dt, dt);
  }
  EXPECT_GT(total, 50000);
  EXPECT_LE(far, total / 1000) << far << " of " << total << " samples differ from the reference";

  // The carried-over weight: rays in the interior hold both frames (more than one observation).
  // And the detail surface of frame b is frame b's relief.
  std::vector<double> errors;
  int interior = 0, carried = 0;
  const int c = (o.samples - 1) / 2;
  for (size_t p = 0; p < n; ++p) {
    if (!(vb.depth[p] > 0) || !(img_b.reference_depth[p] > 0)) continue;
    const int x = static_cast<int>(p % kWidth), y = static_cast<int>(p / kWidth);
    if (x < 20 || y < 20 || x >= kWidth - 20 || y >= kHeight - 20) continue;
    ++interior;
    const float w = img_b.samples[p * o.samples + c].y;
    if (w > 1.2f * std::max(0.3f, -vb.normal[p].z())) ++carried;
    if (img_b.detail_depth[p] > 0) errors.push_back(std::abs(img_b.detail_depth[p] - vb.depth[p]));
  }
  ASSERT_GT(interior, 6000);
  EXPECT_GT(carried, 0.8 * interior);
  ASSERT_GT(errors.size(), 0.9 * interior);
  std::sort(errors.begin(), errors.end());
  const double p50 = errors[errors.size() / 2], p95 = errors[errors.size() * 95 / 100];
  std::printf("after a warped frame: %d of %d interior rays carry the previous frame; detail depth error p50 %.3f "
              "mm, p95 %.3f mm\n", carried, interior, 1e3 * p50, 1e3 * p95);
  EXPECT_LT(p50, 3e-4);
  EXPECT_LT(p95, 1e-3);
}

TEST_F(DetailLayerTest, FullPoolCountsTheRaysItDrops) {
  const Scene scene;
  const RefView view = RenderRelief(scene);
  const DeviceViews views = Upload(view);
  const TriangleMesh coarse = CoarseMesh(scene);
  DetailLayerOptions o;
  o.min_weight = 0.25f;
  ASSERT_OK_AND_ASSIGN(DetailLayer roomy, DetailLayer::Create(*registry_, o));
  DetailReport all;
  ASSERT_OK(roomy.Update(views, coarse, nullptr, &all));
  o.max_rays = 2000;
  ASSERT_OK_AND_ASSIGN(DetailLayer small, DetailLayer::Create(*registry_, o));
  DetailReport some;
  ASSERT_OK(small.Update(views, coarse, nullptr, &some));
  EXPECT_EQ(some.rays, 2000);
  EXPECT_EQ(some.rays + some.rays_dropped, all.rays);
  ASSERT_OK_AND_ASSIGN(DetailLayer::ViewImages img, small.Download(0));
  const auto with_detail = std::count_if(img.detail_depth.begin(), img.detail_depth.end(), [](float z) { return z > 0; });
  EXPECT_GT(with_detail, 1000);  // some rays lie on the splat border, beyond the measured depth
  EXPECT_LE(with_detail, 2000);
}

TEST(DetailLayerOptionsTest, BadValuesNameTheField) {
  DetailLayerOptions o;
  o.samples = 2;
  EXPECT_NE(o.Validate().message().find("detail.samples"), std::string::npos);
  o = {};
  o.spacing_m = 0;
  EXPECT_NE(o.Validate().message().find("detail.spacing_m"), std::string::npos);
  o = {};
  o.max_rays = 0;
  EXPECT_NE(o.Validate().message().find("detail.max_rays"), std::string::npos);
  o = {};
  EXPECT_TRUE(o.Validate().ok());
}

}  // namespace
}  // namespace holocap::fusion
