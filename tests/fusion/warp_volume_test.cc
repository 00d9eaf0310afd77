// fusion/kernels/warp_volume.cl against the double-precision references in
// tests/reference/warp_volume_reference.h, one kernel at a time on the same inputs, plus the end
// property: a key sphere moved by a warp built from per-node transforms comes out of the volume
// warp on the moved sphere, order-independently.
#include "fusion/warp_volume.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>

#include "capture/simulator/studio8_rig.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/extract_mesh.h"
#include "fusion/fusion_kernels.h"
#include "reference/analytic_tsdf.h"
#include "reference/tsdf_reference.h"
#include "reference/warp_volume_reference.h"
#include "support/test_env.h"

namespace holocap::fusion {
namespace {

using reference::RefView;

const Eigen::Vector3d kCentre(0.0, 1.0, 0.0);
constexpr double kRadius = 0.14;

// Points on a sphere (Fibonacci lattice), with outward normals.
std::vector<Eigen::Vector3d> FibonacciSphere(int n, const Eigen::Vector3d& c, double r) {
  std::vector<Eigen::Vector3d> out;
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < n; ++i) {
    const double y = 1.0 - 2.0 * (i + 0.5) / n;
    const double rr = std::sqrt(1.0 - y * y);
    out.push_back(c + r * Eigen::Vector3d(std::cos(golden * i) * rr, y, std::sin(golden * i) * rr));
  }
  return out;
}

struct Scene {
  DeformationGraph graph;
  WarpField warp;
  Transform motion = Transform::Identity();  // the rigid motion the warp realises (rigid scenes)
  std::vector<Eigen::Vector3d> vertices, normals;  // key "mesh": points on the key sphere
  std::vector<std::array<int32_t, 4>> vertex_nodes;
  std::vector<std::array<float, 4>> vertex_weights;
  std::vector<RefView> views;  // of the moved sphere
};

// A key sphere with ~120 nodes on it, skinned vertices, and a warp whose node transforms realise
// one rigid motion (so the warped key is exactly the moved sphere) plus, when `bend`, a smooth
// non-rigid displacement of up to 4 mm.
Scene MakeScene(bool bend) {
  Scene s;
  s.graph.skin_sigma_m = 0.016f;
  s.graph.node_spacing_m = 0.04f;
  std::vector<Eigen::Vector3d> nodes = FibonacciSphere(120, kCentre, kRadius);
  for (const auto& g : nodes) s.graph.node_positions.push_back(g.cast<float>());
  const Eigen::Matrix3d r = Eigen::AngleAxisd(0.12, Eigen::Vector3d(0.3, 1.0, 0.2).normalized()).toRotationMatrix();
  const Eigen::Vector3d c(0.015, -0.01, 0.02);
  s.motion.linear() = r;
  s.motion.translation() = c + kCentre - r * kCentre;  // rotation about the centre, then c
  s.warp = WarpField::Identity(static_cast<int>(nodes.size()));
  // Node transforms x → R x + T for every node: R_k = R, t_k = T + R g_k − g_k; global = identity.
  for (size_t k = 0; k < nodes.size(); ++k) {
    s.warp.node_rotations[k] = r.cast<float>();
    Eigen::Vector3d t = s.motion.translation() + r * nodes[k] - nodes[k];
    if (bend) t += 0.004 * Eigen::Vector3d(std::sin(9 * nodes[k].y()), std::cos(7 * nodes[k].x()), 0.5);
    s.warp.node_translations[k] = t.cast<float>();
  }
  s.vertices = FibonacciSphere(6000, kCentre, kRadius);
  for (const auto& v : s.vertices) {
    s.normals.push_back((v - kCentre).normalized());
    const reference::RefSkin sk = reference::SkinEuclidean(nodes, v, 3 * 0.016, 0.016);
    std::array<int32_t, 4> ids;
    std::array<float, 4> w;
    for (int k = 0; k < 4; ++k) ids[k] = sk.ids[k], w[k] = static_cast<float>(sk.w[k]);
    s.vertex_nodes.push_back(ids);
    s.vertex_weights.push_back(w);
  }
  const Eigen::Vector3d moved = s.motion * kCentre;
  for (int k = 0; k < 4; ++k) {
    const double a = 2 * M_PI * k / 4 + 0.3;
    const Eigen::Vector3d eye = moved + Eigen::Vector3d(1.1 * std::sin(a), 0.25 * (k % 2 ? 1 : -1), 1.1 * std::cos(a));
    const Eigen::Isometry3d pose(capture::LookAt(eye, moved).matrix());
    s.views.push_back(reference::RenderSphere(pose, 220, 220, 79.5, 59.5, 160, 120, moved, kRadius, 0x4080c0));
  }
  return s;
}

class WarpVolumeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  }
  const cl::Context& ctx() const { return registry_->context(); }

  // Key volume = the sampled key sphere; views uploaded; warp set; warped key vertices uploaded.
  void Prepare(const Scene& s, float color_max_weight = 128.0f) {
    ASSERT_OK_AND_ASSIGN(key_, TsdfVolume::Create(*registry_, {.color_max_weight = color_max_weight, .max_bricks = 4096}));
    ASSERT_OK_AND_ASSIGN(data_, TsdfVolume::Create(*registry_, {.max_bricks = 4096}));
    const double mu = key_->options().truncation_m;
    ASSERT_OK(key_->Upload(reference::SampleSdf(
        [](const Eigen::Vector3d& p) { return reference::SphereSdf(p, kCentre, kRadius); },
        [](const Eigen::Vector3d& p) { return Eigen::Vector3d(128 + 400 * (p.x()), 90, 60); },
        kCentre - Eigen::Vector3d::Constant(0.2), kCentre + Eigen::Vector3d::Constant(0.2), 0.005, mu)));
    ASSERT_OK_AND_ASSIGN(fusion_, WarpFusion::Create(*registry_, *key_, *data_, {}));
    ASSERT_OK(fusion_->SetKey(s.graph, *key_));
    ASSERT_OK(fusion_->SetWarp(s.graph, s.warp, {}));
    views_ = DeviceViews{};
    for (const RefView& v : s.views) {
      ASSERT_OK_AND_ASSIGN(DeviceView dv, reference::UploadView(ctx(), v));
      views_.views.push_back(std::move(dv));
    }
    // Host warp of the key vertices (the solver's warp_mesh is tested in solver_test).
    std::vector<cl::Float4> wv, wn;
    std::vector<cl_int4> vn;
    std::vector<cl::Float4> vw;
    warped_vertices_.clear();
    warped_normals_.clear();
    for (size_t i = 0; i < s.vertices.size(); ++i) {
      reference::RefSkin sk;
      for (int k = 0; k < 4; ++k) sk.ids[k] = s.vertex_nodes[i][k], sk.w[k] = s.vertex_weights[i][k];
      warped_vertices_.push_back(reference::WarpSkinned(s.graph, s.warp, sk, s.vertices[i]));
      warped_normals_.push_back(reference::RotateSkinned(s.warp, sk, s.normals[i]));
      const Eigen::Vector3f p = warped_vertices_.back().cast<float>(), n = warped_normals_.back().cast<float>();
      wv.push_back({p.x(), p.y(), p.z(), 1});
      wn.push_back({n.x(), n.y(), n.z(), 0});
      vn.push_back({{s.vertex_nodes[i][0], s.vertex_nodes[i][1], s.vertex_nodes[i][2], s.vertex_nodes[i][3]}});
      vw.push_back({s.vertex_weights[i][0], s.vertex_weights[i][1], s.vertex_weights[i][2], s.vertex_weights[i][3]});
    }
    ASSERT_OK_AND_ASSIGN(wv_, cl::Buffer<cl::Float4>::Create(ctx(), wv.size()));
    ASSERT_OK_AND_ASSIGN(wn_, cl::Buffer<cl::Float4>::Create(ctx(), wn.size()));
    ASSERT_OK_AND_ASSIGN(vn_, cl::Buffer<cl_int4>::Create(ctx(), vn.size()));
    ASSERT_OK_AND_ASSIGN(vw_, cl::Buffer<cl::Float4>::Create(ctx(), vw.size()));
    ASSERT_OK(wv_.Write(ctx(), std::span<const cl::Float4>(wv)));
    ASSERT_OK(wn_.Write(ctx(), std::span<const cl::Float4>(wn)));
    ASSERT_OK(vn_.Write(ctx(), std::span<const cl_int4>(vn)));
    ASSERT_OK(vw_.Write(ctx(), std::span<const cl::Float4>(vw)));
  }

  std::vector<Eigen::Vector3d> Nodes(const Scene& s) const {
    std::vector<Eigen::Vector3d> n;
    for (const auto& g : s.graph.node_positions) n.push_back(g.cast<double>());
    return n;
  }

  void KeyFusionMatchesReference(float color_max_weight);

  // FuseKey with no views: only the key voxels' warped positions are computed (the volume warp's
  // input), the key's TSDF is unchanged.
  void WarpKeyVoxelsWithoutViews(const Scene& s, WarpFusion* fusion, TsdfVolume* key) {
    const DeviceViews none;
    ASSERT_OK(fusion->SkinPixels(none, wv_, wn_, static_cast<int>(s.vertices.size()), vn_, vw_));
    ASSERT_OK(fusion->FuseKey(none, key, nullptr));
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
  std::optional<TsdfVolume> key_, data_;
  std::optional<WarpFusion> fusion_;
  DeviceViews views_;
  std::vector<Eigen::Vector3d> warped_vertices_, warped_normals_;
  cl::Buffer<cl::Float4> wv_, wn_, vw_;
  cl::Buffer<cl_int4> vn_;
};

