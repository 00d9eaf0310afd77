// End to end: `holocap simulate` renders a short CesiumMan take on the small 8-bar studio and
// `holocap reconstruct` must produce one accurate mesh per frame with a valid manifest and report;
// damaged frames (a deleted depth image, a truncated PNG, a frame whose views are all empty) are
// skipped and reported while the run goes on; Ctrl-C stops cleanly with a valid output.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fcntl.h>
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <numeric>
#include <thread>

#include "capture/image_io.h"
#include "capture/sequence.h"
#include "core/mesh_manifest.h"
#include "core/ply_io.h"
#include "core/surface_metrics.h"
#include "core/part_metrics.h"
#include "core/config.h"
#include "core/winding_number.h"
#include "server/pipeline.h"
#include "support/test_env.h"

namespace holocap {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

int Holocap(const std::string& args, std::string* err = nullptr) {
  const testing::CommandRun r = testing::RunHolocap(args);
  if (err) *err = r.err;
  return r.exit_code;
}

std::string SmallRig() { return (testing::SourceDir() / "configs/rig/studio8-small.yaml").string(); }

nlohmann::json ReadJson(const fs::path& p) { return nlohmann::json::parse(testing::ReadFile(p)); }

// Every frame in the manifest names a readable mesh.
void ExpectValidOutput(const fs::path& out, size_t* frames) {
  ASSERT_OK_AND_ASSIGN(MeshManifest m, ReadMeshManifest((out / "manifest.json").string()));
  for (const MeshManifestFrame& f : m.frames) {
    ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ReadPly((out / f.file).string()));
    EXPECT_GT(mesh.num_triangles(), 1000u) << f.file;
  }
  const nlohmann::json report = ReadJson(out / "report.json");
  EXPECT_EQ(report["format"], "holocap-reconstruct-report");
  EXPECT_GT(report["peak_rss_mb"].get<double>(), 0.0);
  *frames = m.frames.size();
}

// The shipped config's refine section states RefineOptions{}'s values (atlas/photometric_refine.h);
// `refine.*` overrides reach them, and a bad value is refused naming its key.
TEST(ReconstructTest, ShippedConfigStatesTheRefineDefaults) {
  ASSERT_OK_AND_ASSIGN(Config config, Config::Load((testing::SourceDir() / "configs/pipeline/reconstruct.yaml").string()));
  ASSERT_OK_AND_ASSIGN(server::ReconstructOptions parsed, server::ParseReconstructOptions(config.root()));
  const atlas::RefineOptions d;
  const atlas::RefineOptions& r = parsed.output.refine;
  EXPECT_EQ(r.enabled, d.enabled);
  EXPECT_EQ(r.range_m, d.range_m);
  EXPECT_EQ(r.steps, d.steps);
  EXPECT_EQ(r.patch_m, d.patch_m);
  EXPECT_EQ(r.min_contrast, d.min_contrast);
  EXPECT_EQ(r.min_distinctness, d.min_distinctness);
  EXPECT_EQ(r.min_normal_dot, d.min_normal_dot);
  EXPECT_EQ(r.visibility_tolerance_m, d.visibility_tolerance_m);
  EXPECT_EQ(r.min_views, d.min_views);
  EXPECT_EQ(r.smooth_weight, d.smooth_weight);
  EXPECT_EQ(r.smooth_iterations, d.smooth_iterations);
  ASSERT_OK(config.ApplyOverride("refine.enabled=false"));
  ASSERT_OK(config.ApplyOverride("refine.smooth_iterations=10"));
  ASSERT_OK_AND_ASSIGN(parsed, server::ParseReconstructOptions(config.root()));
  EXPECT_FALSE(parsed.output.refine.enabled);
  EXPECT_EQ(parsed.output.refine.smooth_iterations, 10);
  ASSERT_OK(config.ApplyOverride("refine.steps=1"));
  const Result<server::ReconstructOptions> bad = server::ParseReconstructOptions(config.root());
  ASSERT_FALSE(bad.ok());
  // Placed at the override that gave the value, not at a line of the file.
  EXPECT_THAT(bad.status().message(), ::testing::StartsWith("--set refine.steps: refine.steps = 1: ")) << bad.status().message();
}

