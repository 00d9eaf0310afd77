// `holocap train correspondences --train SEQ,... --heldout SEQ,... --out corr.bin --seed N`: trains
// the learned spectral-embedding correspondence model (algorithm.md §2.5, issue #11;
// solver/learned_correspondence_source.h) on simulated takes (holocap simulate) and measures the
// candidates on held-out takes, keeping the one with the best held-out precision.
//
// Targets: per training take, the Laplacian eigenmap (solver/spectral_embedding.h) of frame 0's
// ground-truth mesh resampled on the model's voxel grid, carried to every other frame through the
// shared vertex order of the ground-truth meshes. Samples: the voxel-resampled ground-truth mesh
// (the key side) and the data cloud of the frame's views (the data side, solver/data_cloud.h, the
// same extraction the tracker uses), a data sample taking the target of its nearest ground-truth
// vertex (within 2 cm).
//
// Held-out measurement, per take: key = ground-truth mesh of frame k (k = 0, 8, …), data = the
// views of frames k + 5, k + 10, k + 15, predicted warp = identity (the key where it was at k, the
// worst start a tracker could have); a pair is correct when its data point lies within 3 cm of
// where the key vertex really is at the data frame.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include "capture/image_io.h"
#include "capture/sequence.h"
#include "core/mesh_subdivide.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"
#include "server/cli/command.h"
#include "solver/align_non_rigid.h"
#include "solver/data_cloud.h"
#include "solver/learned_correspondence_source.h"
#include "solver/learned_embedding_model.h"
#include "solver/learned_features.h"
#include "solver/learned_point_grid.h"
#include "solver/non_rigid_matching.h"
#include "solver/solver_kernels.h"
#include "solver/spectral_embedding.h"

namespace holocap::server {
namespace {

using nlohmann::json;

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

std::vector<Eigen::Vector3f> MeshNormals(const TriangleMesh& mesh) {
  if (mesh.normals.size() == mesh.vertices.size()) return mesh.normals;
  return AreaWeightedNormals(mesh);
}

// Surface points of a ground-truth mesh, fixed by barycentric coordinates so they exist in every
// frame (the shared vertex order): the vertices, plus, on triangles with an edge longer than
// `spacing`, a barycentric grid of that spacing (low-poly subjects would otherwise give the key side
// a far sparser sampling than the depth data).
struct DenseSurface {
  std::vector<Eigen::Vector3i> corners;
  std::vector<Eigen::Vector3f> bary;

  static DenseSurface Build(const TriangleMesh& ref, float spacing) {
    DenseSurface s;
    for (int v = 0; v < static_cast<int>(ref.vertices.size()); ++v) {
      s.corners.push_back(Eigen::Vector3i::Constant(v));
      s.bary.push_back(Eigen::Vector3f(1, 0, 0));
    }
    for (const Eigen::Vector3i& t : ref.triangles) {
      const Eigen::Vector3f a = ref.vertices[t[0]], b = ref.vertices[t[1]], c = ref.vertices[t[2]];
      const float edge = std::max({(b - a).norm(), (c - b).norm(), (a - c).norm()});
      const int m = static_cast<int>(std::ceil(edge / spacing));
      if (m <= 1 || m > 200) continue;
      for (int i = 0; i <= m; ++i)
        for (int j = 0; i + j <= m; ++j) {
          const int k = m - i - j;
          if (i == m || j == m || k == m) continue;  // the corners are the vertices
          s.corners.push_back(t);
          s.bary.push_back(Eigen::Vector3f(i, j, k) / static_cast<float>(m));
        }
    }
    return s;
  }
  void At(const TriangleMesh& mesh, std::vector<Eigen::Vector3f>* p, std::vector<Eigen::Vector3f>* n) const {
    p->resize(corners.size());
    n->resize(corners.size());
    for (size_t i = 0; i < corners.size(); ++i) {
      const Eigen::Vector3i& c = corners[i];
      const Eigen::Vector3f& w = bary[i];
      (*p)[i] = w[0] * mesh.vertices[c[0]] + w[1] * mesh.vertices[c[1]] + w[2] * mesh.vertices[c[2]];
      (*n)[i] = (w[0] * mesh.normals[c[0]] + w[1] * mesh.normals[c[1]] + w[2] * mesh.normals[c[2]]).normalized();
    }
  }
};

// One take open for reading, with the device state to turn its frames into data clouds.
class Take {
 public:
  static Result<Take> Open(const std::string& path, cl::ProgramRegistry* registry) {
    Take t;
    t.path_ = path;
    t.registry_ = registry;
    HOLOCAP_ASSIGN_OR_RETURN(t.reader_, capture::SequenceReader::Open(path));
    if (!t.reader_->HasGroundTruthMeshes())
      return NotFoundError(fmt::format("{}: no groundtruth/mesh/ (train on takes from holocap simulate)", path));
    return t;
  }
  int frames() const { return static_cast<int>(reader_->rows().size()); }
  const std::string& path() const { return path_; }