TEST_F(WarpVolumeTest, VoxelSkinningAndWarpMatchReference) {
  const Scene s = MakeScene(/*bend=*/true);
  Prepare(s);
  ASSERT_OK(fusion_->SkinPixels(views_, wv_, wn_, static_cast<int>(s.vertices.size()), vn_, vw_));
  ASSERT_OK_AND_ASSIGN(HostBricks before, key_->Download());
  ASSERT_OK(fusion_->FuseKey(views_, &*key_, nullptr));
  ASSERT_OK_AND_ASSIGN(auto warped, fusion_->voxel_warped().Download(ctx()));
  ASSERT_OK_AND_ASSIGN(auto normals, fusion_->voxel_normals().Download(ctx()));
  ASSERT_OK_AND_ASSIGN(auto ids, fusion_->voxel_nodes().Download(ctx()));
  const std::vector<Eigen::Vector3d> nodes = Nodes(s);
  const double radius = 3 * 0.016 + WarpFusionOptions{}.skin_extra_radius_m;
  int compared = 0, ambiguous = 0, skinned = 0, normals_checked = 0;
  for (size_t b = 0; b < before.coords.size(); ++b)
    for (int lv = 0; lv < kBrickVoxels; ++lv) {
      const size_t i = b * kBrickVoxels + lv;
      const Eigen::Vector3i g = before.coords[b] * 8 + Eigen::Vector3i(lv & 7, (lv >> 3) & 7, lv >> 6);
      const Eigen::Vector3d x = (g.cast<double>() + Eigen::Vector3d::Constant(0.5)) * 0.005;
      const reference::RefSkin sk = reference::SkinEuclidean(nodes, x, radius, 0.016);
      if (sk.ambiguous) {
        ++ambiguous;
        continue;
      }
      ++compared;
      for (int k = 0; k < 4; ++k) ASSERT_EQ(ids[i].s[k], sk.ids[k]) << "voxel " << i << " slot " << k;
      if (sk.ids[0] < 0) {
        EXPECT_EQ(warped[i].w, 0.0f);
        continue;
      }
      ++skinned;
      const Eigen::Vector3d ref = reference::WarpSkinned(s.graph, s.warp, sk, x);
      ASSERT_LT((Eigen::Vector3d(warped[i].x, warped[i].y, warped[i].z) - ref).norm(), 2e-6) << "voxel " << i;
      if (normals[i].w != 0.0f && before.voxels[i].weight > 0 && std::abs(before.voxels[i].tsdf) < 0.5) {
        // Voxels well inside the band (no clamped neighbour): the TSDF gradient of the sampled
        // sphere is radial, so the warped normal is the warp's rotation of the radial direction.
        const Eigen::Vector3d radial = reference::RotateSkinned(s.warp, sk, (x - kCentre).normalized());
        EXPECT_GT(Eigen::Vector3d(normals[i].x, normals[i].y, normals[i].z).dot(radial), 0.995) << "voxel " << i;
        ++normals_checked;
      }
    }
  EXPECT_GT(skinned, 20000);
  EXPECT_GT(normals_checked, 5000);
  EXPECT_LT(ambiguous, compared / 100);
}

