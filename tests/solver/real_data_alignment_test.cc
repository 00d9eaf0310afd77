// The non-rigid solve on real RGB-D: DeepDeform train/seq258 (Bozic et al. 2020; a person pulling
// a T-shirt in front of a wall, a consumer depth sensor, ../shared/data/deepdeform-samples), frame
// 0 → frame 110, where the shirt moves up to 28 cm. The key surface is frame 0's depth inside the
// shirt mask, meshed on the pixel grid; the data is frame 110's whole depth image (the person, the
// wall), one view. A sparse regular subset of the annotated scene flow gives the correspondences;
// every other annotated pixel is held out and scores the warp against its annotated 3D motion
// (the end-point error, EPE, of DeepDeform's benchmark). So the ED graph, the skinning and the
// data term are checked against an independent reference on real sensor noise, holes and
// occlusion, which the simulated takes do not have.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "calib/rig.h"
#include "capture/frame.h"
#include "core/camera_model.h"
#include "core/mesh.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"
#include "fusion/warp_field.h"
#include "solver/align_non_rigid.h"
#include "solver/build_graph.h"
#include "solver/heat_skinning.h"
#include "solver/non_rigid_matching.h"
#include "solver/solver_kernels.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

constexpr int kStride = 2;  // key vertices on every 2nd pixel in x and y (~13 k on the shirt)

struct Take {
  Eigen::Matrix3d k = Eigen::Matrix3d::Identity();
  int width = 0, height = 0;
  cv::Mat depth0, depth110, mask0;  // CV_16U, millimetres; mask 0 / 65535
  std::vector<float> scene_flow;    // [3][h][w], metres; -inf where not annotated
};

// DeepDeform's .sflow: uint32 width, height, channels, then float32 [channel][height][width].
bool ReadFlow(const std::filesystem::path& path, int channels, Take* take) {
  std::ifstream f(path, std::ios::binary);
  uint32_t h[3] = {0, 0, 0};
  f.read(reinterpret_cast<char*>(h), sizeof(h));
  if (!f || static_cast<int>(h[0]) != take->width || static_cast<int>(h[1]) != take->height ||
      static_cast<int>(h[2]) != channels)
    return false;
  take->scene_flow.resize(static_cast<size_t>(h[0]) * h[1] * h[2]);
  f.read(reinterpret_cast<char*>(take->scene_flow.data()),
         static_cast<std::streamsize>(take->scene_flow.size() * sizeof(float)));
  return static_cast<bool>(f);
}

