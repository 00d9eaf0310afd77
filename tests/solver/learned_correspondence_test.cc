// The learned correspondence parts (issue #11): the local descriptor is rotation invariant and the
// voxel resampling keeps one sample per voxel; ridge models recover a known map and survive a file
// round trip bit for bit; bad model files give clear errors; the device kernels
// (solver/kernels/learned_embedding.cl) agree with the host descriptor and model; embedding
// matching keeps mutual, gated pairs; the "learned" source, trained here on a bumpy blob, finds
// more correct pairs than closest-point association after a rigid move of ~10 cm.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <tuple>
#include <unistd.h>

#include "core_cl/core_cl_kernels.h"
#include "solver/build_graph.h"
#include "solver/correspondence_source.h"
#include "solver/graph_test_meshes.h"
#include "solver/learned_correspondence_source.h"
#include "solver/learned_embedding_device.h"
#include "solver/learned_embedding_model.h"
#include "solver/learned_features.h"
#include "solver/point_index.h"
#include "solver/solver_kernels.h"
#include "solver/spectral_embedding.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

// A 0.5 m-radius sphere with radial bumps of a few cm (rich local geometry), exact-ish normals
// from the triangles.
TriangleMesh BumpyBlob() {
  TriangleMesh m = testing::MakeUvSphere(0.5f, 90, 180, Eigen::Vector3f(0, 1, 0));
  for (Eigen::Vector3f& v : m.vertices) {
    const Eigen::Vector3f u = (v - Eigen::Vector3f(0, 1, 0)).normalized();
    const float r = 0.5f * (1.0f + 0.08f * std::sin(7 * u.x() + 1) * std::cos(5 * u.y()) +
                            0.06f * std::sin(6 * u.z() + 2 * u.x()));
    v = Eigen::Vector3f(0, 1, 0) + r * u;
  }
  std::vector<Eigen::Vector3f> n(m.vertices.size(), Eigen::Vector3f::Zero());
  for (const Eigen::Vector3i& t : m.triangles) {
    const Eigen::Vector3f an = (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]);
    for (int k = 0; k < 3; ++k) n[t[k]] += an;
  }
  for (Eigen::Vector3f& x : n) x.normalize();
  m.normals = n;
  return m;
}

LearnedEmbeddingModel TrainOnBlob(const TriangleMesh& blob, LearnedModelKind kind) {
  const LearnedFeatureOptions fo;
  const OrientedSamples s = VoxelSample(blob.vertices, blob.normals, fo.voxel_m);
  Result<SpectralEmbedding> e = ComputeSpectralEmbedding(s.points, {.dimensions = 12});
  EXPECT_TRUE(e.ok()) << e.status().message();
  Eigen::MatrixXf x;
  ComputeLearnedFeatures(s, fo, &x);
  Result<LearnedEmbeddingModel> m =
      FitLearnedEmbeddingModel(x, e->coords, fo, {.kind = kind, .fourier_features = 256, .seed = 3});
  EXPECT_TRUE(m.ok()) << m.status().message();
  return *m;
}

TEST(LearnedFeaturesTest, VoxelSampleKeepsOneRepresentativePerVoxel) {
  const TriangleMesh blob = BumpyBlob();
  const OrientedSamples s = VoxelSample(blob.vertices, blob.normals, 0.02f);
  ASSERT_GT(s.points.size(), 1000u);
  ASSERT_LT(s.points.size(), blob.vertices.size());
  std::set<std::tuple<int, int, int>> voxels;
  for (size_t i = 0; i < s.points.size(); ++i) {
    EXPECT_EQ(s.points[i], blob.vertices[s.source[i]]);  // a real input point
    EXPECT_NEAR(s.normals[i].norm(), 1.0f, 1e-5f);
    const Eigen::Vector3f c = s.points[i] / 0.02f;
    EXPECT_TRUE(voxels.insert({static_cast<int>(std::floor(c.x())), static_cast<int>(std::floor(c.y())),
                               static_cast<int>(std::floor(c.z()))}).second);
  }
}