// The shipped configs/pipeline/reconstruct.yaml states the defaults: parsed, the tracking keys
// (the source's weight and the learned source's run-time matching) equal ReconstructOptions{}.
// Overrides reach the options; a value out of range or an unknown key is an error that names it.
TEST(ReconstructTest, ShippedConfigStatesTheTrackingDefaults) {
  ASSERT_OK_AND_ASSIGN(Config config, Config::Load((testing::SourceDir() / "configs/pipeline/reconstruct.yaml").string()));
  ASSERT_OK_AND_ASSIGN(server::ReconstructOptions parsed, server::ParseReconstructOptions(config.root()));
  const server::ReconstructOptions defaults;
  EXPECT_EQ(parsed.correspondences, defaults.correspondences);
  EXPECT_EQ(parsed.matching.source_weight, defaults.matching.source_weight);
  EXPECT_EQ(parsed.learned.ratio, defaults.learned.ratio);
  EXPECT_EQ(parsed.learned.gate_m, defaults.learned.gate_m);
  EXPECT_EQ(parsed.learned.normal_gate, defaults.learned.normal_gate);
  EXPECT_EQ(parsed.learned.mutual, defaults.learned.mutual);
  EXPECT_EQ(parsed.learned.consistency_radius_m, defaults.learned.consistency_radius_m);
  EXPECT_EQ(parsed.learned.consistency_tol_m, defaults.learned.consistency_tol_m);
  EXPECT_EQ(parsed.learned.consistency_rel, defaults.learned.consistency_rel);
  EXPECT_EQ(parsed.learned.consistency_support, defaults.learned.consistency_support);
  EXPECT_EQ(parsed.matching.refresh_source, defaults.matching.refresh_source);
  EXPECT_EQ(parsed.matching.schedule.forward, defaults.matching.schedule.forward);
  EXPECT_EQ(parsed.matching.recovery_min_fit, defaults.matching.recovery_min_fit);
  EXPECT_EQ(parsed.matching.fit_gate_m, defaults.matching.fit_gate_m);
  EXPECT_EQ(parsed.matching.recovery_margin, defaults.matching.recovery_margin);
  EXPECT_EQ(parsed.matching.recovery_source_weight, defaults.matching.recovery_source_weight);
  EXPECT_EQ(parsed.matching.recovery_schedule.forward, defaults.matching.recovery_schedule.forward);
  EXPECT_EQ(parsed.matching.recovery_schedule.backward, defaults.matching.recovery_schedule.backward);
  EXPECT_EQ(parsed.matching.recovery_schedule.final, defaults.matching.recovery_schedule.final);
  EXPECT_EQ(parsed.matching.recovery_schedule.pairs, defaults.matching.recovery_schedule.pairs);
  EXPECT_EQ(parsed.matching.solve.pcg_iterations, defaults.matching.solve.pcg_iterations);
  EXPECT_EQ(parsed.graph.max_geodesic_ratio, defaults.graph.max_geodesic_ratio);
  EXPECT_EQ(parsed.matching.backward_distance_gate_m, defaults.matching.backward_distance_gate_m);

  ASSERT_OK(config.ApplyOverride("tracking.source_weight=5"));
  ASSERT_OK(config.ApplyOverride("tracking.learned.ratio=0.8"));
  ASSERT_OK(config.ApplyOverride("tracking.learned.mutual=false"));
  ASSERT_OK_AND_ASSIGN(parsed, server::ParseReconstructOptions(config.root()));
  EXPECT_EQ(parsed.matching.source_weight, 5.0f);
  EXPECT_EQ(parsed.learned.ratio, 0.8f);
  EXPECT_FALSE(parsed.learned.mutual);

  // A bad value is refused naming its key; then the good value `reset` goes back.
  auto expect_refused = [&](const std::string& bad_value, const std::string& named, const std::string& reset) {
    SCOPED_TRACE(bad_value);
    ASSERT_OK(config.ApplyOverride(bad_value));
    const Result<server::ReconstructOptions> bad = server::ParseReconstructOptions(config.root());
    ASSERT_FALSE(bad.ok());
    EXPECT_THAT(bad.status().message(), ::testing::HasSubstr(named)) << bad.status().message();
    if (!reset.empty()) ASSERT_OK(config.ApplyOverride(reset));
  };
  expect_refused("tracking.learned.ratio=1.5", "ratio", "tracking.learned.ratio=0.8");
  expect_refused("tracking.source_weight=-1", "source_weight", "tracking.source_weight=1");
  expect_refused("tracking.backward_distance_gate_m=0", "backward_distance_gate_m", "tracking.backward_distance_gate_m=0.2");
  ASSERT_OK_AND_ASSIGN(parsed, server::ParseReconstructOptions(config.root()));
  EXPECT_EQ(parsed.matching.backward_distance_gate_m, 0.2f);
  expect_refused("tracking.learned.consistency_radius_m=-0.1", "consistency_radius_m",
                 "tracking.learned.consistency_radius_m=0");
  ASSERT_OK(config.ApplyOverride("tracking.recovery.min_fit=0.95"));
  ASSERT_OK(config.ApplyOverride("tracking.recovery.forward=10"));
  ASSERT_OK(config.ApplyOverride("tracking.recovery.pairs=10"));
  ASSERT_OK_AND_ASSIGN(parsed, server::ParseReconstructOptions(config.root()));
  EXPECT_EQ(parsed.matching.recovery_min_fit, 0.95f);
  EXPECT_EQ(parsed.matching.recovery_schedule.forward, 10);
  EXPECT_EQ(parsed.matching.recovery_schedule.pairs, 10);
  expect_refused("tracking.recovery.pairs=-1", "pairs", "tracking.recovery.pairs=0");
  expect_refused("tracking.recovery.min_fit=2", "recovery_min_fit", "tracking.recovery.min_fit=0");
  ASSERT_OK(config.ApplyOverride("graph.geodesic_ratio=2"));
  ASSERT_OK_AND_ASSIGN(parsed, server::ParseReconstructOptions(config.root()));
  EXPECT_EQ(parsed.graph.max_geodesic_ratio, 2.0f);
  expect_refused("graph.geodesic_ratio=0.5", "max_geodesic_ratio", "graph.geodesic_ratio=0");
  expect_refused("tracking.learned.radius=0.1", "radius", "");
}

