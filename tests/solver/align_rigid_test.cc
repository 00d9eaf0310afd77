// AlignRigid (solver/kernels/align_rigid.cl): the device normal equations against the Eigen
// reference (tests/reference/align_rigid_reference.h), the device 6×6 solve against Eigen's LDLT,
// and pose recovery on analytic scenes: the model is an SDF uploaded into a TsdfVolume and
// raycast at pose A, the live frame a depth + colour image rendered exactly at pose B and run
// through BuildViews.
#include "solver/align_rigid.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <cmath>
#include <numbers>
#include <random>

#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "reference/align_rigid_reference.h"
#include "reference/analytic_tsdf.h"
#include "solver/solver_kernels.h"
#include "support/test_env.h"

namespace holocap::solver {
namespace {

using Vector6d = Eigen::Matrix<double, 6, 1>;
constexpr double kDeg = std::numbers::pi / 180.0;
// Device float sums against the double reference (relative to the matrix norm).
constexpr double kNormalEquationsRelative = 1e-4;

Transform LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(up).normalized();
  Transform t = Transform::Identity();
  t.linear().col(0) = x;
  t.linear().col(1) = z.cross(x);
  t.linear().col(2) = z;
  t.translation() = eye;
  return t;
}

// Solids bounded by planes (free space on the normal's side) and spheres; free space is where
// every primitive's distance is positive, so the SDF is the minimum.
struct Scene {
  struct Plane {
    Eigen::Vector3d point, normal;
  };
  struct Sphere {
    Eigen::Vector3d centre;
    double radius;
  };
  std::vector<Plane> planes;
  std::vector<Sphere> spheres;
  reference::ColorFn color;
  Eigen::Vector3d lo, hi;  // region sampled into bricks

  double Sdf(const Eigen::Vector3d& p) const {
    double d = std::numeric_limits<double>::infinity();
    for (const Plane& pl : planes) d = std::min(d, pl.normal.dot(p - pl.point));
    for (const Sphere& s : spheres) d = std::min(d, reference::SphereSdf(p, s.centre, s.radius));
    return d;
  }
  double Intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d) const {
    double best = std::numeric_limits<double>::infinity();
    for (const Plane& pl : planes) {
      const double den = pl.normal.dot(d);
      if (den < -1e-12) best = std::min(best, pl.normal.dot(pl.point - o) / den);
    }
    for (const Sphere& s : spheres) best = std::min(best, reference::IntersectSphere(o, d, s.centre, s.radius));
    return best;
  }
};

Eigen::Vector3d Texture(const Eigen::Vector3d& p) {
  const double a = std::sin(2 * std::numbers::pi * p.x() / 0.21) * std::cos(2 * std::numbers::pi * p.y() / 0.17);
  const double b = std::sin(2 * std::numbers::pi * (p.z() + 0.3 * p.x()) / 0.13);
  return {128 + 70 * a + 30 * b, 128 + 60 * b - 20 * a, 120 + 50 * a * b};
}

// A room corner (floor, back wall, left wall) with three spheres, seen from about 1.5 m.
Scene CornerScene() {
  Scene s;
  s.planes = {{{0, 0.6, 0}, {0, -1, 0}}, {{0, 0, 1.0}, {0, 0, -1}}, {{-0.9, 0, 0}, {1, 0, 0}}};
  s.spheres = {{{-0.2, 0.35, 0.5}, 0.25}, {{0.35, 0.4, 0.6}, 0.2}, {{0.1, -0.15, 0.8}, 0.15}};
  s.color = Texture;
  s.lo = {-1.0, -0.9, -0.6};
  s.hi = {1.3, 0.7, 1.1};
  return s;
}

// A single wall z = 1.2 facing −z.
Scene PlaneScene(bool textured) {
  Scene s;
  s.planes = {{{0, 0, 1.2}, {0, 0, -1}}};
  s.color = textured ? reference::ColorFn(Texture) : [](const Eigen::Vector3d&) { return Eigen::Vector3d(150, 140, 130); };
  s.lo = {-1.4, -1.1, 1.0};
  s.hi = {1.4, 1.1, 1.4};
  return s;
}

class AlignRigidTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
    ASSERT_OK_AND_ASSIGN(registry_, cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(),
                                                                       fusion::EmbeddedKernels(), EmbeddedKernels()}));
  }
  const cl::Context& ctx() const { return registry_->context(); }

  // Live frame at world_T_live: exact depth (0.1 mm counts) and colour of `scene`, through BuildViews.
  void RenderLive(const Scene& scene, const Transform& world_T_live, bool zero_depth = false) {
    capture::Frame frame;
    frame.depth.unit_m = 1e-4;
    frame.depth.counts = Image<uint16_t>(camera_.width, camera_.height);
    frame.color = ColorImage(camera_.width, camera_.height);
    for (int y = 0; y < camera_.height; ++y)
      for (int x = 0; x < camera_.width; ++x) {
        const Eigen::Vector3d dc((x - camera_.cx) / camera_.fx, (y - camera_.cy) / camera_.fy, 1.0);
        const Eigen::Vector3d dn = dc.normalized();
        const double t = scene.Intersect(world_T_live.translation(), world_T_live.linear() * dn);
        if (!std::isfinite(t)) continue;
        const double z = t * dn.z();
        if (z > 6.0 || zero_depth) continue;
        frame.depth.counts.at(x, y) = static_cast<uint16_t>(std::lround(z / frame.depth.unit_m));
        const Eigen::Vector3d c = scene.color(world_T_live * (t * dn));
        auto q = [](double v) { return static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L)); };
        frame.color.at(x, y) = {q(c.x()), q(c.y()), q(c.z())};
      }
    calib::Sensor sensor;
    sensor.id = "cam0";
    sensor.depth = camera_;
    sensor.color = camera_;
    sensor.min_depth_m = 0.1;
    sensor.max_depth_m = 6.0;
    calib::Rig rig{{sensor}};
    capture::FrameSet set;
    set.frames = {frame};
    ASSERT_OK(fusion::BuildViews(*registry_, set, rig, {}, &views_));
    ASSERT_EQ(views_.views.size(), 1u);
  }

  // Model: `scene` sampled into a 1 cm TSDF, raycast at world_T_model with the live camera.
  void RenderModel(const Scene& scene, const Transform& world_T_model) {
    fusion::TsdfVolumeOptions vo{.voxel_m = 0.01f, .truncation_m = 0.04f, .max_bricks = 16384};
    ASSERT_OK_AND_ASSIGN(volume_, fusion::TsdfVolume::Create(*registry_, vo));
    ASSERT_OK(volume_.Upload(reference::SampleSdf([&](const Eigen::Vector3d& p) { return scene.Sdf(p); }, scene.color,
                                                  scene.lo, scene.hi, vo.voxel_m, vo.truncation_m)));
    fusion::RaycastMaps fine;
    ASSERT_OK(fusion::Raycast(*registry_, volume_, views_.views[0].levels[0].camera, world_T_model, {}, &fine));
    ASSERT_OK(fusion::BuildRaycastPyramid(*registry_, fine, {}, &model_));
  }

  void Setup(const Scene& scene, const Transform& world_T_model, const Transform& world_T_live) {
    RenderLive(scene, world_T_live);
    RenderModel(scene, world_T_model);
  }

  std::unique_ptr<cl::ProgramRegistry> registry_;
  CameraModel camera_ = CameraModel::Pinhole(320, 240, 290.0, 290.0, 159.5, 119.5);
  fusion::DeviceViews views_;
  fusion::TsdfVolume volume_;
  std::array<fusion::RaycastMaps, fusion::kPyramidLevels> model_;
};

Transform Delta(double tx, double ty, double tz, const Eigen::Vector3d& axis, double angle_deg) {
  Transform d = Transform::Identity();
  d.linear() = Eigen::AngleAxisd(angle_deg * kDeg, axis.normalized()).toRotationMatrix();
  d.translation() = Eigen::Vector3d(tx, ty, tz);
  return d;
}