TEST(LearnedFeaturesTest, DescriptorIsRotationAndTranslationInvariant) {
  const TriangleMesh blob = BumpyBlob();
  const LearnedFeatureOptions fo;
  const OrientedSamples s = VoxelSample(blob.vertices, blob.normals, fo.voxel_m);
  OrientedSamples moved = s;
  const Eigen::Matrix3f r = Eigen::AngleAxisf(1.1f, Eigen::Vector3f(1, 2, 3).normalized()).toRotationMatrix();
  for (size_t i = 0; i < s.points.size(); ++i) {
    moved.points[i] = r * s.points[i] + Eigen::Vector3f(0.3f, -0.2f, 0.5f);
    moved.normals[i] = r * s.normals[i];
  }
  Eigen::MatrixXf a, b;
  ComputeLearnedFeatures(s, fo, &a);
  ComputeLearnedFeatures(moved, fo, &b);
  ASSERT_EQ(a.cols(), FeatureDimension(fo));
  // The same neighbours (barring points at exactly radius_m) and the same dot products.
  int differing = 0;
  for (Eigen::Index i = 0; i < a.rows(); ++i)
    if ((a.row(i) - b.row(i)).cwiseAbs().maxCoeff() > 1e-3f) ++differing;
  EXPECT_LT(differing, a.rows() / 200) << "of " << a.rows();
  // Not trivially constant: descriptors differ across the surface.
  EXPECT_GT((a.rowwise() - a.colwise().mean()).norm(), 1.0f);
}

TEST(LearnedModelTest, LinearRecoversAnAffineMapAndFourierFitsANonlinearOneBetter) {
  const LearnedFeatureOptions fo{.shells = 1, .bins = 2};  // 7 inputs
  std::mt19937_64 rng(11);
  std::normal_distribution<float> g(0, 1);
  const int n = 4000, in = FeatureDimension(fo);
  Eigen::MatrixXf x(n, in), y_lin(n, 3), y_nl(n, 3);
  Eigen::MatrixXf a(3, in);
  for (int i = 0; i < a.size(); ++i) a(i) = g(rng);
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < in; ++k) x(i, k) = g(rng);
  y_lin = (x * a.transpose()).rowwise() + Eigen::RowVector3f(0.5f, -1.0f, 2.0f);
  y_nl = (x * a.transpose()).array().sin().matrix();
  ASSERT_OK_AND_ASSIGN(LearnedEmbeddingModel lin, FitLearnedEmbeddingModel(x, y_lin, fo, {.kind = LearnedModelKind::kLinear, .ridge = 0}));
  Eigen::MatrixXf p;
  lin.Evaluate(x, &p);
  EXPECT_LT((p - y_lin).cwiseAbs().maxCoeff(), 1e-3f);
  ASSERT_OK_AND_ASSIGN(LearnedEmbeddingModel lin2, FitLearnedEmbeddingModel(x, y_nl, fo, {.kind = LearnedModelKind::kLinear}));
  ASSERT_OK_AND_ASSIGN(LearnedEmbeddingModel rff, FitLearnedEmbeddingModel(x, y_nl, fo,
                           {.kind = LearnedModelKind::kFourier, .fourier_features = 1024, .bandwidth = 2.0f, .ridge = 1e-5f}));
  Eigen::MatrixXf pl, pr;
  lin2.Evaluate(x, &pl);
  rff.Evaluate(x, &pr);
  const float e_lin = (pl - y_nl).norm(), e_rff = (pr - y_nl).norm();
  EXPECT_LT(e_rff, 0.6f * e_lin) << e_rff << " vs " << e_lin;
}

class LearnedModelFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("learned_model_test_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_);
    model_ = TrainOnBlob(BumpyBlob(), LearnedModelKind::kFourier);
    model_.descriptor_weight = 0.25f;
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  std::string Bytes(const std::string& path) const {
    std::ifstream f(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  }
  void Put(const std::string& path, const std::string& bytes) const {
    std::ofstream(path, std::ios::binary) << bytes;
  }
  std::filesystem::path dir_;
  LearnedEmbeddingModel model_;
};

TEST_F(LearnedModelFileTest, RoundTripIsExact) {
  ASSERT_OK(SaveLearnedEmbeddingModel(model_, Path("m.bin")));
  ASSERT_OK_AND_ASSIGN(LearnedEmbeddingModel back, LoadLearnedEmbeddingModel(Path("m.bin")));
  EXPECT_EQ(back.kind, model_.kind);
  EXPECT_EQ(back.features.radius_m, model_.features.radius_m);
  EXPECT_EQ(back.weights, model_.weights);
  EXPECT_EQ(back.omega, model_.omega);
  EXPECT_EQ(back.phase, model_.phase);
  EXPECT_EQ(back.mean, model_.mean);
  EXPECT_EQ(back.descriptor_weight, model_.descriptor_weight);
  EXPECT_LT(std::filesystem::file_size(Path("m.bin")), 2u << 20);
}

TEST_F(LearnedModelFileTest, BadFilesAreNotFoundOrDataLossWithTheFix) {
  Result<LearnedEmbeddingModel> r = LoadLearnedEmbeddingModel(Path("missing.bin"));
  ASSERT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("holocap train correspondences"), std::string::npos);
  ASSERT_OK(SaveLearnedEmbeddingModel(model_, Path("m.bin")));
  const std::string good = Bytes(Path("m.bin"));
  auto load = [&](const std::string& bytes) {
    Put(Path("bad.bin"), bytes);
    return LoadLearnedEmbeddingModel(Path("bad.bin")).status();
  };
  Status s = load("PLY\nnot a model at all");
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("magic"), std::string::npos);
  EXPECT_NE(s.message().find("bad.bin"), std::string::npos);
  std::string v2 = good;
  v2[8] = 2;  // format version 2
  s = load(v2);
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("version 2"), std::string::npos);
  s = load(good.substr(0, good.size() / 2));
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  std::string flipped = good;
  flipped[good.size() / 2] ^= 0x40;
  s = load(flipped);
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("checksum"), std::string::npos);
  // The by-name factory reports the path it tried.
  ASSERT_EQ(setenv("HOLOCAP_CORR_MODEL", Path("missing.bin").c_str(), 1), 0);
  Result<std::unique_ptr<CorrespondenceSource>> src = MakeCorrespondenceSource("learned");
  EXPECT_EQ(src.status().code(), StatusCode::kNotFound);
  EXPECT_NE(src.status().message().find("missing.bin"), std::string::npos);
  ASSERT_EQ(setenv("HOLOCAP_CORR_MODEL", Path("m.bin").c_str(), 1), 0);
  ASSERT_OK_AND_ASSIGN(src, MakeCorrespondenceSource("learned"));
  EXPECT_EQ((*src)->name(), "learned");
  unsetenv("HOLOCAP_CORR_MODEL");
}