  Result<TriangleMesh> Mesh(int f) const {
    Result<TriangleMesh> m = reader_->ReadGroundTruthMesh(f);
    if (!m.ok()) return m.status().WithContext(fmt::format("{} frame {}: ground-truth mesh", path_, f));
    m->normals = MeshNormals(*m);
    return m;
  }
  // The tracker's data cloud of frame f (solver/non_rigid_matching.cc: level data_level, stride).
  Result<solver::DataCloud> Cloud(int f) {
    HOLOCAP_ASSIGN_OR_RETURN(capture::FrameSet set, reader_->ReadFrameSet(f));
    HOLOCAP_RETURN_IF_ERROR(fusion::BuildViews(*registry_, set, reader_->rig(), {}, &views_));
    const solver::MatchingOptions defaults;
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<solver::HostView> host,
                             solver::DownloadViews(registry_->context(), views_, defaults.solve.data_level));
    return solver::ExtractDataCloud(host, defaults.data_stride_px);
  }

 private:
  std::string path_;
  cl::ProgramRegistry* registry_ = nullptr;
  std::unique_ptr<capture::SequenceReader> reader_;
  fusion::DeviceViews views_;
};

// A DeepDeform frame (real RGB-D, ../shared/data/deepdeform-samples): every 2nd pixel in x and y
// back-projected with the intrinsics, normals from the neighbouring pixels (facing the camera),
// pixel coordinates kept.
struct DepthCloud {
  std::vector<Eigen::Vector3f> points, normals;
  std::vector<Eigen::Vector2i> pixels;
};

Result<DepthCloud> BackProject(const std::filesystem::path& png, const Eigen::Matrix3d& k) {
  HOLOCAP_ASSIGN_OR_RETURN(DepthImage depth, capture::ReadDepthPng(png, 0.001));
  auto at = [&](int x, int y) -> Eigen::Vector3f {
    if (x < 0 || y < 0 || x >= depth.width() || y >= depth.height() || !depth.Valid(x, y))
      return Eigen::Vector3f::Constant(NAN);
    const double z = depth.DepthM(x, y);
    return Eigen::Vector3d((x - k(0, 2)) * z / k(0, 0), (y - k(1, 2)) * z / k(1, 1), z).cast<float>();
  };
  DepthCloud c;
  for (int y = 0; y < depth.height(); y += 2)
    for (int x = 0; x < depth.width(); x += 2) {
      const Eigen::Vector3f p = at(x, y), dx = at(x + 2, y) - at(x - 2, y), dy = at(x, y + 2) - at(x, y - 2);
      if (!p.allFinite() || !dx.allFinite() || !dy.allFinite() || dx.norm() > 0.05f || dy.norm() > 0.05f) continue;
      Eigen::Vector3f n = dx.cross(dy);
      if (!(n.norm() > 0)) continue;
      n.normalize();
      if (n.dot(p) > 0) n = -n;
      c.points.push_back(p);
      c.normals.push_back(n);
      c.pixels.push_back({x, y});
    }
  return c;
}

// The .sflow / .oflow format (DeepDeform utils.py): uint32 width, height, channels, then float32
// [channel][height][width]; -inf where there is no annotation.
Result<std::vector<float>> ReadFlow(const std::filesystem::path& path, int* width, int* height, int* channels) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return NotFoundError(fmt::format("{}: no flow file", path.string()));
  uint32_t h[3];
  f.read(reinterpret_cast<char*>(h), sizeof(h));
  *width = static_cast<int>(h[0]);
  *height = static_cast<int>(h[1]);
  *channels = static_cast<int>(h[2]);
  std::vector<float> v(static_cast<size_t>(h[0]) * h[1] * h[2]);
  f.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(float)));
  if (!f) return DataLossError(fmt::format("{}: truncated flow file", path.string()));
  return v;
}

struct Candidate {
  std::string name;
  solver::LearnedFitOptions fit;
  solver::LearnedEmbeddingModel model;
  double fit_ms = 0;
  json heldout;
  double precision = 0, pairs_per_frame = 0;
  bool online = false;
};

constexpr double kCorrectM = 0.03;    // a pair within 3 cm of the true match is correct
constexpr double kVisibleM = 0.015;   // a key vertex is visible when a data point lies this close

struct EvalPair {
  float ratio = 0;
  bool correct = false;
  Eigen::Vector3f key, data;  // the key sample's (predicted) position and the data sample's
};
struct EvalCounts {
  std::vector<std::vector<EvalPair>> pairs;  // per frame pair: every mutual pair (ratio < 1)
  int64_t visible = 0;
  int64_t closest_pairs = 0, closest_correct = 0;
  int frames = 0, keys = 0;
  double embed_ms = 0, key_ms = 0;
};

