// The per-triangle atlas (atlas/atlas_layout.h, atlas/atlas_baker.h): the layout's no-bleed
// property, bake_atlas.cl against the plain C++ reference in tests/reference/atlas_reference.*, and
// the texture's quality on a held-out camera against the simulator's ground-truth render.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "atlas/atlas_baker.h"
#include "atlas/atlas_kernels.h"
#include "atlas/atlas_layout.h"
#include "atlas/mesh_renderer.h"
#include "atlas/photometric_refine.h"
#include "capture/simulator/studio8_rig.h"
#include "capture/simulator/studio_simulator.h"
#include "capture/simulator/subject.h"
#include "core/mesh_subdivide.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"
#include "reference/atlas_reference.h"
#include "support/test_env.h"

namespace holocap::atlas {
namespace {

TEST(AtlasLayoutTest, SizesToTheTriangleCount) {
  ASSERT_OK_AND_ASSIGN(AtlasLayout l100k, AtlasLayout::For(100000, {}));
  EXPECT_EQ(l100k.width, 2048);
  EXPECT_EQ(l100k.height, 2048);
  EXPECT_GE(l100k.capacity(), 100000);
  ASSERT_OK_AND_ASSIGN(AtlasLayout l50k, AtlasLayout::For(50000, {}));
  EXPECT_EQ(l50k.width, 2048);
  EXPECT_EQ(l50k.height, 1024);
  EXPECT_GE(l50k.capacity(), 50000);
  ASSERT_OK_AND_ASSIGN(AtlasLayout one, AtlasLayout::For(1, {}));
  EXPECT_EQ(one.width, 8);
  EXPECT_EQ(one.height, 8);
  ASSERT_OK_AND_ASSIGN(AtlasLayout fixed, AtlasLayout::For(1000, {.square_texels = 5, .atlas_size = 512}));
  EXPECT_EQ(fixed.width, 512);
  EXPECT_EQ(fixed.height, 512);
  EXPECT_EQ(fixed.squares_per_row, 102);
}

TEST(AtlasLayoutTest, TooManyTrianglesIsResourceExhaustedWithTheFixes) {
  auto r = AtlasLayout::For(40000, {.square_texels = 16, .atlas_size = 2048});  // capacity 32768
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(r.status().message().find("32768"), std::string::npos) << r.status().message();
  EXPECT_NE(r.status().message().find("max_triangles"), std::string::npos) << r.status().message();
  EXPECT_FALSE(AtlasLayout::For(10, {.square_texels = 3}).ok());
  EXPECT_FALSE(AtlasLayout::For(0, {}).ok());
}

// Every bilinear footprint of a point inside a triangle's render UVs reads only texels that
// triangle owns (so no colour bleeds between triangles), and every corner lies inside its square.
// RenderMeshColor's supersampling against a dense reference: a fronto-parallel quad whose texture
// has 8 random texels per pixel. A camera pixel sees the mean of the texture over its square; one
// bilinear sample per pixel aliases, 7×7 sub-samples come close to that mean, and the coverage
// (the pixel centre's) does not change.
TEST(MeshRendererTest, SupersamplingConvergesToThePixelFootprintMean) {
  std::mt19937 rng(11);
  TriangleMesh mesh;
  mesh.texture = ColorImage(256, 256);
  for (Rgb8& p : mesh.texture.pixels())
    p = {static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng()), static_cast<uint8_t>(rng())};
  // Camera at the origin looking down +z; the quad at z = 1 m spans pixels [8, 40) in x and y.
  const CameraModel cam = CameraModel::Pinhole(48, 48, 100, 100, 23.5, 23.5);
  auto at = [&](double px, double py) {
    return Eigen::Vector3f(static_cast<float>((px - cam.cx) / cam.fx), static_cast<float>((py - cam.cy) / cam.fy), 1.0f);
  };
  mesh.vertices = {at(7.5, 7.5), at(39.5, 7.5), at(39.5, 39.5), at(7.5, 39.5)};
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  const Eigen::Vector2f uv[4] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  mesh.corner_uvs = {uv[0], uv[1], uv[2], uv[0], uv[2], uv[3]};
  // The reference: the bilinear texture averaged over each pixel's square, 32×32 points.
  auto bilinear = [&](float u, float v) {
    const float x = std::clamp(u * 256 - 0.5f, 0.0f, 255.0f), y = std::clamp(v * 256 - 0.5f, 0.0f, 255.0f);
    const int x0 = std::min(static_cast<int>(x), 254), y0 = std::min(static_cast<int>(y), 254);
    const float ax = x - x0, ay = y - y0;
    auto f = [&](int xx, int yy) {
      const Rgb8& c = mesh.texture.at(xx, yy);
      return Eigen::Vector3f(c.r, c.g, c.b);
    };
    return Eigen::Vector3f((1 - ay) * ((1 - ax) * f(x0, y0) + ax * f(x0 + 1, y0)) +
                           ay * ((1 - ax) * f(x0, y0 + 1) + ax * f(x0 + 1, y0 + 1)));
  };
  ColorImage one, many;
  Mask covered_one, covered_many;
  ASSERT_OK(RenderMeshColor(mesh, cam, Transform::Identity(), MeshColorSource::kTexture, &one, &covered_one));
  ASSERT_OK(RenderMeshColor(mesh, cam, Transform::Identity(), MeshColorSource::kTexture, {.supersample = 7}, &many,
                            &covered_many));
  double se_one = 0, se_many = 0;
  int n = 0;
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 48; ++x) {
      const bool inside = x >= 8 && x < 40 && y >= 8 && y < 40;
      ASSERT_EQ(covered_one.at(x, y) != 0, inside) << x << "," << y;
      ASSERT_EQ(covered_many.at(x, y), covered_one.at(x, y)) << x << "," << y;
      if (!inside) continue;
      Eigen::Vector3f mean = Eigen::Vector3f::Zero();
      for (int j = 0; j < 32; ++j)
        for (int i = 0; i < 32; ++i)
          mean += bilinear((x - 8 + (i + 0.5f) / 32) / 32, (y - 8 + (j + 0.5f) / 32) / 32);
      mean /= 1024.0f;
      auto err = [&](const Rgb8& c) { return (Eigen::Vector3f(c.r, c.g, c.b) - mean).squaredNorm(); };
      se_one += err(one.at(x, y));
      se_many += err(many.at(x, y));
      ++n;
    }
  const double rms_one = std::sqrt(se_one / (3 * n)), rms_many = std::sqrt(se_many / (3 * n));
  std::printf("pixel-footprint mean: rms error %.2f levels with one sample, %.2f with 7x7\n", rms_one, rms_many);
  EXPECT_GT(rms_one, 20.0);  // aliasing: one bilinear sample of 8×8 random texels
  EXPECT_LT(rms_many, 0.25 * rms_one);
  // The default is one sample at the pixel centre, as before.
  ColorImage plain;
  ASSERT_OK(RenderMeshColor(mesh, cam, Transform::Identity(), MeshColorSource::kTexture, {.supersample = 1}, &plain,
                            &covered_many));
  EXPECT_TRUE(plain.pixels() == one.pixels());
  EXPECT_FALSE(RenderMeshColor(mesh, cam, Transform::Identity(), MeshColorSource::kTexture, {.supersample = 4}, &plain,
                               &covered_many)
                   .ok());
  // Both sources from one rasterisation are the two separate renders, pixel for pixel.
  mesh.colors = {{250, 0, 0}, {0, 250, 0}, {0, 0, 250}, {120, 120, 0}};
  ColorImage vc, vc_both, tex_both;
  Mask covered_vc, covered_both;
  ASSERT_OK(RenderMeshColor(mesh, cam, Transform::Identity(), MeshColorSource::kVertexColor, {.supersample = 7}, &vc,
                            &covered_vc));
  ASSERT_OK(RenderMeshColors(mesh, cam, Transform::Identity(), {.supersample = 7}, &vc_both, &tex_both, &covered_both));
  EXPECT_TRUE(vc_both.pixels() == vc.pixels());
  EXPECT_TRUE(tex_both.pixels() == many.pixels());
  EXPECT_TRUE(covered_both.pixels() == covered_vc.pixels());
}