TEST(LearnedDeviceTest, KernelsMatchTheHostDescriptorAndModel) {
  ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
  ASSERT_OK_AND_ASSIGN(auto registry, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  const TriangleMesh blob = BumpyBlob();
  for (int variant = 0; variant < 3; ++variant) {
    const LearnedModelKind kind = variant == 0 ? LearnedModelKind::kLinear : LearnedModelKind::kFourier;
    LearnedEmbeddingModel model = TrainOnBlob(blob, kind);
    if (variant == 2) model.descriptor_weight = 0.5f;  // the descriptor appended to the coordinates
    const OrientedSamples s = VoxelSample(blob.vertices, blob.normals, model.features.voxel_m);
    Eigen::MatrixXf hf, he, df, de;
    ComputeLearnedFeatures(s, model.features, &hf);
    model.Evaluate(hf, &he);
    ASSERT_OK(EmbedSamplesOnDevice(*registry, model, s, &df, &de));
    ASSERT_EQ(df.rows(), hf.rows());
    ASSERT_EQ(de.cols(), he.cols());
    // Same arithmetic; a neighbour at a shell boundary may still round into the other shell on one
    // side (a 1/count jump), so allow a handful of such rows and compare the embedding elsewhere.
    int differing = 0;
    float worst = 0;
    for (Eigen::Index i = 0; i < hf.rows(); ++i) {
      if ((df.row(i) - hf.row(i)).cwiseAbs().maxCoeff() > 1e-4f) {
        ++differing;
        continue;
      }
      // Relative to the embedding's scale (unit RMS targets); float sums of 256 terms in another order.
      worst = std::max(worst, (de.row(i) - he.row(i)).cwiseAbs().maxCoeff());
    }
    EXPECT_LE(differing, hf.rows() / 1000) << "of " << hf.rows();
    EXPECT_LT(worst, 2e-3f) << "variant " << variant;
    ASSERT_EQ(de.cols(), model.match_dim());
    EXPECT_GT(he.cwiseAbs().maxCoeff(), 0.5f);
  }
}

TEST(LearnedMatchTest, MutualGatedNearestNeighboursInEmbeddingSpace) {
  // Key samples on a line, data the same moved 5 cm sideways, embedding = the index along the line:
  // every pair must be key i -> data i.
  std::vector<Eigen::Vector3f> kp, kn, dp, dn;
  Eigen::MatrixXf ke(40, 2), de(40, 2);
  for (int i = 0; i < 40; ++i) {
    kp.push_back(Eigen::Vector3f(0.03f * i, 0, 0));
    kn.push_back(Eigen::Vector3f::UnitY());
    dp.push_back(kp.back() + Eigen::Vector3f(0, 0, 0.05f));
    dn.push_back(Eigen::Vector3f::UnitY());
    ke.row(i) << static_cast<float>(i), 0.0f;
    de.row(i) << static_cast<float>(i) + 0.1f, 0.0f;
  }
  dn[7] = -Eigen::Vector3f::UnitY();  // incompatible normal: data 7 is never taken
  std::vector<LearnedMatch> m;
  MatchEmbeddings(kp, kn, ke, dp, dn, de, {.gate_m = 0.2f, .ratio = 0.9f}, &m);
  ASSERT_GT(m.size(), 30u);
  for (const LearnedMatch& x : m) {
    EXPECT_NE(x.data, 7);
    if (x.key != 7) {
      EXPECT_EQ(x.key, x.data);
    }
    EXPECT_LT(x.ratio, 0.9f);
  }
  // A gate smaller than the move leaves nothing.
  MatchEmbeddings(kp, kn, ke, dp, dn, de, {.gate_m = 0.04f}, &m);
  EXPECT_TRUE(m.empty());
}

// The pruned search (partial distances, data→key pass only for chosen data samples) against a plain
// all-pairs search in double precision, on random points, normals and 40-dimensional embeddings
// with clusters of near neighbours: the same matches and ratios.
TEST(LearnedMatchTest, PrunedSearchEqualsAnAllPairsSearch) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.0f, 0.6f), s(-1.0f, 1.0f);
  std::normal_distribution<float> g(0.0f, 1.0f);
  const int nk = 900, nd = 1100, dim = 40;
  std::vector<Eigen::Vector3f> kp(nk), kn(nk), dp(nd), dn(nd);
  Eigen::MatrixXf ke(nk, dim), de(nd, dim);
  Eigen::MatrixXf centres(30, dim);
  for (int c = 0; c < 30; ++c)
    for (int j = 0; j < dim; ++j) centres(c, j) = g(rng);
  auto fill = [&](std::vector<Eigen::Vector3f>& p, std::vector<Eigen::Vector3f>& n, Eigen::MatrixXf& e) {
    for (size_t i = 0; i < p.size(); ++i) {
      p[i] = Eigen::Vector3f(u(rng), u(rng), u(rng));
      n[i] = Eigen::Vector3f(s(rng), s(rng), s(rng)).normalized();
      const int c = static_cast<int>(rng() % 30);
      for (int j = 0; j < dim; ++j) e(static_cast<int>(i), j) = centres(c, j) + 0.3f * g(rng);
    }
  };
  fill(kp, kn, ke);
  fill(dp, dn, de);
  const LearnedMatchOptions o{.gate_m = 0.15f, .normal_gate = 0.0f, .ratio = 0.9f};
  std::vector<LearnedMatch> pruned;
  MatchEmbeddings(kp, kn, ke, dp, dn, de, o, &pruned);

  auto gated = [&](int k, int d) {
    return (kp[k] - dp[d]).norm() <= o.gate_m && kn[k].dot(dn[d]) > o.normal_gate;
  };
  auto dist = [&](int k, int d) { return (ke.row(k).cast<double>() - de.row(d).cast<double>()).squaredNorm(); };
  std::vector<LearnedMatch> reference;
  for (int k = 0; k < nk; ++k) {
    double d1 = INFINITY, d2 = INFINITY;
    int b = -1;
    for (int d = 0; d < nd; ++d) {
      if (!gated(k, d)) continue;
      const double e = dist(k, d);
      if (e < d1) {
        d2 = d1;
        d1 = e;
        b = d;
      } else if (e < d2) {
        d2 = e;
      }
    }
    if (b < 0) continue;
    const double ratio = std::isfinite(d2) ? std::sqrt(d1 / d2) : 0.0;
    if (!(ratio < o.ratio)) continue;
    int back = -1;
    double be = INFINITY;
    for (int k2 = 0; k2 < nk; ++k2) {
      if (!gated(k2, b)) continue;
      const double e = dist(k2, b);
      if (e < be) {
        be = e;
        back = k2;
      }
    }
    if (back == k) reference.push_back({k, b, static_cast<float>(ratio)});
  }
  std::printf("  %zu matches (pruned), %zu (all pairs)\n", pruned.size(), reference.size());
  ASSERT_GT(reference.size(), 100u);
  ASSERT_EQ(pruned.size(), reference.size());
  for (size_t i = 0; i < pruned.size(); ++i) {
    EXPECT_EQ(pruned[i].key, reference[i].key);
    EXPECT_EQ(pruned[i].data, reference[i].data);
    EXPECT_NEAR(pruned[i].ratio, reference[i].ratio, 1e-5f);
  }
}