TEST(ReconstructTest, ReconstructsASimulatedTakeAccurately) {
  testing::ScratchDir dir("holocap-reconstruct");
  const std::string seq = (dir / "seq").string(), out = (dir / "out").string();
  ASSERT_EQ(Holocap("-q simulate --rig " + SmallRig() + " --subject cesiumman --frames 3 --jpeg --out " + seq), 0);
  std::string err;
  ASSERT_EQ(Holocap("-q reconstruct --sequence " + seq + " --out " + out, &err), 0) << err;
  size_t frames = 0;
  ExpectValidOutput(out, &frames);
  ASSERT_EQ(frames, 3u);
  const nlohmann::json report = ReadJson(fs::path(out) / "report.json");
  ASSERT_EQ(report["frames"].size(), 3u);
  EXPECT_EQ(report["frames_lost"], 0);
  EXPECT_EQ(report["frames"][0]["key_event"], "init");
  for (const auto& f : report["frames"]) {
    EXPECT_THAT(std::string(f["tracking"]), ::testing::AnyOf("OK", "DEGRADED"));
    EXPECT_TRUE(f["ms"].contains("views"));
  }
  EXPECT_GT(report["frames"][2]["solver"]["iterations"].get<int>(), 0);
  EXPECT_GT(report["frames"][2]["solver"]["pairs_source"].get<int>(), 100);  // the default source: learned
  EXPECT_GT(report["frames"][2]["solver"]["pairs_forward"].get<int>(), 1000);

  // Re-processing the take gives the same meshes, byte for byte (brick slots are allocated in
  // whatever order the device's work-items ran; nothing downstream may depend on it).
  const std::string again = (dir / "again").string();
  ASSERT_EQ(Holocap("-q reconstruct --sequence " + seq + " --out " + again, &err), 0) << err;
  for (int f = 0; f < 3; ++f) {
    const std::string name = fmt::format("mesh/{:06d}.ply", f);
    const std::string a = testing::ReadFile(fs::path(out) / name), b = testing::ReadFile(fs::path(again) / name);
    EXPECT_GT(a.size(), 100000u) << name;
    EXPECT_TRUE(a == b) << name << " differs between two runs (" << a.size() << " vs " << b.size() << " bytes)";
  }

  // Accuracy against the ground truth of each frame (the eval command's metric).
  ASSERT_OK_AND_ASSIGN(auto reader, capture::SequenceReader::Open(seq));
  for (int f = 0; f < 3; ++f) {
    ASSERT_OK_AND_ASSIGN(TriangleMesh mesh, ReadPly(fmt::format("{}/mesh/{:06d}.ply", out, f)));
    ASSERT_OK_AND_ASSIGN(TriangleMesh gt, reader->ReadGroundTruthMesh(f));
    ASSERT_OK_AND_ASSIGN(SurfaceDistances d, ComputeSurfaceDistances(mesh, gt, {.num_samples = 20000, .seed = 1}));
    const SurfaceMetrics m = SummarizeSurfaceDistances(d);
    // Measured 1.6–1.9 mm mean, 5.0–6.0 mm p95, 89% within 5 mm (the unobserved GT parts).
    EXPECT_LT(m.accuracy_mean_mm, 3.0) << "frame " << f;
    EXPECT_LT(m.accuracy_p95_mm, 9.0) << "frame " << f;
    EXPECT_GT(m.completeness_5mm, 0.8) << "frame " << f;
  }

  // The same take with the detail layer (issue #12): by frame 2 every ray carries the earlier
  // frames through the warp and the superimposed mesh is as accurate as the volume's (the relief
  // gain itself is measured on a synthetic relief in tests/fusion/detail_layer_test.cc).
  const std::string out_detail = (dir / "out-detail").string();
  ASSERT_EQ(Holocap("-q reconstruct --detail on --sequence " + seq + " --out " + out_detail, &err), 0) << err;
  const nlohmann::json rd = ReadJson(fs::path(out_detail) / "report.json");
  ASSERT_EQ(rd["frames"].size(), 3u);
  const nlohmann::json& d2 = rd["frames"][2]["detail"];
  EXPECT_GT(d2["rays"].get<int>(), 10000);
  EXPECT_EQ(d2["rays_dropped"].get<int>(), 0);
  EXPECT_EQ(d2["resampled_rays"], d2["rays"]);
  EXPECT_GT(d2["moved_vertices"].get<int>(), 1000);
  EXPECT_LT(d2["mean_offset_mm"].get<double>(), 3.0);
  EXPECT_TRUE(rd["frames"][2]["ms"].contains("detail"));
  ASSERT_OK_AND_ASSIGN(TriangleMesh plain, ReadPly(fmt::format("{}/mesh/{:06d}.ply", out, 2)));
  ASSERT_OK_AND_ASSIGN(TriangleMesh detailed, ReadPly(fmt::format("{}/mesh/{:06d}.ply", out_detail, 2)));
  ASSERT_OK_AND_ASSIGN(TriangleMesh gt2, reader->ReadGroundTruthMesh(2));
  ASSERT_OK_AND_ASSIGN(SurfaceDistances dp, ComputeSurfaceDistances(plain, gt2, {.num_samples = 20000, .seed = 1}));
  ASSERT_OK_AND_ASSIGN(SurfaceDistances dd, ComputeSurfaceDistances(detailed, gt2, {.num_samples = 20000, .seed = 1}));
  const SurfaceMetrics mp = SummarizeSurfaceDistances(dp), md = SummarizeSurfaceDistances(dd);
  std::printf("frame 2, detail off / on: mean %.3f / %.3f mm, p95 %.3f / %.3f mm, within 5 mm %.4f / %.4f\n",
              mp.accuracy_mean_mm, md.accuracy_mean_mm, mp.accuracy_p95_mm, md.accuracy_p95_mm, mp.completeness_5mm,
              md.completeness_5mm);
  EXPECT_LT(md.accuracy_mean_mm, 1.05 * mp.accuracy_mean_mm);
  EXPECT_LT(md.accuracy_p95_mm, 1.05 * mp.accuracy_p95_mm);
  EXPECT_GT(md.completeness_5mm, mp.completeness_5mm - 0.005);
}

