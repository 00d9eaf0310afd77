// The host non-rigid energy (solver/non_rigid_problem.h): analytic Jacobians against central
// differences for each term, the gradient against differences of the robust cost, the assembled
// block JᵀJ against a dense JᵀKJ, the block structure's buckets, the projective association's
// z-buffer and gates, and the CHOLMOD wrapper against Eigen's dense LLᵀ.
#include "solver/non_rigid_problem.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SparseCore>
#include <numeric>
#include <random>

#include "core/se3.h"
#include "solver/block_sparse_structure.h"
#include "solver/sparse_cholesky.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

using fusion::DeformationGraph;
using fusion::WarpField;

Eigen::Vector3f RandomVec(std::mt19937* prng, float scale) {
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  return scale * Eigen::Vector3f(u(*prng), u(*prng), u(*prng));
}

// A random problem: 7 nodes in a 20 cm box, a 3-NN-ish symmetrised graph, 40 vertices skinned to up
// to 4 nodes (one slot unused on some), a random non-identity warp and global pose, random data
// pairs and correspondences (some beyond τ, where φ is flat).
struct RandomProblem {
  DeformationGraph graph;
  NonRigidProblem problem;
  BlockSparseStructure structure;
  WarpField warp;
  std::vector<DataPair> pairs;
};

void MakeRandomProblem(uint32_t seed, RandomProblem* out) {
  std::mt19937 prng(seed);
  std::uniform_real_distribution<float> u01(0.0f, 1.0f);
  RandomProblem& r = *out;
  const int n = 7, nv = 40;
  for (int k = 0; k < n; ++k) {
    r.graph.node_positions.push_back(RandomVec(&prng, 0.1f));
    r.graph.node_normals.push_back(Eigen::Vector3f::UnitZ());
    r.graph.node_vertex.push_back(k);
  }
  std::vector<std::vector<int>> adj(n);
  for (int i = 0; i < n; ++i)
    for (int d = 1; d <= 2; ++d) {
      const int j = (i + d) % n;
      adj[i].push_back(j);
      adj[j].push_back(i);
    }
  r.graph.edge_offsets.push_back(0);
  for (auto& a : adj) {
    std::sort(a.begin(), a.end());
    a.erase(std::unique(a.begin(), a.end()), a.end());
    r.graph.edge_targets.insert(r.graph.edge_targets.end(), a.begin(), a.end());
    r.graph.edge_offsets.push_back(static_cast<int>(r.graph.edge_targets.size()));
  }
  for (int v = 0; v < nv; ++v) {
    const Eigen::Vector3f p = RandomVec(&prng, 0.12f);
    r.problem.vertices.push_back(p);
    r.problem.normals.push_back(RandomVec(&prng, 1.0f).normalized());
    std::array<int32_t, fusion::kSkinNeighbours> nodes;
    std::array<float, fusion::kSkinNeighbours> w;
    std::vector<int> perm(n);
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), prng);
    const int used = v % 5 == 0 ? 3 : 4;
    float total = 0;
    for (int s = 0; s < fusion::kSkinNeighbours; ++s) {
      nodes[s] = s < used ? perm[s] : -1;
      w[s] = s < used ? 0.1f + u01(prng) : 0.0f;
      total += w[s];
    }
    for (float& x : w) x /= total;
    r.graph.vertex_nodes.push_back(nodes);
    r.graph.vertex_weights.push_back(w);
  }
  auto s = BuildBlockSparseStructure(r.graph);
  EXPECT_TRUE(s.ok()) << s.status().ToString();
  r.structure = *s;
  r.warp = WarpField::Identity(n);
  for (int k = 0; k < n; ++k) {
    r.warp.node_rotations[k] = So3Exp(RandomVec(&prng, 0.3f).cast<double>()).cast<float>();
    r.warp.node_translations[k] = RandomVec(&prng, 0.02f);
  }
  r.warp.global = MakeTransform(RandomVec(&prng, 0.5f).cast<double>(), RandomVec(&prng, 0.3f).cast<double>());
  r.problem.graph = &r.graph;
  r.problem.options.data_weight = 390.0f;
  r.problem.options.corr_weight = 200.0f;
  r.problem.options.corr_tau_m = 0.05f;
  r.problem.options.reg_weight = 4e4f;
  r.problem.options.reg_tau_m = 0.06f;  // residuals ~3 cm: robust (ρ′ < 1) but away from the kink at τ²
  // Edge weights at a random "start" so they differ from 1 and from each other.
  r.problem.edge_weights = RegularizerEdgeWeights(r.graph, r.structure, r.warp, 0.05f);
  for (int i = 0; i < 30; ++i) {
    DataPair p;
    p.vertex = static_cast<int>(prng() % nv);
    p.point = RandomVec(&prng, 0.3f).cast<double>();
    p.normal = RandomVec(&prng, 1.0f).normalized().cast<double>();
    r.pairs.push_back(p);
  }
  for (int i = 0; i < 12; ++i) {
    Correspondence c;
    c.vertex = static_cast<int>(prng() % nv);
    // Targets near the warped vertex (inside τ) for most, far (outside) for a few.
    const Eigen::Vector3f vt = fusion::WarpPoint(r.graph, r.warp, r.graph.vertex_nodes[c.vertex],
                                                 r.graph.vertex_weights[c.vertex], r.problem.vertices[c.vertex]);
    c.target = vt + RandomVec(&prng, i % 4 == 0 ? 0.3f : 0.02f);
    c.confidence = 0.5f + u01(prng);
    r.problem.correspondences.push_back(c);
  }
}