void LoadTake(Take* take) {
  const std::filesystem::path dir = testing::SharedDataDir() / "deepdeform-samples/train/seq258";
  std::ifstream f(dir / "intrinsics.txt");
  double m[16];
  for (double& x : m) f >> x;
  ASSERT_TRUE(f) << dir / "intrinsics.txt";
  take->k << m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10];
  take->depth0 = cv::imread((dir / "depth/000000.png").string(), cv::IMREAD_UNCHANGED);
  take->depth110 = cv::imread((dir / "depth/000110.png").string(), cv::IMREAD_UNCHANGED);
  take->mask0 = cv::imread((dir / "mask/000000_shirt.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(take->depth0.type(), CV_16U);
  ASSERT_EQ(take->depth110.type(), CV_16U);
  ASSERT_EQ(take->mask0.size(), take->depth0.size());
  take->width = take->depth0.cols;
  take->height = take->depth0.rows;
  ASSERT_TRUE(ReadFlow(dir / "scene_flow/shirt_000000_000110.sflow", 3, take));
}

Eigen::Vector3f BackProject(const Eigen::Matrix3d& k, int x, int y, double z_m) {
  return Eigen::Vector3f(static_cast<float>((x - k(0, 2)) * z_m / k(0, 0)),
                         static_cast<float>((y - k(1, 2)) * z_m / k(1, 1)), static_cast<float>(z_m));
}

// Frame 0's shirt as a grid mesh: a vertex at every kStride-th masked pixel with depth, two
// triangles per grid cell whose four corners exist and differ in depth by under 2 cm; area-weighted
// normals, turned toward the camera. *pixel_vertex maps a pixel to its vertex (−1: none).
TriangleMesh ShirtMesh(const Take& t, std::vector<int>* pixel_vertex) {
  TriangleMesh mesh;
  pixel_vertex->assign(static_cast<size_t>(t.width) * t.height, -1);
  auto at = [&](int x, int y) -> int& { return (*pixel_vertex)[static_cast<size_t>(y) * t.width + x]; };
  for (int y = 0; y < t.height; y += kStride)
    for (int x = 0; x < t.width; x += kStride) {
      const uint16_t d = t.depth0.at<uint16_t>(y, x);
      if (d == 0 || t.mask0.at<uint16_t>(y, x) == 0) continue;
      at(x, y) = static_cast<int>(mesh.vertices.size());
      mesh.vertices.push_back(BackProject(t.k, x, y, 1e-3 * d));
    }
  for (int y = 0; y + kStride < t.height; y += kStride)
    for (int x = 0; x + kStride < t.width; x += kStride) {
      const int a = at(x, y), b = at(x + kStride, y), c = at(x, y + kStride), d = at(x + kStride, y + kStride);
      if (a < 0 || b < 0 || c < 0 || d < 0) continue;
      float lo = mesh.vertices[a].z(), hi = lo;
      for (int v : {b, c, d}) lo = std::min(lo, mesh.vertices[v].z()), hi = std::max(hi, mesh.vertices[v].z());
      if (hi - lo > 0.02f) continue;
      mesh.triangles.emplace_back(a, c, b);
      mesh.triangles.emplace_back(b, c, d);
    }
  mesh.normals.assign(mesh.vertices.size(), Eigen::Vector3f::Zero());
  for (const auto& tri : mesh.triangles) {
    const Eigen::Vector3f n = (mesh.vertices[tri[1]] - mesh.vertices[tri[0]]).cross(mesh.vertices[tri[2]] - mesh.vertices[tri[0]]);
    for (int i = 0; i < 3; ++i) mesh.normals[tri[i]] += n;
  }
  for (size_t v = 0; v < mesh.vertices.size(); ++v) {
    Eigen::Vector3f& n = mesh.normals[v];
    n = n.norm() > 0 ? n.normalized() : Eigen::Vector3f(-mesh.vertices[v].normalized());
    if (n.dot(mesh.vertices[v]) > 0) n = -n;
  }
  return mesh;
}

// A fixed set of pairs as a CorrespondenceSource (the annotation's subset).
class FixedSource final : public CorrespondenceSource {
 public:
  explicit FixedSource(Correspondences pairs) : pairs_(std::move(pairs)) {}
  std::string_view name() const override { return "fixed"; }
  Status Find(const CorrespondenceQuery& query, Correspondences* out) const override {
    HOLOCAP_RETURN_IF_ERROR(CheckCorrespondenceQuery(query, out));
    *out = pairs_;
    return OkStatus();
  }

 private:
  Correspondences pairs_;
};

struct Epe {
  double median_mm = 0, mean_mm = 0, within_2cm = 0, within_5cm = 0;
  int count = 0;
};

class RealDataAlignmentTest : public ::testing::Test {
 protected:
  void SetUp() override {
    LoadTake(&take_);
    if (HasFatalFailure()) return;
    key_ = ShirtMesh(take_, &pixel_vertex_);
    ASSERT_GT(key_.vertices.size(), 5000u);
    // Annotated key vertices: every 16th pixel in x and y carries a pair (pairs_; every 32nd and
    // 64th also pairs32_ and pairs64_), every other one is held out and scores the warps.
    const size_t plane = static_cast<size_t>(take_.width) * take_.height;
    for (int y = 0; y < take_.height; y += kStride)
      for (int x = 0; x < take_.width; x += kStride) {
        const int v = pixel_vertex_[static_cast<size_t>(y) * take_.width + x];
        const size_t at = static_cast<size_t>(y) * take_.width + x;
        const Eigen::Vector3f flow(take_.scene_flow[at], take_.scene_flow[plane + at], take_.scene_flow[2 * plane + at]);
        if (v < 0 || !flow.allFinite()) continue;
        const Eigen::Vector3f truth = key_.vertices[v] + flow;
        if (x % kPairStep == 0 && y % kPairStep == 0) {
          pairs_.push_back({v, truth, 1.0f});
          if (x % (2 * kPairStep) == 0 && y % (2 * kPairStep) == 0) pairs32_.push_back({v, truth, 1.0f});
          if (x % (4 * kPairStep) == 0 && y % (4 * kPairStep) == 0) pairs64_.push_back({v, truth, 1.0f});
        } else {
          held_out_.push_back({v, truth, 1.0f});
        }
      }
    ASSERT_OK_AND_ASSIGN(graph_, BuildDeformationGraph(key_, {}));
    ASSERT_OK(ComputeHeatSkinning(key_, {}, &graph_));

    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                       fusion::EmbeddedKernels(), EmbeddedKernels()}));
    calib::Sensor sensor;
    sensor.id = "structure";
    sensor.depth = CameraModel::Pinhole(take_.width, take_.height, take_.k(0, 0), take_.k(1, 1), take_.k(0, 2),
                                        take_.k(1, 2));
    sensor.color = sensor.depth;
    sensor.depth_unit_m = 1e-3;
    sensor.min_depth_m = 0.3;
    sensor.max_depth_m = 5.0;
    rig_.sensors.push_back(sensor);
    capture::Frame frame;
    frame.depth.unit_m = 1e-3;
    frame.depth.counts = Image<uint16_t>(take_.width, take_.height);
    for (int y = 0; y < take_.height; ++y)
      for (int x = 0; x < take_.width; ++x) frame.depth.counts.at(x, y) = take_.depth110.at<uint16_t>(y, x);
    capture::FrameSet set;
    set.index = 110;
    set.frames.push_back(std::move(frame));
    ASSERT_OK(fusion::BuildViews(*registry_, set, rig_, {}, &views_));
  }

  Epe Score(const fusion::WarpField& warp) const {
    std::vector<double> e;
    for (const Correspondence& h : held_out_) {
      const int v = h.vertex;
      const Eigen::Vector3f p = fusion::WarpPoint(graph_, warp, graph_.vertex_nodes[v], graph_.vertex_weights[v], key_.vertices[v]);
      e.push_back(1e3 * (p - h.target).norm());
    }
    Epe r;
    r.count = static_cast<int>(e.size());
    for (double x : e) r.mean_mm += x, r.within_2cm += x < 20, r.within_5cm += x < 50;
    r.mean_mm /= e.size();
    r.within_2cm /= e.size();
    r.within_5cm /= e.size();
    std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
    r.median_mm = e[e.size() / 2];
    return r;
  }

  Epe Solve(const char* name, const Correspondences& pairs, float data_weight, SolveReport* report,
            fusion::WarpField* out = nullptr, const fusion::WarpField* start = nullptr,
            NonRigidBackend backend = NonRigidBackend::kDevicePcg) {
    NonRigidOptions options;
    options.backend = backend;
    options.data_weight = data_weight;
    options.max_iterations = 20;
    fusion::WarpField warp = start ? *start : fusion::WarpField::Identity(graph_.num_nodes());
    EXPECT_OK(AlignNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, pairs, options, &warp, report));
    const Epe e = Score(warp);
    std::printf("%-24s EPE median %6.1f mm, mean %6.1f mm, within 2 cm %5.1f %%, 5 cm %5.1f %% (%d held out; %d LM "
                "iterations, %d data residuals, %s)\n",
                name, e.median_mm, e.mean_mm, 100 * e.within_2cm, 100 * e.within_5cm, e.count, report->iterations,
                report->final.data_residuals, report->failure.empty() ? "ok" : report->failure.c_str());
    if (out != nullptr) *out = warp;
    return e;
  }

  static constexpr int kPairStep = 16;
  Take take_;
  TriangleMesh key_;
  std::vector<int> pixel_vertex_;
  Correspondences pairs_, pairs32_, pairs64_, held_out_;
  fusion::DeformationGraph graph_;
  std::unique_ptr<cl::ProgramRegistry> registry_;
  calib::Rig rig_;
  fusion::DeviceViews views_;
};