// `mesh` as frame 0 of an output folder OUT = dir/name (mesh/000000.ply + manifest.json), scored
// by `holocap eval` against `seq` with `samples` samples; the eval JSON.
nlohmann::json EvalOneMesh(const fs::path& seq, const TriangleMesh& mesh, const fs::path& dir, const std::string& name,
                           int samples) {
  fs::create_directories(dir / name / "mesh");
  EXPECT_OK(WritePly(mesh, (dir / name / "mesh/000000.ply").string()));
  EXPECT_OK(WriteMeshManifest({.fps = 30, .frames = {{.frame = 0, .file = "mesh/000000.ply"}}},
                              (dir / name / "manifest.json").string()));
  std::string err;
  EXPECT_EQ(Holocap("-q eval --sequence " + seq.string() + " --meshes " + (dir / name).string() + " --samples " +
                        std::to_string(samples) + " --json " + (dir / (name + ".json")).string(),
                    &err),
            0)
      << err;
  return ReadJson(dir / (name + ".json"));
}

// eval scores completeness on the GT's outer surface. CesiumMan's skinned arms pass into its torso:
// that part of the GT surface lies inside the subject's own solid, where no camera sees and no
// reconstruction has surface. An output that is the GT without it is complete on the outer surface;
// counting the buried part too, it misses exactly that part.
TEST(ReconstructTest, EvalScoresCompletenessOnTheOuterSurface) {
  testing::ScratchDir dir("holocap-eval-buried");
  const fs::path seq = dir / "seq";
  ASSERT_EQ(Holocap("-q simulate --rig " + SmallRig() + " --subject cesiumman --frames 1 --noise off --out " +
                    seq.string()),
            0);
  ASSERT_OK_AND_ASSIGN(TriangleMesh gt, ReadPly((seq / "groundtruth/mesh/000000.ply").string()));
  // Drop the triangles whose centroid is buried (the same test eval applies to its samples).
  std::vector<Eigen::Vector3d> centroids;
  std::vector<int> tris;
  for (size_t t = 0; t < gt.triangles.size(); ++t) {
    const Eigen::Vector3i& f = gt.triangles[t];
    centroids.push_back(((gt.vertices[f[0]] + gt.vertices[f[1]] + gt.vertices[f[2]]) / 3.0f).cast<double>());
    tris.push_back(static_cast<int>(t));
  }
  const std::vector<bool> buried = SurfaceBuried(gt, centroids, tris, 0.001);
  TriangleMesh outer = gt;
  outer.triangles.clear();
  for (size_t t = 0; t < gt.triangles.size(); ++t)
    if (!buried[t]) outer.triangles.push_back(gt.triangles[t]);
  const size_t dropped = gt.triangles.size() - outer.triangles.size();
  ASSERT_GT(dropped, 0u);
  const nlohmann::json c = EvalOneMesh(seq, outer, dir.path(), "out", 20000)["overall"]["completeness"];
  std::string err;
  const nlohmann::json& b = c["buried"];
  std::printf("dropped %zu of %zu GT triangles; buried %.4f of the surface, outer completeness %.4f, with the buried "
              "part %.4f, buried within 5 mm %.4f\n",
              dropped, gt.triangles.size(), b["fraction_of_surface"].get<double>(), c["within_5mm"].get<double>(),
              b["with_buried_within_5mm"].get<double>(), b["within_5mm"].get<double>());
  EXPECT_GT(b["fraction_of_surface"].get<double>(), 0.005);  // 2.06 % over the full-rig 120-frame walk
  EXPECT_LT(b["fraction_of_surface"].get<double>(), 0.05);
  EXPECT_GE(c["within_5mm"].get<double>(), 0.999);
  // The buried samples are mostly more than 5 mm from the outer surface, and the with-buried figure
  // is the two pooled.
  EXPECT_LT(b["within_5mm"].get<double>(), 0.5);
  const double f = b["fraction_of_surface"].get<double>();
  EXPECT_NEAR(b["with_buried_within_5mm"].get<double>(),
              (1 - f) * c["within_5mm"].get<double>() + f * b["within_5mm"].get<double>(), 1e-3);
  // --color-images without --color: a clear error, not a silent no-op.
  EXPECT_NE(Holocap("-q eval --sequence " + seq.string() + " --meshes " + (dir / "out").string() + " --color-images " +
                        (dir / "img").string(),
                    &err),
            0);
  EXPECT_THAT(err, HasSubstr("add --color"));
}