// Stacked residuals and the dense Jacobian (rows × 6N) of the blocks of one term.
void DenseSystem(const std::vector<ResidualBlock>& blocks, Term term, int num_nodes, Eigen::VectorXd* f,
                 Eigen::MatrixXd* J, std::vector<const ResidualBlock*>* owners = nullptr) {
  int rows = 0;
  for (const ResidualBlock& b : blocks)
    if (b.term == term) rows += b.rows;
  f->setZero(rows);
  J->setZero(rows, 6 * num_nodes);
  if (owners) owners->clear();
  int r = 0;
  for (const ResidualBlock& b : blocks) {
    if (b.term != term) continue;
    f->segment(r, b.rows) = b.f.head(b.rows);
    for (int s = 0; s < b.num_nodes; ++s) J->block(r, 6 * b.nodes[s], b.rows, 6) += b.jacobian[s].topRows(b.rows);
    if (owners)
      for (int i = 0; i < b.rows; ++i) owners->push_back(&b);
    r += b.rows;
  }
}

double TermCost(const std::vector<ResidualBlock>& blocks, Term term) {
  const TermEnergies e = EvaluateEnergies(blocks, 0);
  return term == Term::kData ? e.data : term == Term::kCorr ? e.corr : e.reg;
}

TEST(NonRigidProblem, RobustKernelIsContinuousWithMatchingDerivative) {
  const double tau = 0.02;
  for (double s : {0.0, 1e-5, 2e-4, 3.9e-4}) {
    const double h = 1e-9;
    const double fd = (RobustRho(s + h, tau) - RobustRho(std::max(0.0, s - h), tau)) / (s > 0 ? 2 * h : h);
    EXPECT_NEAR(RobustRhoDerivative(s, tau), fd, 1e-5) << "s = " << s;
  }
  // Continuous at s = τ², flat beyond, and the L2 limit for τ = 0.
  EXPECT_NEAR(RobustRho(tau * tau * (1 - 1e-9), tau), RobustRho(tau * tau * (1 + 1e-9), tau), 1e-12);
  EXPECT_EQ(RobustRhoDerivative(2 * tau * tau, tau), 0.0);
  EXPECT_EQ(RobustRho(0.3, 0.0), 0.3);
}

class NonRigidJacobianTest : public ::testing::TestWithParam<uint32_t> {};