TEST(AtlasLayoutTest, BilinearFootprintsStayInsideTheirTriangle) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> uni(0.0f, 1.0f);
  for (int square : {4, 5, 8, 16}) {
    ASSERT_OK_AND_ASSIGN(AtlasLayout l, AtlasLayout::For(37, {.square_texels = square, .atlas_size = 128}));
    for (int64_t t = 0; t < l.num_triangles; ++t) {
      const Eigen::Vector2f c0 = l.CornerTexel(t, 0), c1 = l.CornerTexel(t, 1), c2 = l.CornerTexel(t, 2);
      for (int s = 0; s < 200; ++s) {
        float a = uni(rng), b = uni(rng);
        if (s < 3) a = s == 1 ? 1.0f : 0.0f, b = s == 2 ? 1.0f : 0.0f;  // the corners themselves
        if (a + b > 1.0f) a = 1.0f - a, b = 1.0f - b;
        const Eigen::Vector2f q = c0 + a * (c1 - c0) + b * (c2 - c0);
        const int x0 = static_cast<int>(std::floor(q.x() - 0.5f)), y0 = static_cast<int>(std::floor(q.y() - 0.5f));
        for (int dy = 0; dy <= 1; ++dy)
          for (int dx = 0; dx <= 1; ++dx)
            ASSERT_EQ(l.TexelOwner(x0 + dx, y0 + dy), t)
                << "square " << square << " triangle " << t << " sample (" << q.x() << ", " << q.y() << ")";
      }
    }
  }
}