// eval's parts block on the simulator's contact take (two armadillos, apart at frame 0): the GT
// itself as output keeps them apart; one sliver triangle joining the two copies bridges them.
TEST(ReconstructTest, EvalReportsBridgedPartsOfAContactTake) {
  testing::ScratchDir dir("holocap-eval-parts");
  const fs::path seq = dir / "seq";
  const std::string armadillo = (testing::SharedDataDir() / "3d-assets/scans/armadillo.obj").string();
  ASSERT_EQ(Holocap("-q simulate --rig " + SmallRig() + " --subject mesh:" + armadillo +
                    ":contact --frames 1 --noise off --floor off --out " + seq.string()),
            0);
  ASSERT_OK_AND_ASSIGN(TriangleMesh gt, ReadPly((seq / "groundtruth/mesh/000000.ply").string()));
  const nlohmann::json apart = EvalOneMesh(seq, gt, dir.path(), "apart", 5000);
  const nlohmann::json& p = apart["frames"][0]["parts"];
  std::printf("contact take, frame 0: %d parts, gap %.1f mm\n", p["count"].get<int>(), p["gap_mm"].get<double>());
  EXPECT_EQ(p["count"].get<int>(), 2);
  EXPECT_GT(p["gap_mm"].get<double>(), 10.0);
  EXPECT_TRUE(p["separated"].get<bool>());
  EXPECT_FALSE(p["bridged"].get<bool>());
  EXPECT_EQ(apart["overall"]["parts"]["longest_bridged_run"].get<int>(), 0);

  // Join the copies (the two largest components): one triangle with two corners on the first and
  // one on the second.
  int components = 0;
  const std::vector<int> part = TriangleComponents(gt, &components);
  ASSERT_GE(components, 2);
  std::vector<int> size(components, 0), first(components, -1);
  for (size_t t = 0; t < part.size(); ++t) {
    if (first[part[t]] < 0) first[part[t]] = static_cast<int>(t);
    ++size[part[t]];
  }
  std::vector<int> order(components);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return size[a] > size[b]; });
  const Eigen::Vector3i ta = gt.triangles[first[order[0]]], tb = gt.triangles[first[order[1]]];
  TriangleMesh joined = gt;
  joined.triangles.push_back(Eigen::Vector3i(ta[0], ta[1], tb[0]));
  const nlohmann::json bridged = EvalOneMesh(seq, joined, dir.path(), "bridged", 5000);
  EXPECT_TRUE(bridged["frames"][0]["parts"]["bridged"].get<bool>());
  EXPECT_EQ(bridged["overall"]["parts"]["longest_bridged_run"].get<int>(), 1);
  EXPECT_EQ(bridged["overall"]["parts"]["bridged"], nlohmann::json::array({0}));
}