TEST_F(WarpVolumeTest, VertexResidualsMatchReference) {
  Scene s = MakeScene(/*bend=*/true);
  Prepare(s);
  ASSERT_OK_AND_ASSIGN(std::vector<float> r,
                       fusion_->VertexResiduals(views_, wv_, wn_, static_cast<int>(s.vertices.size())));
  const WarpFusionOptions o;
  int compared = 0, seen = 0, ambiguous = 0;
  for (size_t i = 0; i < s.vertices.size(); ++i) {
    bool amb = false;
    const double ref = reference::VertexResidual(s.views, warped_vertices_[i], warped_normals_[i], o.residual_mu_m,
                                                 o.residual_normal_min, &amb);
    if (amb) {
      ++ambiguous;
      continue;
    }
    ++compared;
    ASSERT_NEAR(r[i], ref, 1e-4) << "vertex " << i;
    if (ref <= 1.0) ++seen;
  }
  EXPECT_GT(seen, 3000);  // four views see most of the sphere
  EXPECT_LT(ambiguous, compared / 50);
}

TEST_F(WarpVolumeTest, PixelSkinningMatchesReference) {
  Scene s = MakeScene(/*bend=*/false);
  Prepare(s);
  ASSERT_OK(fusion_->SkinPixels(views_, wv_, wn_, static_cast<int>(s.vertices.size()), vn_, vw_));
  std::vector<Eigen::Vector3d> warped_nodes;
  for (int k = 0; k < s.graph.num_nodes(); ++k)
    warped_nodes.push_back(s.warp.global * (s.graph.node_positions[k] + s.warp.node_translations[k]).cast<double>());
  const WarpFusionOptions o;
  for (size_t v = 0; v < s.views.size(); ++v) {
    ASSERT_OK_AND_ASSIGN(auto ids, fusion_->DownloadPixelNodes(static_cast<int>(v)));
    ASSERT_OK_AND_ASSIGN(auto ws, fusion_->DownloadPixelWeights(static_cast<int>(v)));
    const auto ref = reference::SkinPixels(s.views[v], warped_vertices_, warped_normals_, s.vertex_nodes,
                                           s.vertex_weights, warped_nodes, o.splat_px, o.association_m,
                                           3 * 0.016 + o.skin_extra_radius_m, 0.016);
    int compared = 0, ambiguous = 0, skinned = 0;
    for (size_t p = 0; p < ref.size(); ++p) {
      if (!(s.views[v].depth[p] > 0)) continue;
      if (ref[p].ambiguous) {
        ++ambiguous;
        continue;
      }
      ++compared;
      for (int k = 0; k < 4; ++k) {
        ASSERT_EQ(ids[p].s[k], ref[p].ids[k]) << "view " << v << " pixel " << p << " slot " << k;
        const float w = k == 0 ? ws[p].x : k == 1 ? ws[p].y : k == 2 ? ws[p].z : ws[p].w;
        ASSERT_NEAR(w, ref[p].w[k], 1e-5) << "view " << v << " pixel " << p;
      }
      if (ref[p].ids[0] >= 0) ++skinned;
    }
    EXPECT_GT(skinned, 2000) << "view " << v;
    EXPECT_LT(ambiguous, compared / 5) << "view " << v;
  }
}