// AlignNonRigid, the building block: 200 pairs (every 16th annotated pixel in x and y) with ARAP
// alone interpolate the motion (identity: 240 mm median EPE, pairs alone 8.9 mm measured), and the
// point-to-plane data term, solved on from there, lowers it further on real depth (5.1 mm).
TEST_F(RealDataAlignmentTest, SparsePairsThenTheDataTermRecoverTheHeldOutMotion) {
  std::printf("key: %zu vertices, %zu triangles, %d nodes; pairs %zu / %zu / %zu, %zu held out\n", key_.vertices.size(),
              key_.triangles.size(), graph_.num_nodes(), pairs_.size(), pairs32_.size(), pairs64_.size(),
              held_out_.size());
  ASSERT_GT(graph_.num_nodes(), 100);
  ASSERT_GT(pairs_.size(), 150u);
  ASSERT_GT(held_out_.size(), 10000u);
  const Epe identity = Score(fusion::WarpField::Identity(graph_.num_nodes()));
  std::printf("%-24s EPE median %6.1f mm, mean %6.1f mm\n", "identity", identity.median_mm, identity.mean_mm);
  EXPECT_GT(identity.median_mm, 150.0);  // the shirt really moves far

  SolveReport r_pairs, r_data;
  fusion::WarpField w_pairs;
  const Epe pairs_only = Solve("pairs and ARAP", pairs_, 0.0f, &r_pairs, &w_pairs);
  const Epe with_data = Solve("then + data term", pairs_, NonRigidOptions{}.data_weight, &r_data, nullptr, &w_pairs);
  EXPECT_TRUE(r_pairs.failure.empty() && r_data.failure.empty());
  EXPECT_LT(pairs_only.median_mm, 15.0);
  EXPECT_GT(pairs_only.within_5cm, 0.97);
  EXPECT_GT(r_data.final.data_residuals, 5000);
  EXPECT_LT(with_data.median_mm, 0.8 * pairs_only.median_mm);
  EXPECT_LT(with_data.mean_mm, pairs_only.mean_mm);

  // The host backend (CHOLMOD) on the same real problem lands alike.
  SolveReport h_pairs, h_data;
  fusion::WarpField hw_pairs;
  const Epe host_pairs = Solve("host: pairs and ARAP", pairs_, 0.0f, &h_pairs, &hw_pairs, nullptr,
                               NonRigidBackend::kHostCholmod);
  const Epe host_data = Solve("host: then + data term", pairs_, NonRigidOptions{}.data_weight, &h_data, nullptr,
                              &hw_pairs, NonRigidBackend::kHostCholmod);
  EXPECT_NEAR(host_pairs.median_mm, pairs_only.median_mm, 0.5);
  EXPECT_NEAR(host_data.median_mm, with_data.median_mm, 0.5);
}