class TrainCommand final : public Command {
 public:
  explicit TrainCommand(CLI::App& app) : Command(nullptr) {
    CLI::App* train = app.add_subcommand("train", "Train a learned model (correspondences)");
    train->require_subcommand(1);
    subcommand_ = train->add_subcommand(
        "correspondences", "Train the learned spectral-embedding correspondence model on simulated takes");
    CLI::Option* train_opt =
        subcommand_->add_option("--train", train_, "Training takes (holocap simulate folders), comma-separated")
            ->delimiter(',');
    subcommand_->add_option("--heldout", heldout_, "Held-out takes for the measurement and the choice, comma-separated")
        ->required()
        ->delimiter(',');
    CLI::Option* out_opt = subcommand_->add_option("--out", out_, "Model file to write (configs/models/corr.bin)");
    subcommand_
        ->add_option("--evaluate", evaluate_,
                     "Measure this model file on the held-out takes instead of training (no --train, --out)")
        ->excludes(train_opt)
        ->excludes(out_opt);
    subcommand_->add_option("--consistency-radius", match_.consistency_radius_m,
                            "Measure with the pairwise-consistency filter at this radius in metres (0: off)")
        ->check(CLI::Range(0.0, 1.0))
        ->capture_default_str();
    subcommand_->add_option("--consistency-tol", match_.consistency_tol_m, "Its distance tolerance in metres")
        ->capture_default_str();
    subcommand_->add_option("--consistency-rel", match_.consistency_rel, "Its tolerance per metre of distance")
        ->capture_default_str();
    subcommand_->add_option("--consistency-support", match_.consistency_support, "Agreeing neighbours it needs")
        ->capture_default_str();
    subcommand_->add_option("--seed", seed_, "Seed of the sample subsets and the random features")->capture_default_str();
    subcommand_->add_option("--frames-per-take", frames_per_take_, "Training frames per take, evenly spaced")
        ->check(CLI::Range(1, 1000))
        ->capture_default_str();
    subcommand_->add_option("--samples-per-frame", samples_per_frame_, "Samples kept per frame and side")
        ->check(CLI::Range(100, 1000000))
        ->capture_default_str();
    subcommand_->add_option("--dimensions", dimensions_, "Embedding dimensions k (8–16)")
        ->check(CLI::Range(8, 16))
        ->capture_default_str();
    subcommand_->add_option("--model", model_, "Candidates to fit: all, linear or fourier")
        ->check(CLI::IsMember({"all", "linear", "fourier"}))
        ->capture_default_str();
    subcommand_->add_option("--radius", radius_m_, "Descriptor radius in metres (the issue asks for 0.10–0.20)")
        ->check(CLI::Range(0.06, 0.25))
        ->capture_default_str();
    subcommand_->add_flag("--descriptor-baseline", descriptor_baseline_,
                          "Also measure plain descriptor matching (never chosen)");
    subcommand_->add_option("--deepdeform", deepdeform_,
                            "Also measure on a DeepDeform sequence folder with scene_flow/ (real RGB-D): the "
                            "end-point error of the matches from its first to its second frame");
    subcommand_->add_option("--report", report_, "Also write the measurements as JSON to this file");
  }