// Issue #7's quality target on the pipeline's own output: the per-triangle atlas, rendered from
// held-out cameras (`simulate --heldout-views`), against the noise-free ground truth, beats the
// fused vertex colour of the same mesh; and `export` re-textures an obj master into the same obj.
TEST(ReconstructTest, TexturedOutputBeatsVertexColourOnHeldOutViews) {
  testing::ScratchDir dir("holocap-reconstruct-tex");
  const fs::path seq = dir / "seq";
  ASSERT_EQ(Holocap("-q simulate --rig " + SmallRig() + " --subject cesiumman --frames 2 --heldout-views 2 --out " +
                    seq.string()),
            0);
  std::string err;
  ASSERT_EQ(Holocap("-q reconstruct --sequence " + seq.string() + " --out " + (dir / "obj").string() +
                        " --format obj --set graph.heat_skinning=false",
                    &err),
            0)
      << err;
  ASSERT_EQ(Holocap("eval --sequence " + seq.string() + " --meshes " + (dir / "obj").string() +
                        " --color --samples 2000 --json " + (dir / "obj.json").string(),
                    &err),
            0)
      << err;
  const nlohmann::json c = ReadJson(dir / "obj.json")["color"];
  std::printf("held-out colour: atlas %.2f dB, vertex colour %.2f dB, interior %.2f / %.2f dB, coverage %.3f\n",
              c["texture_psnr_db"].get<double>(), c["vertex_psnr_db"].get<double>(),
              c["interior"]["texture_psnr_db"].get<double>(), c["interior"]["vertex_psnr_db"].get<double>(),
              c["coverage"].get<double>());
  // Measured on frames 0-1 (PNG colour, default noise, the simulator's anisotropic texture filter,
  // eval's 5×5 sub-samples per pixel, colour cap 0.5): atlas 30.62 dB vs vertex colour 28.43 dB;
  // 3 px inside the silhouette 34.61 vs 30.73 dB; coverage 0.984. The bounds catch a regression; the first is the
  // issue's 28 dB (docs/benchmarks.md has the figures over whole takes).
  EXPECT_GE(c["texture_psnr_db"].get<double>(), 28.0);
  EXPECT_GE(c["gain_db"].get<double>(), 1.2);
  EXPECT_GE(c["interior"]["texture_psnr_db"].get<double>(), 32.0);
  EXPECT_GE(c["interior"]["texture_psnr_db"].get<double>() - c["interior"]["vertex_psnr_db"].get<double>(), 2.0);
  EXPECT_GE(c["coverage"].get<double>(), 0.95);

  // obj master → export obj: the atlas is rebuilt by the same output stage from the same views,
  // so the same score.
  ASSERT_EQ(Holocap("-q export --sequence " + seq.string() + " --meshes " + (dir / "obj").string() +
                        " --format obj --out " + (dir / "exported").string(),
                    &err),
            0)
      << err;
  ASSERT_EQ(Holocap("eval --sequence " + seq.string() + " --meshes " + (dir / "exported").string() +
                        " --color --samples 2000 --json " + (dir / "exported.json").string() +
                        " --color-images " + (dir / "images").string(),
                    &err),
            0)
      << err;
  const nlohmann::json e = ReadJson(dir / "exported.json")["color"];
  EXPECT_NEAR(e["texture_psnr_db"].get<double>(), c["texture_psnr_db"].get<double>(), 0.1);
  // --color-images wrote what was scored: the PSNR recomputed from its truth, atlas and scored-pixel
  // images is the JSON's, per frame (the two held-out views pooled).
  const nlohmann::json exported = ReadJson(dir / "exported.json");
  ASSERT_EQ(exported["frames"].size(), 2u);
  for (const nlohmann::json& fj : exported["frames"]) {
    const int frame = fj["frame"].get<int>();
    double se = 0;
    int64_t n = 0;
    for (const char* view : {"heldout0", "heldout1"}) {
      const std::string stem = (dir / "images" / fmt::format("{:06d}_{}", frame, view)).string();
      Result<ColorImage> truth = capture::ReadColorImage(stem + "_truth.png");
      Result<ColorImage> atlas = capture::ReadColorImage(stem + "_atlas.png");
      Result<Mask> scored = capture::ReadMaskPng(stem + "_scored.png");
      ASSERT_TRUE(truth.ok() && atlas.ok() && scored.ok()) << stem;
      ASSERT_TRUE(fs::exists(stem + "_vertex.png") && fs::exists(stem + "_atlas_error.png") &&
                  fs::exists(stem + "_vertex_error.png"))
          << stem;
      for (size_t i = 0; i < scored->size(); ++i) {
        if (!scored->data()[i]) continue;
        const Rgb8 &a = atlas->data()[i], &t = truth->data()[i];
        se += double(a.r - t.r) * (a.r - t.r) + double(a.g - t.g) * (a.g - t.g) + double(a.b - t.b) * (a.b - t.b);
        ++n;
      }
    }
    ASSERT_GT(n, 0);
    EXPECT_EQ(n, fj["color"]["pixels"].get<int64_t>()) << "frame " << frame;
    EXPECT_NEAR(10 * std::log10(255.0 * 255.0 * 3 * n / se), fj["color"]["texture_psnr_db"].get<double>(), 1e-3)
        << "frame " << frame;
  }
  // glb cannot be read back by eval or export: a clear error that says what to do.
  ASSERT_EQ(Holocap("-q export --sequence " + seq.string() + " --meshes " + (dir / "obj").string() +
                        " --format glb --max-triangles 20000 --out " + (dir / "glb").string(),
                    &err),
            0)
      << err;
  EXPECT_NE(Holocap("-q eval --sequence " + seq.string() + " --meshes " + (dir / "glb").string(), &err), 0);
  EXPECT_THAT(err, HasSubstr("--format obj"));
  // No held-out views: --color says how to get them.
  fs::remove_all(seq / "groundtruth/heldout");
  EXPECT_NE(Holocap("-q eval --sequence " + seq.string() + " --meshes " + (dir / "obj").string() + " --color", &err), 0);
  EXPECT_THAT(err, HasSubstr("--heldout-views"));
}