TEST_P(NonRigidJacobianTest, AnalyticJacobiansMatchCentralDifferences) {
  RandomProblem r;
  MakeRandomProblem(GetParam(), &r);
  const int n = r.graph.num_nodes();
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(r.problem, r.structure, r.warp, r.pairs);
  const double eps = 1e-3;
  for (Term term : {Term::kData, Term::kCorr, Term::kReg}) {
    Eigen::VectorXd f0;
    Eigen::MatrixXd J;
    DenseSystem(blocks, term, n, &f0, &J);
    ASSERT_GT(f0.size(), 0);
    Eigen::MatrixXd numeric(J.rows(), J.cols());
    for (int c = 0; c < 6 * n; ++c) {
      Eigen::VectorXd dx = Eigen::VectorXd::Zero(6 * n);
      dx(c) = eps;
      Eigen::VectorXd fp, fm;
      Eigen::MatrixXd unused;
      DenseSystem(BuildResidualBlocks(r.problem, r.structure, ApplyIncrement(r.warp, dx), r.pairs), term, n, &fp, &unused);
      DenseSystem(BuildResidualBlocks(r.problem, r.structure, ApplyIncrement(r.warp, -dx), r.pairs), term, n, &fm, &unused);
      numeric.col(c) = (fp - fm) / (2 * eps);
    }
    const double err = (J - numeric).norm() / J.norm();
    EXPECT_LT(err, 2e-4) << "term " << static_cast<int>(term) << ": relative Jacobian error " << err;
    EXPECT_GT(J.norm(), 1e-3);
  }
}

// E_color's Jacobian: on a view whose luminance is a linear ramp I(u, v) = I0 + a(u − cx) + b(v − cy)
// (so its central-difference gradient image is exactly (a, b)), each colour row must equal the
// central difference of the continuous I(π(ṽ(x))) over the parameters: this checks the chain
// ∂I/∂u · ∂π/∂X · R_dw · ∂ṽ/∂x, which the pixel-fixed residual itself cannot.
TEST_P(NonRigidJacobianTest, ColorJacobianIsTheRampsDerivativeThroughTheProjection) {
  RandomProblem r;
  MakeRandomProblem(GetParam(), &r);
  const int n = r.graph.num_nodes();
  HostView hv;
  hv.camera = {.fx = 500, .fy = 480, .cx = 320, .cy = 240, .width = 640, .height = 480};
  hv.world_T_depth = MakeTransform(Eigen::Vector3d(0.1, 0.25, -0.05), Eigen::Vector3d(0.1, -0.05, -1.6));
  const float I0 = 0.5f, ga = 4e-4f, gb = -3e-4f;
  hv.intensity.resize(640 * 480);
  hv.gradient.resize(2 * 640 * 480);
  for (int y = 0; y < 480; ++y)
    for (int x = 0; x < 640; ++x) {
      hv.intensity[y * 640 + x] = I0 + ga * (x - 320.0f) + gb * (y - 240.0f);
      hv.gradient[2 * (y * 640 + x)] = ga;
      hv.gradient[2 * (y * 640 + x) + 1] = gb;
    }
  r.problem.views = {hv};
  r.problem.options.color_weight = 3.9f;
  r.problem.intensities.assign(r.problem.vertices.size(), 0.45f);
  const Transform depth_T_world = hv.world_T_depth.inverse();
  auto ramp = [&](const WarpField& w, int v) {
    const Eigen::Vector3d X =
        depth_T_world * fusion::WarpPoint(r.graph, w, r.graph.vertex_nodes[v], r.graph.vertex_weights[v],
                                          r.problem.vertices[v]).cast<double>();
    const double u = hv.camera.fx * X.x() / X.z() + hv.camera.cx, vv = hv.camera.fy * X.y() / X.z() + hv.camera.cy;
    return I0 + ga * (u - 320.0) + gb * (vv - 240.0);
  };
  for (DataPair& p : r.pairs) {
    p.view = 0;
    p.pixel = 240 * 640 + 320;  // the residual's value; its Jacobian comes from the gradient image
  }
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(r.problem, r.structure, r.warp, r.pairs);
  Eigen::VectorXd f0;
  Eigen::MatrixXd J;
  std::vector<const ResidualBlock*> owners;
  DenseSystem(blocks, Term::kColor, n, &f0, &J);
  ASSERT_EQ(f0.size(), static_cast<int>(r.pairs.size()));
  const double eps = 1e-4;
  Eigen::MatrixXd numeric(J.rows(), J.cols());
  for (int c = 0; c < 6 * n; ++c) {
    Eigen::VectorXd dx = Eigen::VectorXd::Zero(6 * n);
    dx(c) = eps;
    const WarpField plus = ApplyIncrement(r.warp, dx), minus = ApplyIncrement(r.warp, -dx);
    for (size_t i = 0; i < r.pairs.size(); ++i)
      numeric(static_cast<int>(i), c) = (ramp(plus, r.pairs[i].vertex) - ramp(minus, r.pairs[i].vertex)) / (2 * eps);
  }
  const double err = (J - numeric).norm() / J.norm();
  EXPECT_LT(err, 1e-3) << "relative colour Jacobian error " << err;
  EXPECT_GT(J.norm(), 1e-4);
  EXPECT_NEAR(f0(0), (I0 - 0.45f), 1e-6);
}