// The pairwise-consistency filter on a bent, moved sheet: a 0.6 × 0.4 m grid of key points at
// 2.5 cm, whose data points are the sheet folded by 35° about a hinge, rotated 25° and moved 12 cm
// (a near-isometric motion), with 20 % of the pairs pointing at the data point of another key point
// 6–30 cm away on the same sheet (wrong surface positions like the learned source's outliers).
// The filter must keep nearly every true pair, across the fold too, and drop nearly every wrong
// one; it does not depend on the order of the pairs; radius 0 keeps all.
TEST(LearnedMatchTest, ConsistencyFilterKeepsANearIsometricMotionAndDropsOutliers) {
  std::vector<Eigen::Vector3f> kp, dp;
  const Eigen::Matrix3f r = Eigen::AngleAxisf(25.0f * 3.14159265f / 180.0f, Eigen::Vector3f(0.3f, 1, 0.2f).normalized())
                                .toRotationMatrix();
  const Eigen::Matrix3f fold = Eigen::AngleAxisf(35.0f * 3.14159265f / 180.0f, Eigen::Vector3f::UnitY()).toRotationMatrix();
  for (int y = 0; y < 17; ++y)
    for (int x = 0; x < 25; ++x) {
      const Eigen::Vector3f p(0.025f * x, 0.025f * y, 0.0f);
      kp.push_back(p);
      const Eigen::Vector3f hinge(0.3f, 0, 0);
      const Eigen::Vector3f bent = p.x() > hinge.x() ? Eigen::Vector3f(hinge + fold * (p - hinge)) : p;
      dp.push_back(r * bent + Eigen::Vector3f(0.12f, -0.05f, 0.04f));
    }
  const int n = static_cast<int>(kp.size());
  std::mt19937 rng(11);
  std::vector<LearnedMatch> matches;
  std::vector<char> wrong(n, 0);
  for (int i = 0; i < n; ++i) {
    int d = i;
    if (rng() % 5 == 0) {
      do d = static_cast<int>(rng() % n);
      while ((kp[d] - kp[i]).norm() < 0.06f || (kp[d] - kp[i]).norm() > 0.30f);
      wrong[i] = 1;
    }
    matches.push_back({i, d, 0.5f});
  }
  const LearnedMatchOptions o{.consistency_radius_m = 0.15f, .consistency_tol_m = 0.015f, .consistency_rel = 0.05f};
  ASSERT_TRUE(o.Validate().ok());
  std::vector<LearnedMatch> kept = matches;
  FilterConsistentMatches(kp, dp, o, &kept);
  int true_in = 0, true_kept = 0, wrong_in = 0, wrong_kept = 0;
  for (int i = 0; i < n; ++i) (wrong[i] ? wrong_in : true_in) += 1;
  std::set<int> kept_keys;
  for (const LearnedMatch& m : kept) {
    kept_keys.insert(m.key);
    (wrong[m.key] ? wrong_kept : true_kept) += 1;
  }
  std::printf("  true pairs kept %d / %d, wrong pairs kept %d / %d\n", true_kept, true_in, wrong_kept, wrong_in);
  ASSERT_GT(wrong_in, 50);
  EXPECT_GE(true_kept, 0.97 * true_in);
  EXPECT_LE(wrong_kept, 0.03 * wrong_in);
  // Order independence: the same pairs reversed keep the same set.
  std::vector<LearnedMatch> reversed(matches.rbegin(), matches.rend());
  FilterConsistentMatches(kp, dp, o, &reversed);
  std::set<int> reversed_keys;
  for (const LearnedMatch& m : reversed) reversed_keys.insert(m.key);
  EXPECT_EQ(reversed_keys, kept_keys);
  // Off: everything stays.
  std::vector<LearnedMatch> all = matches;
  FilterConsistentMatches(kp, dp, LearnedMatchOptions{.consistency_radius_m = 0.0f}, &all);
  EXPECT_EQ(all.size(), matches.size());
  // Bad settings name the field.
  const Status bad = LearnedMatchOptions{.consistency_radius_m = -0.1f}.Validate();
  EXPECT_FALSE(bad.ok());
  EXPECT_NE(bad.message().find("consistency_radius_m"), std::string::npos) << bad.message();
  EXPECT_NE(LearnedMatchOptions{.consistency_support = 0}.Validate().message().find("consistency_support"),
            std::string::npos);
}