TEST(ReconstructTest, DamagedFramesAreSkippedAndReported) {
  testing::ScratchDir dir("holocap-reconstruct-bad");
  const fs::path seq = dir / "seq", out = dir / "out";
  ASSERT_EQ(Holocap("-q simulate --rig " + SmallRig() + " --subject cesiumman --frames 5 --jpeg --out " +
                    seq.string()),
            0);
  // Frame 1: one view's depth image deleted. Frame 2: one depth PNG truncated. Frame 3: every
  // view's depth all zero (valid PNGs).
  fs::remove(seq / "bar2/depth/000001.png");
  {
    const std::string png = testing::ReadFile(seq / "bar5/depth/000002.png");
    std::ofstream(seq / "bar5/depth/000002.png", std::ios::binary).write(png.data(), png.size() / 3);
  }
  for (int s = 0; s < 8; ++s) {
    const fs::path p = seq / fmt::format("bar{}/depth/000003.png", s);
    ASSERT_OK_AND_ASSIGN(DepthImage d, capture::ReadDepthPng(p, 0.001));
    for (int y = 0; y < d.height(); ++y)
      for (int x = 0; x < d.width(); ++x) d.counts.at(x, y) = 0;
    ASSERT_OK(capture::WriteDepthPng(d, p));
  }
  std::string err;
  ASSERT_EQ(Holocap("-q reconstruct --sequence " + seq.string() + " --out " + out.string(), &err), 0) << err;
  size_t frames = 0;
  ExpectValidOutput(out, &frames);
  EXPECT_EQ(frames, 2u);  // frames 0 and 4
  const nlohmann::json report = ReadJson(out / "report.json");
  EXPECT_EQ(report["frames_skipped"], 3);
  ASSERT_EQ(report["frames"].size(), 5u);
  for (int f : {1, 2, 3}) EXPECT_TRUE(report["frames"][f].value("skipped", false)) << "frame " << f;
  EXPECT_THAT(std::string(report["frames"][1]["message"]), HasSubstr("000001.png"));
  EXPECT_THAT(std::string(report["frames"][2]["message"]), HasSubstr("000002.png"));
  EXPECT_THAT(std::string(report["frames"][3]["message"]), HasSubstr("no view has any valid depth"));
  // Frame 4 is tracked across the three-frame gap.
  EXPECT_THAT(std::string(report["frames"][4]["tracking"]), ::testing::AnyOf("OK", "DEGRADED"));

  // Bad options name themselves.
  EXPECT_NE(Holocap("-q reconstruct --sequence " + seq.string() + " --out " + (dir / "out3").string() +
                    " --frames 9:2", &err),
            0);
  EXPECT_THAT(err, HasSubstr("--frames"));
  // A sequence without one sensor's folder cannot be opened: a clear error naming it.
  fs::remove_all(seq / "bar6");
  EXPECT_NE(Holocap("-q reconstruct --sequence " + seq.string() + " --out " + (dir / "out2").string(), &err), 0);
  EXPECT_THAT(err, HasSubstr("bar6"));
}