// A simulated studio frame: CesiumMan (textured) seen by the small studio8 rig with ideal sensors,
// plus a held-out colour camera between bars 0 and 1, higher up, that no view contains.
class AtlasBakerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(
                                        ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(), EmbeddedKernels()}));
    capture::StudioSimulatorOptions o;
    o.sensor.enabled = false;
    o.render_floor = false;
    ASSERT_OK_AND_ASSIGN(auto subject, capture::MakeSubject("cesiumman", testing::SourceDir()));
    ASSERT_OK_AND_ASSIGN(sim_, capture::StudioSimulator::Create(capture::MakeStudio8Rig(capture::Studio8Size::kSmall),
                                                                std::move(subject), o));
    ASSERT_OK_AND_ASSIGN(frame_, sim_->Render(0));
    ASSERT_OK(fusion::BuildViews(*registry_, frame_.frame_set, sim_->rig(), {}, &views_));
    ASSERT_EQ(views_.views.size(), 8u);
  }

  // Host copies of the device views, for the reference.
  std::vector<reference::RefAtlasView> HostViews() {
    std::vector<reference::RefAtlasView> out;
    for (const fusion::DeviceView& dv : views_.views) {
      const calib::Sensor& s = sim_->rig().sensors[dv.sensor_index];
      reference::RefAtlasView r;
      r.world_T_depth = dv.world_T_depth;
      r.world_T_color = dv.world_T_depth * s.color_T_depth.inverse();
      const cl::CameraParams& d = dv.levels[0].camera;
      r.depth = {d.fx, d.fy, d.cx, d.cy, d.width, d.height};
      const cl::CameraParams& c = dv.staging.color_params;
      r.color = {c.fx, c.fy, c.cx, c.cy, c.width, c.height};
      auto depth = dv.levels[0].depth_m.Download(registry_->context());
      EXPECT_OK(depth.status());
      if (depth.ok()) r.depth_m = *depth;
      auto rgb = dv.staging.rgb.Download(registry_->context());
      EXPECT_OK(rgb.status());
      if (rgb.ok()) r.rgb.assign(rgb->begin(), rgb->begin() + 3 * static_cast<size_t>(c.width) * c.height);
      out.push_back(std::move(r));
    }
    return out;
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
  std::unique_ptr<capture::StudioSimulator> sim_;
  capture::SimulatedFrame frame_;
  fusion::DeviceViews views_;
};