  Status Run(const GlobalOptions& global) override {
    const auto t_start = std::chrono::steady_clock::now();
    if (evaluate_.empty() && (train_.empty() || out_.empty()))
      return InvalidArgumentError("train correspondences: give --train and --out, or --evaluate MODEL to measure one");
    HOLOCAP_RETURN_IF_ERROR(match_.Validate());
    HOLOCAP_ASSIGN_OR_RETURN(cl::Context ctx, cl::Context::Create({.device_index = global.device}));
    HOLOCAP_ASSIGN_OR_RETURN(auto registry, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                               fusion::EmbeddedKernels(),
                                                                               solver::EmbeddedKernels()}));
    solver::LearnedFeatureOptions features;
    features.radius_m = radius_m_;
    HOLOCAP_RETURN_IF_ERROR(features.Validate());
    std::vector<Candidate> candidates;
    json takes = json::array();
    size_t samples = 0;
    if (!evaluate_.empty()) {
      HOLOCAP_ASSIGN_OR_RETURN(solver::LearnedEmbeddingModel m, solver::LoadLearnedEmbeddingModel(evaluate_));
      features = m.features;
      candidates.push_back({.name = std::filesystem::path(evaluate_).filename().string(), .model = std::move(m)});
    } else {
      HOLOCAP_RETURN_IF_ERROR(FitCandidates(global, *registry, features, &candidates, &takes, &samples));
    }
    return MeasureAndWrite(global, *registry, features, t_start, takes, samples, &candidates);
  }

 private:
  // 1. and 2.: samples and targets from the training takes, then every candidate fitted.
  Status FitCandidates(const GlobalOptions& global, cl::ProgramRegistry& registry_ref,
                       const solver::LearnedFeatureOptions& features, std::vector<Candidate>* candidates_out,
                       json* takes_out, size_t* samples_out) {
    cl::ProgramRegistry* registry = &registry_ref;
    const int dim = solver::FeatureDimension(features);
    std::mt19937_64 rng(seed_);
    std::vector<Eigen::VectorXf> xs, ys;
    json& takes = *takes_out;
    // 1. Samples and targets.
    for (const std::string& path : train_) {
      HOLOCAP_ASSIGN_OR_RETURN(Take take, Take::Open(path, registry));
      HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh ref, take.Mesh(0));
      const DenseSurface dense = DenseSurface::Build(ref, 0.5f * features.voxel_m);
      std::vector<Eigen::Vector3f> dp, dn;
      dense.At(ref, &dp, &dn);
      const auto t_spec = std::chrono::steady_clock::now();
      const solver::OrientedSamples ref_samples = solver::VoxelSample(dp, dn, features.voxel_m);
      Result<solver::SpectralEmbedding> spec =
          solver::ComputeSpectralEmbedding(ref_samples.points, {.dimensions = dimensions_});
      if (!spec.ok()) return spec.status().WithContext(fmt::format("{}: spectral embedding of frame 0", path));
      const double spec_ms = MsSince(t_spec);
      // Each surface point takes the target of its nearest reference sample (rest pose, frame 0).
      const solver::LearnedPointGrid ref_grid(ref_samples.points, 4 * features.voxel_m);
      std::vector<int> vertex_sample(dp.size());
      std::vector<int> near;
      for (size_t v = 0; v < dp.size(); ++v) {
        ref_grid.Nearest(dp[v], 1, &near);
        vertex_sample[v] = near.empty() ? 0 : near[0];
      }
      const int stride = std::max(1, take.frames() / frames_per_take_);
      int64_t kept = 0;
      for (int f = 0; f < take.frames(); f += stride) {
        HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh mesh, take.Mesh(f));
        if (mesh.vertices.size() != ref.vertices.size())
          return InvalidArgumentError(fmt::format("{} frame {}: {} vertices, frame 0 has {}: the ground-truth meshes "
                                                  "must share one vertex order", path, f, mesh.vertices.size(),
                                                  ref.vertices.size()));
        HOLOCAP_ASSIGN_OR_RETURN(solver::DataCloud cloud, take.Cloud(f));
        dense.At(mesh, &dp, &dn);
        const solver::LearnedPointGrid gt_grid(dp, 2 * features.voxel_m);
        for (int side = 0; side < 2; ++side) {
          const solver::OrientedSamples s = side == 0
                                                ? solver::VoxelSample(dp, dn, features.voxel_m)
                                                : solver::VoxelSample(cloud.points, cloud.normals, features.voxel_m);
          Eigen::MatrixXf x;
          solver::ComputeLearnedFeatures(s, features, &x);
          std::vector<int> rows(s.points.size());
          for (size_t i = 0; i < rows.size(); ++i) rows[i] = static_cast<int>(i);
          std::shuffle(rows.begin(), rows.end(), rng);
          int taken = 0;
          for (int i : rows) {
            if (taken >= samples_per_frame_) break;
            int vertex = s.source[i];
            if (side == 1) {
              gt_grid.Nearest(s.points[i], 1, &near);
              if (near.empty() || (dp[near[0]] - s.points[i]).norm() > 2 * features.voxel_m) continue;
              vertex = near[0];
            }
            xs.push_back(x.row(i).transpose());
            ys.push_back(spec->coords.row(vertex_sample[vertex]).transpose());
            ++taken;
          }
          kept += taken;
        }
      }
      takes.push_back({{"take", path}, {"reference_samples", ref_samples.points.size()},
                       {"eigenvalues", std::vector<double>(spec->eigenvalues.data(), spec->eigenvalues.data() + dimensions_)},
                       {"eigen_iterations", spec->iterations}, {"spectral_ms", spec_ms}, {"samples", kept}});
      if (!global.quiet)
        std::fprintf(stderr, "train: %s: %zu reference samples, eigensolve %d iterations %.0f ms, %lld samples\n",
                     path.c_str(), ref_samples.points.size(), spec->iterations, spec_ms, static_cast<long long>(kept));
    }
    if (xs.size() < 100) return UnavailableError(fmt::format("train: only {} samples; give more or longer takes", xs.size()));
    Eigen::MatrixXf x(static_cast<Eigen::Index>(xs.size()), dim), y(static_cast<Eigen::Index>(ys.size()), dimensions_);
    for (size_t i = 0; i < xs.size(); ++i) {
      x.row(static_cast<Eigen::Index>(i)) = xs[i].transpose();
      y.row(static_cast<Eigen::Index>(i)) = ys[i].transpose();
    }

    // 2. Candidates.
    std::vector<Candidate>& candidates = *candidates_out;
    *samples_out = xs.size();
    if (model_ != "fourier") candidates.push_back({"linear", {.kind = solver::LearnedModelKind::kLinear, .seed = seed_}});
    if (model_ != "linear") {
      for (float bw : {2.0f, 4.0f})
        candidates.push_back({fmt::format("fourier-512-bw{}", bw),
                              {.kind = solver::LearnedModelKind::kFourier, .fourier_features = 512, .bandwidth = bw,
                               .seed = seed_}});
    }
    // The same bases refitted on each key surface against its own eigenmap at run time.
    const size_t offline = candidates.size();
    for (size_t c = 0; c < offline; ++c)
      if (candidates[c].name != "fourier-512-bw2") {
        Candidate online = candidates[c];
        online.name += "-on-key";
        online.online = true;
        candidates.push_back(online);
      }
    for (Candidate& c : candidates) {
      const auto t_fit = std::chrono::steady_clock::now();
      Result<solver::LearnedEmbeddingModel> m = solver::FitLearnedEmbeddingModel(x, y, features, c.fit);
      if (!m.ok()) return m.status().WithContext("fitting " + c.name);
      c.model = std::move(*m);
      c.model.fit_on_key = c.online;
      c.fit_ms = MsSince(t_fit);
      Eigen::MatrixXf pred;
      c.model.Evaluate(x, &pred);
      const double rmse = std::sqrt((pred - y).squaredNorm() / static_cast<double>(y.size()));
      if (!global.quiet) std::fprintf(stderr, "train: %s: fit %.0f ms, training RMSE %.3f (targets RMS 1)\n",
                                      c.name.c_str(), c.fit_ms, rmse);
      c.heldout["train_rmse"] = rmse;
    }
    // The shipped kind's coordinates next to the weighted descriptor (descriptor_weight).
    for (size_t c = 0, n = candidates.size(); c < n; ++c)
      if (candidates[c].name == "fourier-512-bw4")
        for (float w : {0.25f, 0.5f}) {
          Candidate both = candidates[c];
          both.name = fmt::format("fourier-512-bw4+descriptor-{}", w);
          both.model.descriptor_weight = w;
          candidates.push_back(both);
        }
    if (descriptor_baseline_) {
      // Reference point, not a learned model: the standardised descriptor itself as the "embedding"
      // (a linear model with W = [I 0]), i.e. plain descriptor matching under the same gates.
      Candidate c{"descriptor-baseline", {.kind = solver::LearnedModelKind::kLinear}};
      HOLOCAP_ASSIGN_OR_RETURN(c.model, solver::FitLearnedEmbeddingModel(x, y.leftCols(1), features, c.fit));
      c.model.weights = Eigen::MatrixXf::Identity(dim, dim + 1);
      HOLOCAP_RETURN_IF_ERROR(c.model.Validate());
      candidates.push_back(std::move(c));
    }
    return OkStatus();
  }

  // 3. and 4.: the candidates measured on the held-out takes; when training, the best written.
  Status MeasureAndWrite(const GlobalOptions& global, cl::ProgramRegistry& registry_ref,
                         const solver::LearnedFeatureOptions& features, std::chrono::steady_clock::time_point t_start,
                         const json& takes, size_t samples, std::vector<Candidate>* candidates_in) {
    cl::ProgramRegistry* registry = &registry_ref;
    std::vector<Candidate>& candidates = *candidates_in;
    // 3. Held-out measurement.
    std::vector<std::vector<EvalCounts>> counts(candidates.size(), std::vector<EvalCounts>(heldout_.size()));
    for (size_t h = 0; h < heldout_.size(); ++h) {
      HOLOCAP_ASSIGN_OR_RETURN(Take take, Take::Open(heldout_[h], registry));
      for (int k = 0; k + 15 < take.frames(); k += 8) {
        HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh key_mesh, take.Mesh(k));
        const DenseSurface dense = DenseSurface::Build(key_mesh, 0.5f * features.voxel_m);
        TriangleMesh key;  // the key surface points (vertices + barycentric fill)
        dense.At(key_mesh, &key.vertices, &key.normals);
        std::vector<solver::EmbeddedSamples> key_side(candidates.size());
        std::vector<solver::LearnedEmbeddingModel> fitted(candidates.size());
        for (size_t c = 0; c < candidates.size(); ++c) {
          const auto t_key = std::chrono::steady_clock::now();
          key_side[c] = solver::EmbedKeySurface(candidates[c].model, key.vertices, key.normals, &fitted[c]);
          counts[c][h].key_ms += MsSince(t_key);
          ++counts[c][h].keys;
        }
        for (int step : {5, 10, 15}) {
          HOLOCAP_ASSIGN_OR_RETURN(TriangleMesh gt_mesh, take.Mesh(k + step));
          TriangleMesh gt;
          dense.At(gt_mesh, &gt.vertices, &gt.normals);
          HOLOCAP_ASSIGN_OR_RETURN(solver::DataCloud cloud, take.Cloud(k + step));
          const solver::LearnedPointGrid cloud_grid(cloud.points, kVisibleM * 2);
          for (size_t c = 0; c < candidates.size(); ++c) {
            EvalCounts& e = counts[c][h];
            const solver::EmbeddedSamples& ks = key_side[c];
            const auto t_embed = std::chrono::steady_clock::now();
            const solver::EmbeddedSamples ds = solver::EmbedSurface(fitted[c], cloud.points, cloud.normals);
            e.embed_ms += MsSince(t_embed);
            solver::LearnedMatchOptions o = match_;
            o.ratio = 1.0f;                  // every mutual pair; the ratio sweep below filters
            o.consistency_radius_m = 0.0f;   // and then the consistency filter, over each ratio's pairs
            std::vector<solver::LearnedMatch> matches;
            solver::MatchEmbeddings(ks.samples.points, ks.samples.normals, ks.embedding, ds.samples.points,
                                    ds.samples.normals, ds.embedding, o, &matches);
            std::vector<EvalPair>& frame_pairs = e.pairs.emplace_back();
            for (const solver::LearnedMatch& m : matches) {
              const Eigen::Vector3f truth = gt.vertices[ks.samples.source[m.key]];
              const Eigen::Vector3f q = ds.samples.points[m.data];
              frame_pairs.push_back({m.ratio, (q - truth).norm() < kCorrectM, ks.samples.points[m.key], q});
            }
            std::vector<int> near;
            for (size_t i = 0; i < ks.samples.points.size(); ++i) {
              const Eigen::Vector3f truth = gt.vertices[ks.samples.source[i]];
              cloud_grid.Radius(truth, kVisibleM, &near);
              if (!near.empty()) ++e.visible;
            }
            // Baseline: the closest gated data sample (what the prediction source does).
            if (c == 0) {
              const solver::LearnedPointGrid dgrid(ds.samples.points, o.gate_m);
              for (size_t i = 0; i < ks.samples.points.size(); ++i) {
                dgrid.Radius(ks.samples.points[i], o.gate_m, &near);
                int best = -1;
                float bd = 1e9f;
                for (int d : near) {
                  if (!(ks.samples.normals[i].dot(ds.samples.normals[d]) > o.normal_gate)) continue;
                  const float dd = (ds.samples.points[d] - ks.samples.points[i]).squaredNorm();
                  if (dd < bd) bd = dd, best = d;
                }
                if (best < 0) continue;
                ++e.closest_pairs;
                if ((ds.samples.points[best] - gt.vertices[ks.samples.source[i]]).norm() < kCorrectM) ++e.closest_correct;
              }
            }
            ++e.frames;
          }
        }
      }
    }
    const float default_ratio = solver::LearnedMatchOptions{}.ratio;
    const std::vector<float> ratios = {0.5f, 0.6f, 0.7f, 0.8f, 0.85f, 0.9f, 0.95f, 1.0f};
    for (size_t c = 0; c < candidates.size(); ++c) {
      json per_take = json::array();
      double prec_sum = 0, pairs_sum = 0;
      for (size_t h = 0; h < heldout_.size(); ++h) {
        const EvalCounts& e = counts[c][h];
        json table = json::array();
        for (float r : ratios) {
          int64_t n = 0, good = 0;
          std::vector<Eigen::Vector3f> kp, dp;
          std::vector<int> subset;  // the frame's pairs under this ratio
          std::vector<solver::LearnedMatch> pairs;  // pair i of the subset: key i, data i
          for (const std::vector<EvalPair>& frame : e.pairs) {
            kp.clear();
            dp.clear();
            subset.clear();
            pairs.clear();
            for (size_t i = 0; i < frame.size(); ++i)
              if (frame[i].ratio < r || r >= 1.0f) {
                const int at = static_cast<int>(subset.size());
                pairs.push_back({at, at, frame[i].ratio});
                subset.push_back(static_cast<int>(i));
                kp.push_back(frame[i].key);
                dp.push_back(frame[i].data);
              }
            solver::FilterConsistentMatches(kp, dp, match_, &pairs);
            for (const solver::LearnedMatch& m : pairs) ++n, good += frame[subset[m.key]].correct;
          }
          const double precision = n > 0 ? static_cast<double>(good) / n : 0.0;
          const double recall = e.visible > 0 ? static_cast<double>(good) / e.visible : 0.0;
          table.push_back({{"ratio", r}, {"pairs_per_frame", static_cast<double>(n) / std::max(1, e.frames)},
                           {"precision", precision}, {"recall", recall}});
          if (r == default_ratio) {
            prec_sum += precision;
            pairs_sum += static_cast<double>(n) / std::max(1, e.frames);
          }
        }
        json t = {{"take", heldout_[h]}, {"frames", e.frames}, {"table", table},
                  {"data_embed_ms_per_frame", e.embed_ms / std::max(1, e.frames)},
                  {"key_embed_ms", e.key_ms / std::max(1, e.keys)}};
        if (c == 0)
          t["closest_point_baseline"] = {
              {"pairs_per_frame", static_cast<double>(e.closest_pairs) / std::max(1, e.frames)},
              {"precision", e.closest_pairs > 0 ? static_cast<double>(e.closest_correct) / e.closest_pairs : 0.0}};
        per_take.push_back(t);
      }
      candidates[c].precision = prec_sum / heldout_.size();
      candidates[c].pairs_per_frame = pairs_sum / heldout_.size();
      candidates[c].heldout["takes"] = per_take;
    }
    // 4. Choice: best mean held-out precision at the default ratio among candidates with ≥ 200
    // pairs per frame (else the best precision overall).
    size_t chosen = 0;
    auto better = [&](size_t a, size_t b) {
      const bool ea = candidates[a].pairs_per_frame >= 200, eb = candidates[b].pairs_per_frame >= 200;
      if (ea != eb) return ea;
      return candidates[a].precision > candidates[b].precision;
    };
    for (size_t c = 1; c < candidates.size(); ++c)
      if (candidates[c].name != "descriptor-baseline" && better(c, chosen)) chosen = c;
    json deepdeform;
    if (!deepdeform_.empty()) {
      HOLOCAP_ASSIGN_OR_RETURN(deepdeform, EvaluateDeepDeform(candidates));
      for (const json& row : deepdeform["candidates"])
        std::printf("train: DeepDeform %s: %s: %d pairs on annotated pixels, 3D EPE median %.1f mm / mean %.1f mm, "
                    "2D EPE median %.1f px, %.3f within 3 cm\n", deepdeform_.c_str(), row["name"].get<std::string>().c_str(),
                    row["pairs"].get<int>(), row["epe3d_median_mm"].get<double>(), row["epe3d_mean_mm"].get<double>(),
                    row["epe2d_median_px"].get<double>(), row["within_3cm"].get<double>());
    }
    if (!out_.empty()) {
      if (!std::filesystem::path(out_).parent_path().empty())
        std::filesystem::create_directories(std::filesystem::path(out_).parent_path());
      HOLOCAP_RETURN_IF_ERROR(solver::SaveLearnedEmbeddingModel(candidates[chosen].model, out_));
    }

    json report = {{"format", "holocap-train-correspondences"}, {"version", 1}, {"seed", seed_},
                   {"train", takes}, {"heldout", heldout_}, {"samples", samples},
                   {"feature_dim", solver::FeatureDimension(features)}, {"dimensions", dimensions_},
                   {"chosen", candidates[chosen].name}, {"default_ratio", default_ratio}, {"out", out_},
                   {"evaluated", evaluate_},
                   {"consistency", {{"radius_m", match_.consistency_radius_m}, {"tol_m", match_.consistency_tol_m},
                                    {"rel", match_.consistency_rel}, {"support", match_.consistency_support}}},
                   {"out_bytes", out_.empty() ? 0 : std::filesystem::file_size(out_)}, {"total_ms", MsSince(t_start)},
                   {"deepdeform", deepdeform}};
    for (const Candidate& c : candidates)
      report["candidates"].push_back({{"name", c.name}, {"fit_ms", c.fit_ms}, {"precision", c.precision},
                                      {"pairs_per_frame", c.pairs_per_frame}, {"heldout", c.heldout}});
    for (const Candidate& c : candidates) {
      std::printf("train: %-18s held-out precision %.3f at %.0f pairs/frame (ratio < %.2f)%s\n", c.name.c_str(),
                  c.precision, c.pairs_per_frame, default_ratio, &c == &candidates[chosen] ? "  <- chosen" : "");
      for (const json& t : c.heldout["takes"]) {
        std::printf("  %s (%d frame pairs):\n", t["take"].get<std::string>().c_str(), t["frames"].get<int>());
        for (const json& row : t["table"])
          std::printf("    ratio < %.2f: %7.1f pairs/frame, precision %.3f, recall %.3f\n", row["ratio"].get<double>(),
                      row["pairs_per_frame"].get<double>(), row["precision"].get<double>(), row["recall"].get<double>());
        if (t.contains("closest_point_baseline"))
          std::printf("    closest-point baseline: %.1f pairs/frame, precision %.3f\n",
                      t["closest_point_baseline"]["pairs_per_frame"].get<double>(),
                      t["closest_point_baseline"]["precision"].get<double>());
      }
    }
    if (!out_.empty())
      std::printf("train: wrote %s (%s, %ju bytes), %.1f s\n", out_.c_str(), candidates[chosen].name.c_str(),
                  static_cast<uintmax_t>(std::filesystem::file_size(out_)), MsSince(t_start) / 1e3);
    else
      std::printf("train: measured %s, %.1f s\n", evaluate_.c_str(), MsSince(t_start) / 1e3);
    if (!report_.empty()) {
      std::ofstream f(report_);
      f << report.dump(2) << "\n";
      if (!f) return DataLossError(fmt::format("--report {}: could not write", report_));
    }
    return OkStatus();
  }

  // Matches from the first to the second depth frame of a DeepDeform sequence (identity
  // prediction, default gates), scored against the annotated scene flow (3D) and optical flow (2D).
  Result<json> EvaluateDeepDeform(const std::vector<Candidate>& candidates) const {
    const std::filesystem::path dir(deepdeform_);
    std::filesystem::path sflow, oflow;
    for (const auto& e : std::filesystem::directory_iterator(dir / "scene_flow"))
      if (e.path().extension() == ".sflow") sflow = e.path();
    for (const auto& e : std::filesystem::directory_iterator(dir / "optical_flow"))
      if (e.path().extension() == ".oflow") oflow = e.path();
    if (sflow.empty() || oflow.empty())
      return NotFoundError(fmt::format("--deepdeform {}: needs scene_flow/*.sflow and optical_flow/*.oflow", deepdeform_));
    // shirt_AAAAAA_BBBBBB.sflow → frames AAAAAA and BBBBBB.
    const std::string stem = sflow.stem().string();
    const std::string a = stem.substr(stem.size() - 13, 6), b = stem.substr(stem.size() - 6, 6);
    Eigen::Matrix3d k = Eigen::Matrix3d::Identity();
    {
      std::ifstream f(dir / "intrinsics.txt");
      double m[16];
      for (double& x : m) f >> x;
      if (!f) return DataLossError(fmt::format("--deepdeform {}: intrinsics.txt is not a 4×4 matrix", deepdeform_));
      k << m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10];
    }
    HOLOCAP_ASSIGN_OR_RETURN(DepthCloud src, BackProject(dir / "depth" / (a + ".png"), k));
    HOLOCAP_ASSIGN_OR_RETURN(DepthCloud dst, BackProject(dir / "depth" / (b + ".png"), k));
    int w = 0, h = 0, ch = 0, w2 = 0, h2 = 0, ch2 = 0;
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<float> sf, ReadFlow(sflow, &w, &h, &ch));
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<float> of, ReadFlow(oflow, &w2, &h2, &ch2));
    if (ch != 3 || ch2 != 2 || w != w2 || h != h2)
      return DataLossError(fmt::format("--deepdeform {}: flow files of unexpected shape", deepdeform_));
    const size_t plane = static_cast<size_t>(w) * h;
    json out = {{"sequence", deepdeform_}, {"frames", {a, b}}, {"source_points", src.points.size()},
                {"target_points", dst.points.size()}};
    std::vector<const Candidate*> list;
    for (const Candidate& c : candidates) list.push_back(&c);
    list.push_back(nullptr);  // closest-point baseline
    for (const Candidate* c : list) {
      const solver::LearnedEmbeddingModel& base = c ? c->model : candidates.front().model;
      solver::LearnedEmbeddingModel fitted;
      const solver::EmbeddedSamples ks = solver::EmbedKeySurface(base, src.points, src.normals, &fitted);
      const solver::EmbeddedSamples ds = solver::EmbedSurface(fitted, dst.points, dst.normals);
      const solver::LearnedMatchOptions o = match_;  // the default gates and ratio, the measurement's filter
      std::vector<std::pair<int, int>> pairs;  // key sample, data sample
      if (c != nullptr) {
        std::vector<solver::LearnedMatch> m;
        solver::MatchEmbeddings(ks.samples.points, ks.samples.normals, ks.embedding, ds.samples.points,
                                ds.samples.normals, ds.embedding, o, &m);
        for (const solver::LearnedMatch& x : m) pairs.push_back({x.key, x.data});
      } else {
        const solver::LearnedPointGrid grid(ds.samples.points, o.gate_m);
        std::vector<int> near;
        for (size_t i = 0; i < ks.samples.points.size(); ++i) {
          grid.Radius(ks.samples.points[i], o.gate_m, &near);
          int best = -1;
          float bd = 1e9f;
          for (int d : near)
            if (ks.samples.normals[i].dot(ds.samples.normals[d]) > o.normal_gate &&
                (ds.samples.points[d] - ks.samples.points[i]).squaredNorm() < bd)
              bd = (ds.samples.points[d] - ks.samples.points[i]).squaredNorm(), best = d;
          if (best >= 0) pairs.push_back({static_cast<int>(i), best});
        }
      }
      std::vector<double> e3, e2;
      for (const auto& [ki, di] : pairs) {
        const Eigen::Vector2i px = src.pixels[ks.samples.source[ki]];
        const size_t at = static_cast<size_t>(px.y()) * w + px.x();
        const Eigen::Vector3f flow(sf[at], sf[plane + at], sf[2 * plane + at]);
        if (!flow.allFinite()) continue;
        const Eigen::Vector3f truth = src.points[ks.samples.source[ki]] + flow;
        const Eigen::Vector3f q = ds.samples.points[di];
        e3.push_back(1e3 * (q - truth).norm());
        const Eigen::Vector2d proj(k(0, 0) * q.x() / q.z() + k(0, 2), k(1, 1) * q.y() / q.z() + k(1, 2));
        const Eigen::Vector2d want(px.x() + of[at], px.y() + of[plane + at]);
        e2.push_back((proj - want).norm());
      }
      auto median = [](std::vector<double> v) {
        if (v.empty()) return 0.0;
        std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
        return v[v.size() / 2];
      };
      double mean = 0;
      int within = 0;
      for (double x : e3) mean += x, within += x < 1e3 * kCorrectM;
      mean /= std::max<size_t>(1, e3.size());
      out["candidates"].push_back({{"name", c ? c->name : "closest-point-baseline"},
                                   {"pairs", static_cast<int>(e3.size())},
                                   {"all_pairs", static_cast<int>(pairs.size())},
                                   {"epe3d_median_mm", median(e3)}, {"epe3d_mean_mm", mean},
                                   {"epe2d_median_px", median(e2)},
                                   {"within_3cm", e3.empty() ? 0.0 : static_cast<double>(within) / e3.size()}});
    }
    return out;
  }

  std::vector<std::string> train_, heldout_;
  std::string out_, evaluate_;
  solver::LearnedMatchOptions match_;  // the measurement's consistency filter (ratio and gates: defaults)
  uint64_t seed_ = 1;
  int frames_per_take_ = 6;
  int samples_per_frame_ = 3000;
  int dimensions_ = 12;
  std::string model_ = "all";
  std::string report_;
  float radius_m_ = 0.20f;
  std::string deepdeform_;
  bool descriptor_baseline_ = false;
};

}  // namespace

std::unique_ptr<Command> AddTrainCommand(CLI::App& app) { return std::make_unique<TrainCommand>(app); }

}  // namespace holocap::server