TEST_P(NonRigidJacobianTest, GradientMatchesCostDifferencesAndJtjIsDenseJtKJ) {
  RandomProblem r;
  MakeRandomProblem(GetParam(), &r);
  const int n = r.graph.num_nodes();
  const std::vector<ResidualBlock> blocks = BuildResidualBlocks(r.problem, r.structure, r.warp, r.pairs);
  const double eps = 1e-3;
  for (Term term : {Term::kData, Term::kCorr, Term::kReg}) {
    std::vector<ResidualBlock> only;
    for (const ResidualBlock& b : blocks)
      if (b.term == term) only.push_back(b);
    std::vector<Matrix6d> jtj;
    Eigen::VectorXd g;
    ASSERT_OK(AssembleNormalEquations(r.structure, only, &jtj, &g));
    // ∇E = 2g: central differences of the (robust) cost.
    Eigen::VectorXd numeric(6 * n);
    for (int c = 0; c < 6 * n; ++c) {
      Eigen::VectorXd dx = Eigen::VectorXd::Zero(6 * n);
      dx(c) = eps;
      const double ep = TermCost(BuildResidualBlocks(r.problem, r.structure, ApplyIncrement(r.warp, dx), r.pairs), term);
      const double em = TermCost(BuildResidualBlocks(r.problem, r.structure, ApplyIncrement(r.warp, -dx), r.pairs), term);
      numeric(c) = (ep - em) / (2 * eps);
    }
    EXPECT_LT((2 * g - numeric).norm() / numeric.norm(), 2e-3) << "term " << static_cast<int>(term);
    // H = Σ w ρ′ JᵀJ from the dense Jacobian, against the block assembly (as a full matrix).
    Eigen::VectorXd f;
    Eigen::MatrixXd J;
    std::vector<const ResidualBlock*> owner;
    DenseSystem(only, term, n, &f, &J, &owner);
    Eigen::VectorXd k(f.size());
    for (int i = 0; i < f.size(); ++i)
      k(i) = owner[i]->weight * RobustRhoDerivative(owner[i]->f.head(owner[i]->rows).squaredNorm(), owner[i]->tau);
    const Eigen::MatrixXd dense = J.transpose() * k.asDiagonal() * J;
    Eigen::MatrixXd full = Eigen::MatrixXd::Zero(6 * n, 6 * n);
    for (int b = 0; b < r.structure.num_blocks(); ++b) {
      const int a = r.structure.block_row[b], c = r.structure.block_col[b];
      full.block(6 * a, 6 * c, 6, 6) = jtj[b];
      if (a != c) full.block(6 * c, 6 * a, 6, 6) = jtj[b].transpose();
    }
    EXPECT_LT((full - dense).norm(), 1e-9 * dense.norm()) << "term " << static_cast<int>(term);
    EXPECT_LT((full - full.transpose()).norm(), 1e-12 * full.norm());
    const Eigen::VectorXd ev = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(full).eigenvalues();
    EXPECT_GT(ev.minCoeff(), -1e-9 * ev.maxCoeff()) << "JᵀKJ must be PSD";
    // The SpMV of the block matrix is the full product.
    const Eigen::VectorXd x = Eigen::VectorXd::LinSpaced(6 * n, -1.0, 1.0);
    EXPECT_LT((MultiplyBlockSparse(r.structure, jtj, x) - full * x).norm(), 1e-9 * (full * x).norm() + 1e-12);
  }
}