TEST_F(WarpVolumeTest, KeyFusionMatchesReference) { KeyFusionMatchesReference(128.0f); }

// A colour cap below the observations' weights: the key's colour follows the views.
TEST_F(WarpVolumeTest, KeyFusionWithCappedColourWeightMatchesReference) { KeyFusionMatchesReference(0.3f); }

void WarpVolumeTest::KeyFusionMatchesReference(float color_max_weight) {
  Scene s = MakeScene(/*bend=*/true);
  Prepare(s, color_max_weight);
  ASSERT_OK(fusion_->SkinPixels(views_, wv_, wn_, static_cast<int>(s.vertices.size()), vn_, vw_));
  ASSERT_OK_AND_ASSIGN(HostBricks before, key_->Download());
  ASSERT_OK(fusion_->FuseKey(views_, &*key_, nullptr));
  ASSERT_OK_AND_ASSIGN(HostBricks after, key_->Download());
  ASSERT_OK_AND_ASSIGN(auto warped, fusion_->voxel_warped().Download(ctx()));
  ASSERT_OK_AND_ASSIGN(auto normals, fusion_->voxel_normals().Download(ctx()));
  ASSERT_OK_AND_ASSIGN(auto vnodes, fusion_->voxel_nodes().Download(ctx()));
  ASSERT_OK_AND_ASSIGN(auto vweights, fusion_->voxel_weights().Download(ctx()));
  std::vector<Voxel> ref = before.voxels;
  std::vector<char> ambiguous(ref.size(), 0);
  reference::FuseRules rules;
  rules.color_max_weight = color_max_weight;
  for (size_t v = 0; v < s.views.size(); ++v) {
    ASSERT_OK_AND_ASSIGN(auto pn, fusion_->DownloadPixelNodes(static_cast<int>(v)));
    ASSERT_OK_AND_ASSIGN(auto pw, fusion_->DownloadPixelWeights(static_cast<int>(v)));
    reference::FuseKeyView(warped, normals, vnodes, vweights, s.views[v], pn, pw, rules, &ref, &ambiguous);
  }
  int compared = 0, changed = 0, amb = 0, recoloured = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    if (ambiguous[i]) {
      ++amb;
      continue;
    }
    ++compared;
    ASSERT_NEAR(after.voxels[i].weight, ref[i].weight, 1e-4 * std::max(1.0f, ref[i].weight)) << "voxel " << i;
    ASSERT_NEAR(after.voxels[i].tsdf, ref[i].tsdf, 1e-4) << "voxel " << i;
    ASSERT_EQ(after.voxels[i].color >> 24, ref[i].color >> 24) << "voxel " << i << ": colour presence";
    for (int k = 0; k < 3; ++k)
      ASSERT_NEAR(static_cast<int>((after.voxels[i].color >> (8 * k)) & 255u),
                  static_cast<int>((ref[i].color >> (8 * k)) & 255u), 2)
          << "voxel " << i << " colour channel " << k;
    if (ref[i].weight != before.voxels[i].weight) ++changed;
    recoloured += ref[i].color != before.voxels[i].color;
  }
  EXPECT_GT(changed, 10000);
  EXPECT_GT(recoloured, 5000);
  EXPECT_LT(amb, compared / 50);
}