TEST(ReconstructTest, InterruptLeavesAValidOutput) {
  testing::ScratchDir dir("holocap-reconstruct-int");
  const fs::path seq = dir / "seq", out = dir / "out";
  ASSERT_EQ(Holocap("-q simulate --rig " + SmallRig() + " --subject cesiumman --frames 12 --jpeg --out " +
                    seq.string()),
            0);
  const std::string bin = (testing::BinaryDir() / "bin/holocap").string();
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const int devnull = ::open("/dev/null", O_WRONLY);
    dup2(devnull, 1);
    dup2(devnull, 2);
    execl(bin.c_str(), bin.c_str(), "-q", "reconstruct", "--sequence", seq.c_str(), "--out", out.c_str(), nullptr);
    _exit(127);
  }
  // Interrupt once the first frames are on disk.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(3);
  while (std::chrono::steady_clock::now() < deadline) {
    auto m = ReadMeshManifest((out / "manifest.json").string());
    if (m.ok() && m->frames.size() >= 2) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_EQ(kill(pid, SIGINT), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_NE(WEXITSTATUS(status), 0);  // interrupted runs do not report success
  size_t frames = 0;
  ExpectValidOutput(out, &frames);
  EXPECT_GE(frames, 2u);
  EXPECT_LT(frames, 12u);
  EXPECT_EQ(ReadJson(out / "report.json")["frames_processed"].get<size_t>(), frames);
}

}  // namespace
}  // namespace holocap