INSTANTIATE_TEST_SUITE_P(Seeds, NonRigidJacobianTest, ::testing::Values(1u, 2u, 3u));

TEST(BlockSparseStructure, EveryCouplingHasABlockAndEachContributionOneBucket) {
  RandomProblem r;
  MakeRandomProblem(5, &r);
  const BlockSparseStructure& s = r.structure;
  const DeformationGraph& g = r.graph;
  size_t expected_vertex_entries = 0;
  for (int v = 0; v < g.num_vertices(); ++v)
    for (int a : g.vertex_nodes[v])
      for (int b : g.vertex_nodes[v]) {
        if (a < 0 || b < 0) continue;
        EXPECT_GE(s.Find(a, b), 0);
        if (a <= b) ++expected_vertex_entries;
      }
  EXPECT_EQ(s.vertex_entries.size(), expected_vertex_entries);
  // Each directed edge: two diagonal entries and one off-diagonal entry.
  EXPECT_EQ(s.edge_entries.size(), 3 * g.edge_targets.size());
  for (int b = 0; b < s.num_blocks(); ++b) {
    EXPECT_LE(s.block_row[b], s.block_col[b]);
    EXPECT_EQ(s.Find(s.block_row[b], s.block_col[b]), b);
    for (int e = s.vertex_offsets[b]; e < s.vertex_offsets[b + 1]; ++e) {
      const int packed = s.vertex_entries[e];
      const int v = packed / 16, sa = (packed / 4) % 4, sb = packed % 4;
      EXPECT_EQ(g.vertex_nodes[v][sa], s.block_row[b]);
      EXPECT_EQ(g.vertex_nodes[v][sb], s.block_col[b]);
    }
  }
  // SpMV rows: every block appears once in its row and, off the diagonal, once transposed.
  EXPECT_EQ(s.row_entries.size(), static_cast<size_t>(2 * s.num_blocks() - s.num_nodes));
  EXPECT_EQ(s.Find(0, 0), 0);
}