TEST_F(WarpVolumeTest, VolumeWarpMatchesReferenceAndLandsOnTheMovedSphere) {
  Scene s = MakeScene(/*bend=*/false);
  Prepare(s);
  // No views: FuseKey only warps the key voxels, so the data volume must be the exactly sampled
  // sphere moved (projective fusion of coarse views would change the key; that is tested above).
  WarpKeyVoxelsWithoutViews(s, &*fusion_, &*key_);
  ASSERT_OK_AND_ASSIGN(HostBricks key, key_->Download());
  ASSERT_OK_AND_ASSIGN(auto warped, fusion_->voxel_warped().Download(ctx()));
  WarpFusionReport report;
  ASSERT_OK(fusion_->WarpToData(*key_, &*data_, &report));
  EXPECT_GT(report.warped_cubes, 10000);
  EXPECT_EQ(report.data_dropped, 0);
  ASSERT_OK_AND_ASSIGN(HostBricks data, data_->Download());

  // Voxel by voxel against the reference rasteriser.
  const WarpFusionOptions o;
  const auto ref = reference::WarpCubes(key, warped, 0.005, o.edge_min, o.edge_max, o.warped_weight_scale, 128.0);
  std::map<Eigen::Vector3i, const Voxel*, reference::Vec3iLess> device;
  for (size_t b = 0; b < data.coords.size(); ++b)
    for (int lv = 0; lv < kBrickVoxels; ++lv) {
      const Voxel& vx = data.voxels[b * kBrickVoxels + lv];
      if (vx.weight > 0) device[data.coords[b] * 8 + Eigen::Vector3i(lv & 7, (lv >> 3) & 7, lv >> 6)] = &vx;
    }
  int compared = 0, ambiguous = 0;
  for (const auto& [j, r] : ref) {
    if (r.ambiguous) {
      ++ambiguous;
      continue;
    }
    auto it = device.find(j);
    ASSERT_TRUE(it != device.end()) << "lattice point " << j.transpose() << " missing on the device";
    ASSERT_NEAR(it->second->tsdf, r.tsdf, 2e-4) << j.transpose();
    ASSERT_NEAR(it->second->weight, r.weight, 1e-3 * std::max(1.0, r.weight)) << j.transpose();
    ++compared;
  }
  int extra = 0;
  for (const auto& [j, vx] : device)
    if (ref.find(j) == ref.end()) ++extra;
  EXPECT_GT(compared, 50000);
  EXPECT_LT(ambiguous, compared / 20);
  EXPECT_EQ(extra, 0);

  // The mesh of the data volume lies on the moved sphere.
  ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ExtractMesh(*registry_, *data_, {}));
  ASSERT_GT(mesh.vertices.size(), 5000u);
  const Eigen::Vector3d moved = s.motion * kCentre;
  double sum = 0, worst = 0;
  int over1 = 0;
  for (const auto& v : mesh.vertices) {
    const double e = std::abs((v.cast<double>() - moved).norm() - kRadius);
    sum += e;
    worst = std::max(worst, e);
    if (e > 0.001) ++over1;
  }
  std::printf("volume warp of the sampled sphere: %zu mesh vertices, mean %.3f mm, max %.3f mm, %d over 1 mm\n",
              mesh.vertices.size(), 1e3 * sum / mesh.vertices.size(), 1e3 * worst, over1);
  EXPECT_LT(sum / mesh.vertices.size(), 0.0002);
  EXPECT_LT(worst, 0.0005);

  // Order independence: a second warp of the same key gives bit-identical voxels.
  ASSERT_OK(data_->Clear());
  ASSERT_OK(fusion_->WarpToData(*key_, &*data_, nullptr));
  ASSERT_OK_AND_ASSIGN(HostBricks again, data_->Download());
  ASSERT_EQ(again.coords.size(), data.coords.size());
  std::map<Eigen::Vector3i, size_t, reference::Vec3iLess> slot;
  for (size_t b = 0; b < again.coords.size(); ++b) slot[again.coords[b]] = b;
  for (size_t b = 0; b < data.coords.size(); ++b) {
    const size_t a = slot.at(data.coords[b]);
    for (int lv = 0; lv < kBrickVoxels; ++lv) {
      const Voxel& x = data.voxels[b * kBrickVoxels + lv];
      const Voxel& y = again.voxels[a * kBrickVoxels + lv];
      ASSERT_EQ(x.tsdf, y.tsdf);
      ASSERT_EQ(x.weight, y.weight);
    }
  }
}