// TrackNonRigid with the retry on a poor fit (recovery_min_fit, as holocap align runs it), the pairs
// as the source. A forward pass whose data term is associated at the start (24 cm from the data)
// holds the shirt in the wrong basin against the pairs; the correspondence-first retry (step 2b,
// recovery_schedule.pairs) reaches the pairs' basin first, and the data fit keeps it. Measured:
// 200 / 48 / 12 pairs give 3.7 / 29.2 / 114.7 mm median EPE without it and 3.7 / 4.3 / 5.6 mm with
// 4 iterations, align's setting (with 200 the plain retry fits as well and is kept; 2 iterations
// leave 12 pairs at 37.9 mm).
TEST_F(RealDataAlignmentTest, CorrespondenceFirstRetryTracksTheShirtFromFewPairs) {
  for (const Correspondences* pairs : {&pairs_, &pairs32_, &pairs64_}) {
    Epe e[2];
    for (int pairs_first : {0, 4}) {
      FixedSource source(*pairs);
      MatchingOptions options;
      options.recovery_min_fit = 0.975f;  // below it the retry runs (the fit here is ~0.17: the
                                          // data holds the person and the wall, the key only the shirt)
      options.recovery_schedule.pairs = pairs_first;
      fusion::WarpField warp = fusion::WarpField::Identity(graph_.num_nodes());
      MatchingReport report;
      ASSERT_OK(TrackNonRigid(*registry_, key_.vertices, key_.normals, graph_, views_, &source, options, &warp, &report));
      EXPECT_TRUE(report.failure.empty()) << report.failure;
      EXPECT_TRUE(report.recovery_tried);
      e[pairs_first > 0] = Score(warp);
      std::printf("%3zu pairs, pairs first %2d: EPE median %6.1f mm, mean %6.1f mm, within 2 cm %5.1f %%, 5 cm %5.1f %% "
                  "(fit %.3f, retry kept %d, pairs first kept %d, %d LM iterations, pass 2b %d)\n",
                  pairs->size(), pairs_first, e[pairs_first > 0].median_mm, e[pairs_first > 0].mean_mm,
                  100 * e[pairs_first > 0].within_2cm, 100 * e[pairs_first > 0].within_5cm, report.fit(),
                  report.recovered, report.recovery_pairs_first, report.iterations, report.pairs.iterations);
      if (report.recovery_pairs_first) {
        EXPECT_GT(report.pairs.iterations, 0);
      }
      // Few pairs: only the correspondence-first retry leaves the wrong basin, and the fit picks it.
      if (pairs_first > 0 && pairs->size() < 100) {
        EXPECT_TRUE(report.recovery_pairs_first) << pairs->size() << " pairs";
      }
    }
    EXPECT_LT(e[1].median_mm, 8.0) << pairs->size() << " pairs";
    EXPECT_GT(e[1].within_2cm, 0.75) << pairs->size() << " pairs";
    EXPECT_GT(e[1].within_5cm, 0.97) << pairs->size() << " pairs";
    EXPECT_LE(e[1].median_mm, e[0].median_mm + 0.5) << pairs->size() << " pairs";
  }
}

}  // namespace
}  // namespace holocap::solver