// Host views of a wall z = 1 m seen by one camera at the origin, and a key surface of two sheets:
// one on the wall (facing the camera) and one 3 cm behind it (hidden), plus one 2 cm in front of
// the wall with normals facing away (fails the normal gate), plus one 8 cm in front (distance gate).
TEST(NonRigidProblem, AssociationHonoursZBufferDistanceAndNormalGates) {
  const int w = 64, h = 64;
  HostView view;
  view.camera.fx = view.camera.fy = 60.0f;
  view.camera.cx = view.camera.cy = 31.5f;
  view.camera.width = w;
  view.camera.height = h;
  view.vertex.resize(w * h);
  view.normal.resize(w * h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const float z = 1.0f;
      view.vertex[y * w + x] = {(x - 31.5f) * z / 60.0f, (y - 31.5f) * z / 60.0f, z, 1.0f};
      view.normal[y * w + x] = {0, 0, -1, 1};
    }
  DeformationGraph graph;
  graph.node_positions = {Eigen::Vector3f(0, 0, 1), Eigen::Vector3f(0.1f, 0, 1)};
  graph.node_normals = {Eigen::Vector3f(0, 0, -1), Eigen::Vector3f(0, 0, -1)};
  graph.node_vertex = {0, 1};
  graph.edge_offsets = {0, 1, 2};
  graph.edge_targets = {1, 0};
  NonRigidProblem p;
  p.graph = &graph;
  enum Sheet { kOnWall, kHidden, kBackFacing, kFar };
  std::vector<Sheet> sheet;
  auto add_sheet = [&](float z, const Eigen::Vector3f& n, Sheet s, float x0) {
    for (int i = 0; i < 10; ++i)
      for (int j = 0; j < 10; ++j) {
        p.vertices.push_back(Eigen::Vector3f(x0 + 0.01f * i, -0.05f + 0.01f * j, z));
        p.normals.push_back(n);
        sheet.push_back(s);
      }
  };
  add_sheet(1.0f, {0, 0, -1}, kOnWall, -0.2f);
  add_sheet(1.03f, {0, 0, -1}, kHidden, -0.2f);  // behind the first sheet: same pixels
  add_sheet(0.98f, {0, 0, 1}, kBackFacing, 0.0f);
  add_sheet(0.92f, {0, 0, -1}, kFar, 0.15f);
  for (size_t v = 0; v < p.vertices.size(); ++v) {
    graph.vertex_nodes.push_back({0, -1, -1, -1});
    graph.vertex_weights.push_back({1, 0, 0, 0});
  }
  p.views = {view};
  const std::vector<DataPair> pairs = AssociateData(p, fusion::WarpField::Identity(2));
  std::array<int, 4> count{};
  for (const DataPair& d : pairs) {
    ++count[sheet[d.vertex]];
    EXPECT_LT((d.point - p.vertices[d.vertex].cast<double>()).norm(), 0.05);
    EXPECT_NEAR(d.normal.z(), -1.0, 1e-6);
  }
  EXPECT_EQ(count[kOnWall], 100);
  EXPECT_EQ(count[kHidden], 0) << "vertices behind the warped surface must fail the z-buffer test";
  EXPECT_EQ(count[kBackFacing], 0) << "normal gate";
  EXPECT_EQ(count[kFar], 0) << "distance gate (8 cm > 5 cm)";
  // Moving the camera's data 1 m back: every pair leaves the 5 cm gate.
  for (auto& v : p.views[0].vertex) v.z += 1.0f;
  EXPECT_TRUE(AssociateData(p, fusion::WarpField::Identity(2)).empty());
}

TEST(SparseCholesky, SolvesSpdSystemsAndReportsIndefiniteOnesAsRecoverable) {
  std::mt19937 prng(11);
  std::normal_distribution<double> nd;
  const int n = 60;
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = std::max(0, i - 7); j <= i; ++j) B(i, j) = nd(prng);
  Eigen::MatrixXd A = B * B.transpose() + 0.5 * Eigen::MatrixXd::Identity(n, n);
  Eigen::SparseMatrix<double> sparse = A.sparseView();
  Eigen::SparseMatrix<double> upper = sparse.triangularView<Eigen::Upper>();
  upper.makeCompressed();
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<SparseCholesky> chol, SparseCholesky::Create());
  ASSERT_OK(chol->Analyze(upper));
  ASSERT_EQ(chol->Factorize(upper).termination, CholeskyTermination::kSuccess);
  Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(n, -2, 3), x;
  ASSERT_EQ(chol->Solve(b, &x).termination, CholeskyTermination::kSuccess);
  const Eigen::VectorXd ref = A.llt().solve(b);
  EXPECT_LT((x - ref).norm(), 1e-10 * ref.norm());
  // Indefinite: the same pattern with a negative diagonal entry.
  Eigen::SparseMatrix<double> bad = upper;
  bad.coeffRef(n / 2, n / 2) = -100.0;
  const CholeskyOutcome f = chol->Factorize(bad);
  EXPECT_EQ(f.termination, CholeskyTermination::kFailure);
  EXPECT_NE(f.message.find("NOT_POSDEF"), std::string::npos) << f.message;
  // Uncompressed or non-square input is a Status error, not a crash.
  Eigen::SparseMatrix<double> rect(3, 4);
  EXPECT_FALSE(chol->Analyze(rect).ok());
}

}  // namespace
}  // namespace holocap::solver