TEST_F(AtlasBakerTest, KernelsMatchTheReference) {
  TriangleMesh mesh = frame_.ground_truth;
  ASSERT_OK_AND_ASSIGN(AtlasBaker baker, AtlasBaker::Create(*registry_, {}));
  ASSERT_OK(baker.Bake(views_, sim_->rig(), &mesh));
  ASSERT_TRUE(mesh.textured());
  ASSERT_OK_AND_ASSIGN(AtlasLayout layout, AtlasLayout::For(static_cast<int64_t>(mesh.num_triangles()), {}));
  const ColorImage ref = reference::ReferenceBakeAtlas(mesh, HostViews(), layout, baker.options());
  ASSERT_EQ(ref.width(), mesh.texture.width());
  ASSERT_EQ(ref.height(), mesh.texture.height());
  int64_t within1 = 0, owned = 0;
  double sum = 0;
  for (int y = 0; y < ref.height(); ++y) {
    for (int x = 0; x < ref.width(); ++x) {
      const Rgb8 a = ref.at(x, y), b = mesh.texture.at(x, y);
      const int d = std::max({std::abs(a.r - b.r), std::abs(a.g - b.g), std::abs(a.b - b.b)});
      if (layout.TexelOwner(x, y) < 0) {
        ASSERT_EQ(d, 0) << "unused texel (" << x << ", " << y << ") must be black";
        continue;
      }
      ++owned;
      within1 += d <= 1;
      sum += d;
    }
  }
  std::printf("bake_texels vs reference: %lld texels, %.4f %% within 1 level, mean |d| %.4f\n",
              static_cast<long long>(owned), 100.0 * within1 / owned, sum / owned);
  // float vs double: visibility and bilinear weights near thresholds flip for a few texels only.
  EXPECT_GE(static_cast<double>(within1) / owned, 0.999);
  EXPECT_LE(sum / owned, 0.05);
}

TEST_F(AtlasBakerTest, TexelsNoCameraSeesTakeTheVertexColour) {
  TriangleMesh mesh = frame_.ground_truth;
  fusion::DeviceViews none;  // no views at all
  ASSERT_OK_AND_ASSIGN(AtlasBaker baker, AtlasBaker::Create(*registry_, {}));
  ASSERT_OK(baker.Bake(none, sim_->rig(), &mesh));
  ASSERT_OK_AND_ASSIGN(AtlasLayout layout, AtlasLayout::For(static_cast<int64_t>(mesh.num_triangles()), {}));
  const ColorImage ref = reference::ReferenceBakeAtlas(mesh, {}, layout, baker.options());
  int64_t differ = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    const Rgb8 a = ref.data()[i], b = mesh.texture.data()[i];
    differ += std::max({std::abs(a.r - b.r), std::abs(a.g - b.g), std::abs(a.b - b.b)}) > 1;
  }
  EXPECT_EQ(differ, 0);
  // And the texture renders like the vertex colours it came from.
  const calib::Sensor& s0 = sim_->rig().sensors[0];
  ColorImage tex, vc;
  Mask m1, m2;
  ASSERT_OK(RenderMeshColor(mesh, s0.color, s0.world_T_color(), MeshColorSource::kTexture, &tex, &m1));
  ASSERT_OK(RenderMeshColor(mesh, s0.color, s0.world_T_color(), MeshColorSource::kVertexColor, &vc, &m2));
  ASSERT_OK_AND_ASSIGN(PsnrResult p, MaskedPsnr(tex, vc, m1));
  std::printf("fallback texture vs vertex colours: %.2f dB over %lld px\n", p.psnr_db, static_cast<long long>(p.pixels));
  EXPECT_GE(p.psnr_db, 40.0);
}