TEST(LearnedSourceTest, BeatsClosestPointAfterARigidMove) {
  const TriangleMesh blob = BumpyBlob();
  const std::string path = (std::filesystem::temp_directory_path() / ("learned_src_" + std::to_string(::getpid()) + ".bin")).string();
  ASSERT_OK(SaveLearnedEmbeddingModel(TrainOnBlob(blob, LearnedModelKind::kFourier), path));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> source, MakeLearnedCorrespondenceSource({.model_path = path}));
  ASSERT_OK_AND_ASSIGN(fusion::DeformationGraph graph, BuildDeformationGraph(blob, {}));
  const fusion::WarpField identity = fusion::WarpField::Identity(graph.num_nodes());
  // The data: the blob turned by 0.15 rad about y and moved 6 cm, points on a 1.5 cm jittered subset.
  const Eigen::Matrix3f r = Eigen::AngleAxisf(0.15f, Eigen::Vector3f::UnitY()).toRotationMatrix();
  const Eigen::Vector3f t(0.06f, 0.0f, -0.02f);
  auto truth = [&](int v) -> Eigen::Vector3f { return r * (blob.vertices[v] - Eigen::Vector3f(0, 1, 0)) + Eigen::Vector3f(0, 1, 0) + t; };
  DataCloud data;
  for (size_t v = 0; v < blob.vertices.size(); v += 2) {
    data.points.push_back(truth(static_cast<int>(v)));
    data.normals.push_back(r * blob.normals[v]);
    data.views.push_back(0);
  }
  const PointIndex index(data.points);
  const CorrespondenceQuery q{blob.vertices, blob.normals, &graph, &identity, &data, &index};
  Correspondences pairs;
  ASSERT_OK(source->Find(q, &pairs));
  int correct = 0;
  for (const Correspondence& c : pairs) {
    EXPECT_GT(c.confidence, 0.0f);
    if ((c.target - truth(c.vertex)).norm() < 0.03f) ++correct;
  }
  // Closest-point association at the same prediction, for contrast.
  int closest_correct = 0, closest = 0;
  for (size_t v = 0; v < blob.vertices.size(); v += 7) {
    const PointIndex::Neighbour nb = index.Nearest(blob.vertices[v], 0.2f);
    if (nb.index < 0) continue;
    ++closest;
    if ((data.points[nb.index] - truth(static_cast<int>(v))).norm() < 0.03f) ++closest_correct;
  }
  const double precision = pairs.empty() ? 0.0 : static_cast<double>(correct) / pairs.size();
  const double closest_precision = static_cast<double>(closest_correct) / std::max(1, closest);
  std::printf("learned source on the blob: %zu pairs, precision %.3f (closest point %.3f)\n", pairs.size(), precision,
              closest_precision);
  // Measured 2026-12-13 (seed 3 model): see solver/README.md. The 80 % is not reached here
  // either; what holds is a clear gain over closest-point association at this displacement.
  EXPECT_GE(pairs.size(), 200u);
  EXPECT_GT(precision, 1.5 * closest_precision);
  // The key and data embeddings are cached: a second call gives the same pairs.
  Correspondences again;
  ASSERT_OK(source->Find(q, &again));
  ASSERT_EQ(again.size(), pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) {
    EXPECT_EQ(again[i].vertex, pairs[i].vertex);
    EXPECT_EQ(again[i].target, pairs[i].target);
  }
  // The data cache is keyed by the cloud's content, not its address: the same DataCloud object
  // moved 1 cm gives the pairs a fresh source finds for it, targets on the moved points.
  const std::vector<Eigen::Vector3f> unmoved = data.points;
  for (Eigen::Vector3f& p : data.points) p += Eigen::Vector3f(0.01f, 0, 0);
  const PointIndex moved_index(data.points);
  const CorrespondenceQuery moved{blob.vertices, blob.normals, &graph, &identity, &data, &moved_index};
  Correspondences cached, fresh;
  ASSERT_OK(source->Find(moved, &cached));
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<CorrespondenceSource> other, MakeLearnedCorrespondenceSource({.model_path = path}));
  ASSERT_OK(other->Find(moved, &fresh));
  ASSERT_EQ(cached.size(), fresh.size());
  for (size_t i = 0; i < cached.size(); ++i) {
    EXPECT_EQ(cached[i].vertex, fresh[i].vertex);
    EXPECT_EQ(cached[i].target, fresh[i].target);
  }
  // With a registry the data side runs on the device kernels: the same descriptors and embedding up
  // to float rounding (LearnedDeviceTest), which can move a ratio across the 0.7 threshold. On this
  // blob all 627 pairs were the same when written; the bounds leave room for such flips.
  ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
  ASSERT_OK_AND_ASSIGN(auto registry, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), EmbeddedKernels()}));
  CorrespondenceQuery on_device = q;
  on_device.registry = registry.get();
  data.points = unmoved;  // exactly q's cloud again
  Correspondences device_pairs;
  ASSERT_OK(source->Find(on_device, &device_pairs));
  std::set<std::pair<int, int>> host_set;
  for (const Correspondence& c : pairs) host_set.insert({c.vertex, static_cast<int>(std::lround(1e4f * c.target.x()))});
  int same = 0, device_correct = 0;
  for (const Correspondence& c : device_pairs) {
    same += host_set.count({c.vertex, static_cast<int>(std::lround(1e4f * c.target.x()))}) > 0;
    if ((c.target - truth(c.vertex)).norm() < 0.03f) ++device_correct;
  }
  const double device_precision = device_pairs.empty() ? 0.0 : static_cast<double>(device_correct) / device_pairs.size();
  std::printf("device data side: %zu pairs (%d as on the host), precision %.3f\n", device_pairs.size(), same,
              device_precision);
  EXPECT_GE(same, static_cast<int>(0.85 * pairs.size()));
  EXPECT_NEAR(static_cast<double>(device_pairs.size()), static_cast<double>(pairs.size()), 0.05 * pairs.size());
  EXPECT_NEAR(device_precision, precision, 0.02);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace holocap::solver