// The key's bricks in another pool-slot order (on the device, atomic allocation hands slots out in
// whatever order the work-items ran) give the same data volume, voxel for voxel: which data bricks
// exist, which cube wins each lattice point and what it writes. This sphere has no exact |tsdf| tie
// between cubes that write different values (a pool-index tie-break passes it too); such a tie
// showed once in the 60-frame demo take (one vertex normal 1 ulp apart between two runs), and the
// coordinate tie-break removed it (docs/benchmarks.md, "fusion").
TEST_F(WarpVolumeTest, VolumeWarpDoesNotDependOnTheKeysPoolSlotOrder) {
  Scene s = MakeScene(/*bend=*/false);
  Prepare(s);
  WarpKeyVoxelsWithoutViews(s, &*fusion_, &*key_);
  ASSERT_OK_AND_ASSIGN(HostBricks key, key_->Download());
  // The same key, its bricks uploaded in reverse order into a second volume with its own fusion.
  HostBricks reversed;
  for (size_t i = key.coords.size(); i-- > 0;) {
    reversed.coords.push_back(key.coords[i]);
    reversed.voxels.insert(reversed.voxels.end(), key.voxels.begin() + i * kBrickVoxels,
                           key.voxels.begin() + (i + 1) * kBrickVoxels);
  }
  ASSERT_OK_AND_ASSIGN(TsdfVolume key2, TsdfVolume::Create(*registry_, key_->options()));
  ASSERT_OK_AND_ASSIGN(TsdfVolume data2, TsdfVolume::Create(*registry_, data_->options()));
  ASSERT_OK(key2.Upload(reversed));
  ASSERT_OK_AND_ASSIGN(HostBricks key2_back, key2.Download());
  ASSERT_NE(key2_back.coords, key.coords) << "the two keys must differ in slot order for this test to mean anything";
  ASSERT_OK_AND_ASSIGN(WarpFusion fusion2, WarpFusion::Create(*registry_, key2, data2, {}));
  ASSERT_OK(fusion2.SetKey(s.graph, key2));
  ASSERT_OK(fusion2.SetWarp(s.graph, s.warp, {}));
  WarpKeyVoxelsWithoutViews(s, &fusion2, &key2);

  ASSERT_OK(fusion_->WarpToData(*key_, &*data_, nullptr));
  ASSERT_OK(fusion2.WarpToData(key2, &data2, nullptr));
  ASSERT_OK_AND_ASSIGN(HostBricks a, data_->Download());
  ASSERT_OK_AND_ASSIGN(HostBricks b, data2.Download());
  ASSERT_EQ(a.coords.size(), b.coords.size());
  std::map<Eigen::Vector3i, size_t, reference::Vec3iLess> slot;
  for (size_t i = 0; i < b.coords.size(); ++i) slot[b.coords[i]] = i;
  int written = 0;
  for (size_t i = 0; i < a.coords.size(); ++i) {
    const auto it = slot.find(a.coords[i]);
    ASSERT_TRUE(it != slot.end()) << "data brick " << a.coords[i].transpose() << " only in the first volume";
    for (int lv = 0; lv < kBrickVoxels; ++lv) {
      const Voxel& x = a.voxels[i * kBrickVoxels + lv];
      const Voxel& y = b.voxels[it->second * kBrickVoxels + lv];
      ASSERT_EQ(x.tsdf, y.tsdf) << a.coords[i].transpose() << " voxel " << lv;
      ASSERT_EQ(x.weight, y.weight) << a.coords[i].transpose() << " voxel " << lv;
      ASSERT_EQ(x.color, y.color) << a.coords[i].transpose() << " voxel " << lv;
      written += x.weight > 0;
    }
  }
  EXPECT_GT(written, 50000);
}

TEST_F(WarpVolumeTest, OptionsAreValidated) {
  WarpFusionOptions o;
  o.same_surface_min = 1.5f;
  EXPECT_EQ(o.Validate().code(), StatusCode::kInvalidArgument);
  o = {};
  o.edge_max = 0.5f;
  EXPECT_EQ(o.Validate().code(), StatusCode::kInvalidArgument);
  EXPECT_OK(WarpFusionOptions{}.Validate());
}

}  // namespace
}  // namespace holocap::fusion