// Issue #7's quality property on the ground-truth geometry: from a camera that is not one of the
// rig's, the atlas reproduces the subject's true (textured, shaded) appearance far better than
// per-vertex colour on the same mesh.
TEST_F(AtlasBakerTest, HeldOutViewMatchesTheGroundTruthTexture) {
  calib::Rig heldout;
  calib::Sensor s;
  s.id = "heldout";
  s.depth = CameraModel::Pinhole(640, 360, 302.5, 302.5, 319.5, 179.5);  // as the rig's colour cameras
  s.color = s.depth;
  s.world_T_depth = capture::LookAt(Eigen::Vector3d(2.4 * std::sin(0.39), 1.6, 2.4 * std::cos(0.39)),
                                    Eigen::Vector3d(0, 0.9, 0));
  heldout.sensors.push_back(s);
  capture::StudioSimulatorOptions o;
  o.sensor.enabled = false;
  o.render_floor = false;
  ASSERT_OK_AND_ASSIGN(auto subject, capture::MakeSubject("cesiumman", testing::SourceDir()));
  ASSERT_OK_AND_ASSIGN(auto gt_sim, capture::StudioSimulator::Create(heldout, std::move(subject), o));
  ASSERT_OK_AND_ASSIGN(capture::SimulatedFrame gt, gt_sim->Render(0));
  ASSERT_EQ(gt.frame_set.frames.size(), 1u);
  const capture::Frame& g = gt.frame_set.frames[0];
  ASSERT_FALSE(g.mask.empty());

  // CesiumMan has 4680 triangles, each several centimetres across: 32-texel squares (3DT-R's
  // code default) instead of 8 (sized for 5 mm marching-cubes meshes).
  TriangleMesh mesh = frame_.ground_truth;
  AtlasOptions options;
  options.layout.square_texels = 32;
  options.min_relative_weight = 0.0f;  // every view: on centimetre triangles pruning costs 1.8 dB
  ASSERT_OK_AND_ASSIGN(AtlasBaker baker, AtlasBaker::Create(*registry_, options));
  ASSERT_OK(baker.Bake(views_, sim_->rig(), &mesh));
  // The baseline: per-vertex colour from the same views by the same weights and visibility.
  mesh.colors = reference::ReferenceVertexColors(mesh, HostViews(), options);
  ColorImage tex, vc;
  Mask covered, covered_vc;
  ASSERT_OK(RenderMeshColor(mesh, s.color, s.world_T_color(), MeshColorSource::kTexture, &tex, &covered));
  ASSERT_OK(RenderMeshColor(mesh, s.color, s.world_T_color(), MeshColorSource::kVertexColor, &vc, &covered_vc));
  Mask both(covered.width(), covered.height(), 0);
  for (size_t i = 0; i < both.size(); ++i) both.data()[i] = covered.data()[i] && g.mask.data()[i] ? 255 : 0;
  ASSERT_OK_AND_ASSIGN(PsnrResult pt, MaskedPsnr(tex, g.color, both));
  ASSERT_OK_AND_ASSIGN(PsnrResult pv, MaskedPsnr(vc, g.color, both));
  std::printf("held-out view, GT geometry: atlas %.2f dB, vertex colour %.2f dB, over %lld px\n", pt.psnr_db,
              pv.psnr_db, static_cast<long long>(pt.pixels));
  EXPECT_GT(pt.pixels, 5000);
  EXPECT_GE(pt.psnr_db, 28.0);
  EXPECT_GE(pt.psnr_db - pv.psnr_db, 3.0);
}

// The ground-truth mesh pushed out by 3 mm along its normals, as a fused surface misplaces texture.
TriangleMesh Displaced(const TriangleMesh& mesh, float d) {
  TriangleMesh out = mesh;
  for (size_t i = 0; i < out.vertices.size(); ++i) out.vertices[i] += d * out.normals[i];
  return out;
}