const Transform kPoseA = LookAt({0.55, -0.45, -0.55}, {-0.1, 0.25, 0.6}, {0, -1, 0});

TEST_F(AlignRigidTest, DeviceNormalEquationsMatchEigenReference) {
  const Transform B = kPoseA * Delta(0.015, -0.01, 0.02, {0.3, 1, 0.2}, 1.5);
  Setup(CornerScene(), kPoseA, B);
  AlignRigidOptions options;
  for (int level : {0, 1}) {
    SCOPED_TRACE(::testing::Message() << "level " << level);
    const fusion::ViewLevel& lv = views_.views[0].levels[level];
    const fusion::RaycastMaps& mv = model_[level];
    // A pose between the start and the truth, so both terms have non-zero residuals.
    const Transform reference_T_live = Delta(0.004, 0.002, -0.003, {1, 0, 0.4}, 0.3);
    ASSERT_OK_AND_ASSIGN(RigidNormalEquations dev,
                         ComputeRigidNormalEquations(*registry_, lv, mv, reference_T_live, level, options));
    reference::RigidLiveMaps live;
    live.camera = lv.camera;
    ASSERT_OK_AND_ASSIGN(live.vertex, lv.vertex.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(live.normal, lv.normal.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(live.depth_m, lv.depth_m.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(live.intensity, lv.intensity.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(live.gradient, lv.gradient.Download(ctx()));
    reference::RigidModelMaps model;
    model.camera = mv.camera;
    ASSERT_OK_AND_ASSIGN(model.vertex, mv.vertex.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(model.normal, mv.normal.Download(ctx()));
    ASSERT_OK_AND_ASSIGN(model.intensity, mv.intensity.Download(ctx()));
    const reference::RigidSystem ref = reference::RigidNormalEquations(
        live, model, reference_T_live,
        {options.distance_gate_m[level], std::cos(options.normal_angle_gate_deg * kDeg), options.photometric_weight,
         options.photometric_depth_gate_m, options.photometric_max_residual});
    ASSERT_GT(ref.icp_inliers, lv.width * lv.height / 4);
    ASSERT_GT(ref.photometric_samples, lv.width * lv.height / 4);
    EXPECT_NEAR(dev.icp_inliers, ref.icp_inliers, 2);
    EXPECT_NEAR(dev.photometric_samples, ref.photometric_samples, 2);
    const double jtj_err = (dev.jtj - ref.jtj).norm() / ref.jtj.norm();
    const double jtr_err = (dev.jtr - ref.jtr).norm() / ref.jtr.norm();
    EXPECT_LT(jtj_err, kNormalEquationsRelative);
    EXPECT_LT(jtr_err, kNormalEquationsRelative);
    EXPECT_NEAR(dev.icp_sq_sum, ref.icp_sq_sum, kNormalEquationsRelative * ref.icp_sq_sum);
    EXPECT_NEAR(dev.photometric_sq_sum, ref.photometric_sq_sum, kNormalEquationsRelative * ref.photometric_sq_sum);
    // JᵀJ is symmetric positive semi-definite.
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>> eig(dev.jtj);
    EXPECT_GE(eig.eigenvalues()(0), -1e-6 * eig.eigenvalues()(5));
    std::printf("level %d: icp %d/%d photo %d/%d  |dJtJ|/|JtJ| %.2g  |dJtr|/|Jtr| %.2g\n", level, dev.icp_inliers,
                ref.icp_inliers, dev.photometric_samples, ref.photometric_samples, jtj_err, jtr_err);
  }
}

TEST_F(AlignRigidTest, DeviceSolveMatchesEigenLdlt) {
  std::mt19937 prng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  const double tol = ctx().info().fp64 ? 1e-9 : 1e-4;
  for (int trial = 0; trial < 10; ++trial) {
    Eigen::Matrix<double, 6, 8> J;
    for (int i = 0; i < J.size(); ++i) J(i) = n(prng);
    const Eigen::Matrix<double, 6, 6> A = J * J.transpose() * 100.0;
    Eigen::Matrix<double, 6, 1> b;
    for (int i = 0; i < 6; ++i) b(i) = n(prng);
    const float damping = trial % 2 ? 1e-3f : 0.0f;
    ASSERT_OK_AND_ASSIGN(Vector6d xi, SolveRigidStepOnDevice(*registry_, A, b, damping));
    Eigen::Matrix<double, 6, 6> Ad = A;
    Ad.diagonal().array() += static_cast<double>(damping) * A.trace() / 6.0;
    const Eigen::Matrix<double, 6, 1> expected = Ad.ldlt().solve(-b);
    EXPECT_LT((xi - expected).norm(), tol * expected.norm()) << "trial " << trial;
  }
  // A rank-deficient system without damping is refused, not solved into garbage.
  Eigen::Matrix<double, 6, 6> singular = Eigen::Matrix<double, 6, 6>::Zero();
  singular.diagonal() << 1, 1, 1, 0, 0, 0;
  EXPECT_EQ(SolveRigidStepOnDevice(*registry_, singular, Eigen::Matrix<double, 6, 1>::Ones(), 0.0f).status().code(),
            StatusCode::kInternal);
}

TEST_F(AlignRigidTest, RecoversPoseOnTexturedCornerScene) {
  const Transform deltas[] = {Delta(0.03, -0.02, 0.03, {0.2, 1, 0.1}, 3.0),
                              Delta(-0.04, 0.01, -0.02, {1, 0.3, -0.5}, 4.0),
                              Delta(0.02, 0.04, 0.01, {-0.4, 0.2, 1}, 2.5)};
  for (const Transform& delta : deltas) {
    const Transform B = kPoseA * delta;
    Setup(CornerScene(), kPoseA, B);
    Transform estimate = kPoseA;
    AlignRigidReport report;
    ASSERT_OK(AlignRigid(*registry_, views_.views[0].levels, model_, {}, &estimate, &report));
    const double t_err = TranslationDistance(estimate, B), r_err = RotationAngleBetween(estimate, B) / kDeg;
    std::printf("delta |t| %.3f m %.2f deg: err %.3f mm %.4f deg, ratio %.3g, rms %.2g m, inliers %d, iters %d/%d/%d\n",
                delta.translation().norm(), Eigen::AngleAxisd(delta.linear()).angle() / kDeg, t_err * 1e3, r_err,
                report.eigenvalue_ratio, report.levels[0].icp_rms_m, report.levels[0].icp_inliers,
                report.levels[2].iterations, report.levels[1].iterations, report.levels[0].iterations);
    EXPECT_EQ(report.state, TrackingState::kOk) << report.message;
    EXPECT_LT(t_err, 0.001);
    EXPECT_LT(r_err, 0.1);
    EXPECT_LT(report.levels[0].icp_rms_m, 0.002);
    EXPECT_GT(report.levels[0].icp_inliers, 320 * 240 / 2);
  }
}

TEST_F(AlignRigidTest, PhotometricTermRecoversInPlaneShiftOnTexturedPlane) {
  const Transform A = LookAt({0.05, 0.0, 0.0}, {0.05, 0.0, 1.2}, {0, -1, 0});
  const Transform B = A * Delta(0.025, -0.015, 0.0, {0, 0, 1}, 0.0);
  Setup(PlaneScene(/*textured=*/true), A, B);
  // ICP alone: the in-plane motion is unconstrained and tracking reports it.
  AlignRigidOptions icp_only;
  icp_only.photometric_weight = 0.0f;
  Transform icp_estimate = A;
  AlignRigidReport icp_report;
  ASSERT_OK(AlignRigid(*registry_, views_.views[0].levels, model_, icp_only, &icp_estimate, &icp_report));
  EXPECT_EQ(icp_report.state, TrackingState::kLost);
  EXPECT_LT(icp_report.eigenvalue_ratio, icp_only.min_eigenvalue_ratio);
  EXPECT_TRUE(icp_estimate.isApprox(A)) << "a lost frame returns the last good pose";
  // ICP + photometric: the texture pins the in-plane shift.
  Transform estimate = A;
  AlignRigidReport report;
  ASSERT_OK(AlignRigid(*registry_, views_.views[0].levels, model_, {}, &estimate, &report));
  const double t_err = TranslationDistance(estimate, B);
  std::printf("plane: icp-only ratio %.3g (%s); combined ratio %.3g, err %.3f mm %.4f deg, photo rms %.3g, n %d\n",
              icp_report.eigenvalue_ratio, icp_report.message.c_str(), report.eigenvalue_ratio, t_err * 1e3,
              RotationAngleBetween(estimate, B) / kDeg, report.levels[0].photometric_rms,
              report.levels[0].photometric_samples);
  EXPECT_EQ(report.state, TrackingState::kOk) << report.message;
  EXPECT_LT(t_err, 0.002);
  EXPECT_LT(RotationAngleBetween(estimate, B) / kDeg, 0.1);
}

TEST_F(AlignRigidTest, UntexturedPlaneIsLostAndReturnsTheLastGoodPose) {
  const Transform A = LookAt({0.0, 0.0, 0.0}, {0.0, 0.0, 1.2}, {0, -1, 0});
  const Transform B = A * Delta(0.02, 0.01, 0.0, {0, 0, 1}, 0.0);
  Setup(PlaneScene(/*textured=*/false), A, B);
  Transform estimate = A;
  AlignRigidReport report;
  ASSERT_OK(AlignRigid(*registry_, views_.views[0].levels, model_, {}, &estimate, &report));
  EXPECT_EQ(report.state, TrackingState::kLost);
  EXPECT_FALSE(report.message.empty());
  EXPECT_LT(report.eigenvalue_ratio, AlignRigidOptions{}.min_eigenvalue_ratio);
  EXPECT_TRUE(estimate.isApprox(A));
  EXPECT_GT(report.levels[0].icp_inliers, 1000) << "geometry was seen; only its null space is the problem";
}

TEST_F(AlignRigidTest, AllZeroDepthIsLostWithoutNaNs) {
  RenderLive(CornerScene(), kPoseA, /*zero_depth=*/true);
  RenderModel(CornerScene(), kPoseA);
  Transform estimate = kPoseA;
  AlignRigidReport report;
  ASSERT_OK(AlignRigid(*registry_, views_.views[0].levels, model_, {}, &estimate, &report));
  EXPECT_EQ(report.state, TrackingState::kLost);
  EXPECT_TRUE(estimate.matrix().allFinite());
  EXPECT_TRUE(estimate.isApprox(kPoseA));
  for (const AlignRigidLevelReport& l : report.levels) {
    EXPECT_EQ(l.icp_inliers, 0);
    EXPECT_TRUE(std::isfinite(l.icp_rms_m));
    EXPECT_TRUE(l.solve_refused);
  }
}

TEST_F(AlignRigidTest, RejectsMismatchedLevelsAndBadOptions) {
  Setup(CornerScene(), kPoseA, kPoseA);
  std::array<fusion::RaycastMaps, fusion::kPyramidLevels> swapped = model_;
  std::swap(swapped[0], swapped[1]);
  Transform estimate = kPoseA;
  AlignRigidReport report;
  EXPECT_EQ(AlignRigid(*registry_, views_.views[0].levels, swapped, {}, &estimate, &report).code(),
            StatusCode::kInvalidArgument);
  AlignRigidOptions bad;
  bad.distance_gate_m[1] = -1.0f;
  EXPECT_EQ(AlignRigid(*registry_, views_.views[0].levels, model_, bad, &estimate, &report).code(),
            StatusCode::kInvalidArgument);
  Transform nan_pose = kPoseA;
  nan_pose.translation().x() = std::nan("");
  EXPECT_EQ(AlignRigid(*registry_, views_.views[0].levels, model_, {}, &nan_pose, &report).code(),
            StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace holocap::solver