TEST_F(AtlasBakerTest, PhotometricRefineKernelsMatchTheReference) {
  const TriangleMesh start = Displaced(frame_.ground_truth, 0.003f);
  TriangleMesh mesh = start;
  ASSERT_OK_AND_ASSIGN(PhotometricRefiner refiner, PhotometricRefiner::Create(*registry_, {}));
  RefineReport report;
  ASSERT_OK(refiner.Refine(views_, sim_->rig(), &mesh, &report));
  ASSERT_OK_AND_ASSIGN(std::vector<cl_float2> device, refiner.DownloadTargets());
  ASSERT_EQ(device.size(), start.vertices.size());
  const std::vector<Eigen::Vector2d> ref = reference::ReferencePhotometricTargets(start, HostViews(), refiner.options());
  // photometric_offsets: the same decision and the same offset (float against double: a cost or a
  // contrast at a threshold can flip a few vertices).
  int both = 0, same_decision = 0, close = 0, with_target = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    const bool d = device[i].s[1] > 0, r = ref[i].y() > 0;
    with_target += r;
    same_decision += d == r;
    if (d && r) {
      ++both;
      close += std::abs(device[i].s[0] - ref[i].x()) <= 5e-5 && std::abs(device[i].s[1] - ref[i].y()) <= 1e-3;
    }
  }
  std::printf("photometric_offsets vs reference: %zu vertices, %d with a target, same decision %d, offset within "
              "0.05 mm %d of %d; report: %d targets, mean offset %.3f mm\n",
              ref.size(), with_target, same_decision, close, both, report.targets, 1e3 * report.mean_offset_m);
  EXPECT_GE(with_target, static_cast<int>(ref.size() / 10));  // the test exercises the targets
  EXPECT_GE(same_decision, static_cast<int>(0.995 * ref.size()));
  EXPECT_GE(close, static_cast<int>(0.99 * both));
  EXPECT_EQ(report.targets, static_cast<int>(std::count_if(device.begin(), device.end(),
                                                           [](const cl_float2& t) { return t.s[1] > 0; })));
  // smooth_offsets + apply_offsets on the device's own targets: the reference sweeps agree.
  std::vector<Eigen::Vector2d> targets(device.size());
  for (size_t i = 0; i < device.size(); ++i) targets[i] = {device[i].s[0], device[i].s[1]};
  const std::vector<double> offsets = reference::ReferenceRefineOffsets(start, targets, refiner.options());
  double worst = 0;
  for (size_t i = 0; i < offsets.size(); ++i) {
    const Eigen::Vector3d expected = start.vertices[i].cast<double>() + offsets[i] * start.normals[i].cast<double>();
    worst = std::max(worst, (mesh.vertices[i].cast<double>() - expected).norm());
  }
  std::printf("smooth + apply vs reference: worst %.3g m\n", worst);
  EXPECT_LE(worst, 2e-6);
}

// The property the refinement is for, against the ground truth. The full studio8 rig (1280×720
// colour: a millimetre is a fifth of a colour pixel at 2 m), ideal sensors, CesiumMan's own mesh
// pushed along its normals by d; per vertex, the signed error along the normal against the truth.
struct RefineOutcome {
  int vertices = 0, targets = 0;
  double target_error_m = 0;  // mean |target − (−d)| over the vertices with a target
  double mean_target_m = 0;   // mean |error| after, over them
  double mean_all_m = 0;      // over all vertices
  double worst_m = 0;
};
RefineOutcome RefineDisplaced(float d) {
  RefineOutcome out;
  auto ctx = cl::Context::Create();
  EXPECT_OK(ctx.status());
  if (!ctx.ok()) return out;
  auto registry =
      cl::ProgramRegistry::Create(*ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(), EmbeddedKernels()});
  EXPECT_OK(registry.status());
  capture::StudioSimulatorOptions so;
  so.sensor.enabled = false;
  so.render_floor = false;
  auto subject = capture::MakeSubject("cesiumman", testing::SourceDir());
  EXPECT_OK(subject.status());
  if (!registry.ok() || !subject.ok()) return out;
  auto sim = capture::StudioSimulator::Create(capture::MakeStudio8Rig(capture::Studio8Size::kFull), std::move(*subject), so);
  EXPECT_OK(sim.status());
  if (!sim.ok()) return out;
  auto frame = (*sim)->Render(0);
  EXPECT_OK(frame.status());
  if (!frame.ok()) return out;
  fusion::DeviceViews views;
  EXPECT_OK(fusion::BuildViews(**registry, frame->frame_set, (*sim)->rig(), {}, &views));
  const TriangleMesh& truth = frame->ground_truth;
  TriangleMesh mesh = Displaced(truth, d);
  auto refiner = PhotometricRefiner::Create(**registry, {});
  EXPECT_OK(refiner.status());
  if (!refiner.ok()) return out;
  EXPECT_OK(refiner->Refine(views, (*sim)->rig(), &mesh));
  auto targets = refiner->DownloadTargets();
  EXPECT_OK(targets.status());
  if (!targets.ok()) return out;
  out.vertices = static_cast<int>(mesh.vertices.size());
  double sum_all = 0, sum_target = 0, target_error = 0;
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const double e = (mesh.vertices[i] - truth.vertices[i]).dot(truth.normals[i]);
    sum_all += std::abs(e);
    out.worst_m = std::max(out.worst_m, std::abs(e));
    if ((*targets)[i].s[1] > 0) {
      ++out.targets;
      sum_target += std::abs(e);
      target_error += std::abs((*targets)[i].s[0] + d);
    }
  }
  out.mean_all_m = sum_all / std::max(out.vertices, 1);
  out.mean_target_m = sum_target / std::max(out.targets, 1);
  out.target_error_m = target_error / std::max(out.targets, 1);
  std::printf("refine, surface displaced by %.1f mm: %d of %d vertices with a target (targets' mean |error| %.3f mm); "
              "|error| after: %.3f mm over them, %.3f mm over all, worst %.3f mm\n",
              1e3 * d, out.targets, out.vertices, 1e3 * out.target_error_m, 1e3 * out.mean_target_m,
              1e3 * out.mean_all_m, 1e3 * out.worst_m);
  return out;
}

// 3 mm off (a fused surface's texture edges are a millimetre or so off): it moves back towards the
// truth where the views see texture, the rest follows through the smoothing, and nothing ends
// further off than it started.
TEST(PhotometricRefineTest, MovesADisplacedSurfaceBack) {
  const float d = 0.003f;
  const RefineOutcome r = RefineDisplaced(d);
  EXPECT_GE(r.targets, r.vertices / 10);
  EXPECT_LE(r.target_error_m, 0.4 * d);
  EXPECT_LE(r.mean_target_m, 0.5 * d);
  EXPECT_LE(r.mean_all_m, 0.7 * d);
  EXPECT_LE(r.worst_m, d + 1e-5);
}

// On the exact surface the targets are not all zero: on this simulated take they lean inwards by
// about half a millimetre (measured: most within −1.5 … +0.5 mm, a tail to −5 mm; the same lean
// from ±3 mm and 1 mm off), mostly because the low-poly GT mesh is a cone of facets at each vertex
// (TargetsAreCentredWhereTheSurfaceIsPlanar), so the refinement costs this exact surface a few
// tenths of a millimetre. The bound states that cost; on reconstructed surfaces, about 1 mm off, it
// lowers the error (docs/benchmarks.md, "atlas").
TEST(PhotometricRefineTest, LeavesAnExactSurfaceWithinHalfAMillimetre) {
  const RefineOutcome r = RefineDisplaced(0.0f);
  EXPECT_GE(r.targets, r.vertices / 10);
  EXPECT_LE(r.mean_all_m, 0.5e-3);
  EXPECT_LE(r.worst_m, 2.5e-3);
}

// Why the exact GT surface gets inward targets: CesiumMan's mesh is low-poly (3 273 vertices), so
// at a vertex the surface is a cone of flat facets, which on a convex body lies below the
// tangent-plane patch (±2 mm along the smoothed normal's tangents) that the cost samples; the
// photo-consistent offset moves the patch onto the facets, inwards. Where the surface is planar
// around the vertex the targets are centred on zero. The GT mesh midpoint-subdivided twice (the
// same surface; 41 154 vertices), area-weighted normals; "planar": every adjacent face normal
// within 0.5° of the vertex normal (the vertices inside the original faces). Measured: planar
// median −0.05 mm (mean −0.24), the others −0.37 mm (−0.57).
TEST(PhotometricRefineTest, TargetsAreCentredWhereTheSurfaceIsPlanar) {
  ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
  ASSERT_OK_AND_ASSIGN(auto registry, cl::ProgramRegistry::Create(
                                          ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(), EmbeddedKernels()}));
  capture::StudioSimulatorOptions so;
  so.sensor.enabled = false;
  so.render_floor = false;
  ASSERT_OK_AND_ASSIGN(auto subject, capture::MakeSubject("cesiumman", testing::SourceDir()));
  ASSERT_OK_AND_ASSIGN(auto sim, capture::StudioSimulator::Create(capture::MakeStudio8Rig(capture::Studio8Size::kFull),
                                                                  std::move(subject), so));
  ASSERT_OK_AND_ASSIGN(auto frame, sim->Render(0));
  fusion::DeviceViews views;
  ASSERT_OK(fusion::BuildViews(*registry, frame.frame_set, sim->rig(), {}, &views));
  TriangleMesh mesh = SubdivideMidpoints(SubdivideMidpoints(frame.ground_truth));
  const size_t nv = mesh.vertices.size();
  mesh.normals = AreaWeightedNormals(mesh);
  // Planar: every adjacent face normal within 0.5° of the vertex normal.
  std::vector<bool> planar(nv, true), touched(nv, false);
  for (const Eigen::Vector3i& t : mesh.triangles) {
    const Eigen::Vector3f area_n = (mesh.vertices[t[1]] - mesh.vertices[t[0]]).cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
    if (area_n.squaredNorm() == 0) continue;
    for (int k = 0; k < 3; ++k) {
      touched[t[k]] = true;
      if (area_n.normalized().dot(mesh.normals[t[k]]) <= std::cos(0.5f * static_cast<float>(M_PI) / 180.0f))
        planar[t[k]] = false;
    }
  }
  for (size_t i = 0; i < nv; ++i) planar[i] = planar[i] && touched[i];
  ASSERT_OK_AND_ASSIGN(PhotometricRefiner refiner, PhotometricRefiner::Create(*registry, {}));
  ASSERT_OK(refiner.Refine(views, sim->rig(), &mesh));
  ASSERT_OK_AND_ASSIGN(std::vector<cl_float2> targets, refiner.DownloadTargets());
  std::vector<double> flat, other;
  for (size_t i = 0; i < nv; ++i)
    if (targets[i].s[1] > 0) (planar[i] ? flat : other).push_back(targets[i].s[0]);
  ASSERT_GE(flat.size(), 1000u);
  ASSERT_GE(other.size(), 1000u);
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  const double flat_median = median(flat), other_median = median(other);
  std::printf("targets: planar %zu, median %.3f mm; non-planar %zu, median %.3f mm\n", flat.size(), 1e3 * flat_median,
              other.size(), 1e3 * other_median);
  EXPECT_LE(std::abs(flat_median), 0.1e-3);
  EXPECT_LE(other_median, flat_median - 0.2e-3);  // the cone vertices' lean
}

TEST(RefineOptionsTest, BadValuesAreRefusedByName) {
  RefineOptions o;
  EXPECT_OK(o.Validate());
  o.steps = 0;
  EXPECT_THAT(o.Validate().message(), ::testing::HasSubstr("refine.steps"));
  o = {};
  o.min_views = 1;
  EXPECT_THAT(o.Validate().message(), ::testing::HasSubstr("refine.min_views"));
  o = {};
  o.range_m = std::nanf("");
  EXPECT_THAT(o.Validate().message(), ::testing::HasSubstr("refine.range_m"));
}

}  // namespace
}  // namespace holocap::atlas
