// CountObservingCameras against analytic visibility: a sphere is observed exactly where its normal
// is within the incidence limit of the ray to the camera (a convex body hides nothing else from
// itself); a square in front of it hides the points whose rays cross the square; two opposed
// cameras count 2 only where both see; the range and bad spans are handled.
#include "capture/simulator/surface_visibility.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

#include "core/mesh_sampling.h"
#include "tests/support/test_env.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;

const Eigen::Vector3d kCentre(0.0, 0.0, 1.5);
constexpr double kRadius = 0.3;

void AddSphere(TriangleMesh* mesh) {
  const int nu = 192, nv = 96, base = static_cast<int>(mesh->vertices.size());
  for (int j = 0; j <= nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const double th = M_PI * j / nv, ph = 2 * M_PI * i / nu;
      mesh->vertices.push_back(
          (kCentre + kRadius * Eigen::Vector3d(std::sin(th) * std::cos(ph), std::cos(th), std::sin(th) * std::sin(ph)))
              .cast<float>());
    }
  for (int j = 0; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const int a = base + j * nu + i, b = base + j * nu + (i + 1) % nu, c = a + nu, d = b + nu;
      mesh->triangles.emplace_back(a, b, d);
      mesh->triangles.emplace_back(a, d, c);
    }
}

// The square |x|, |y| <= s at depth z, facing a camera at the origin looking along +z.
void AddSquare(double z, double s, TriangleMesh* mesh) {
  const int base = static_cast<int>(mesh->vertices.size());
  mesh->vertices.emplace_back(-s, -s, z);
  mesh->vertices.emplace_back(s, -s, z);
  mesh->vertices.emplace_back(-s, s, z);
  mesh->vertices.emplace_back(s, s, z);
  // Counter-clockwise seen from the origin (x right, y down in the image).
  mesh->triangles.emplace_back(base, base + 2, base + 1);
  mesh->triangles.emplace_back(base + 1, base + 2, base + 3);
}

calib::Sensor Camera(const std::string& id, const Transform& world_T_depth) {
  calib::Sensor s;
  s.id = id;
  s.depth = CameraModel::Pinhole(320, 240, 300, 300, 159.5, 119.5);
  s.color = s.depth;
  s.world_T_depth = world_T_depth;
  return s;
}

// The angle (degrees) between the sphere's normal at q and the direction from q to `camera`.
double SphereIncidenceDeg(const Eigen::Vector3d& q, const Eigen::Vector3d& camera) {
  const Eigen::Vector3d n = (q - kCentre).normalized();
  return std::acos(std::clamp(n.dot((camera - q).normalized()), -1.0, 1.0)) * 180 / M_PI;
}

TEST(SurfaceVisibilityTest, SphereIsObservedWithinTheIncidenceLimit) {
  TriangleMesh mesh;
  AddSphere(&mesh);
  calib::Rig rig;
  rig.sensors.push_back(Camera("front", Transform::Identity()));
  ASSERT_OK_AND_ASSIGN(const MeshSamples s, SampleMeshSurface(mesh, {.num_samples = 20000, .seed = 3}));
  ASSERT_OK_AND_ASSIGN(const std::vector<uint8_t> count, CountObservingCameras(rig, mesh, s.points, s.triangles));
  ASSERT_EQ(count.size(), s.points.size());
  int observed = 0, disagree = 0;
  for (size_t i = 0; i < s.points.size(); ++i) {
    const double incidence = SphereIncidenceDeg(s.points[i], Eigen::Vector3d::Zero());
    const bool expected = incidence <= 75.0;
    observed += count[i] > 0;
    if ((count[i] > 0) != expected) {
      ++disagree;
      // The mesh's facets tilt their normals by up to ~1.9° from the sphere's.
      EXPECT_NEAR(incidence, 75.0, 2.0) << "sample " << i;
    }
    EXPECT_LE(count[i], 1);
  }
  // From 1.5 m the incidence reaches 75° about 64° from the pole facing the camera: a cap of
  // (1 − cos 64°) / 2 ≈ 28 % of the sphere.
  EXPECT_GT(observed, 0.25 * s.points.size());
  EXPECT_LT(observed, 0.32 * s.points.size());
  EXPECT_LT(disagree, 0.01 * s.points.size()) << disagree << " of " << s.points.size();
}

TEST(SurfaceVisibilityTest, ASquareInFrontHidesThePointsBehindIt) {
  TriangleMesh mesh;
  AddSphere(&mesh);
  const int sphere_triangles = static_cast<int>(mesh.triangles.size());
  constexpr double kSquareZ = 1.0, kHalf = 0.08;
  AddSquare(kSquareZ, kHalf, &mesh);
  calib::Rig rig;
  rig.sensors.push_back(Camera("front", Transform::Identity()));
  ASSERT_OK_AND_ASSIGN(const MeshSamples s, SampleMeshSurface(mesh, {.num_samples = 20000, .seed = 4}));
  ASSERT_OK_AND_ASSIGN(const std::vector<uint8_t> count, CountObservingCameras(rig, mesh, s.points, s.triangles));
  int hidden = 0, square = 0, disagree = 0;
  for (size_t i = 0; i < s.points.size(); ++i) {
    const Eigen::Vector3d& q = s.points[i];
    if (s.triangles[i] >= sphere_triangles) {  // on the square: always seen, head-on
      ++square;
      EXPECT_EQ(count[i], 1) << "square sample " << i;
      continue;
    }
    const Eigen::Vector3d hit = q * (kSquareZ / q.z());  // where the ray to q crosses the square's plane
    const bool behind = std::abs(hit.x()) <= kHalf && std::abs(hit.y()) <= kHalf;
    const bool expected = !behind && SphereIncidenceDeg(q, Eigen::Vector3d::Zero()) <= 75.0;
    hidden += behind && SphereIncidenceDeg(q, Eigen::Vector3d::Zero()) <= 75.0;
    if ((count[i] > 0) != expected) {
      ++disagree;
      // Only at the square's outline (one pixel is 3.3 mm there) or the incidence limit.
      const double edge = std::min(std::abs(std::abs(hit.x()) - kHalf), std::abs(std::abs(hit.y()) - kHalf));
      EXPECT_TRUE(edge < 0.01 || std::abs(SphereIncidenceDeg(q, Eigen::Vector3d::Zero()) - 75.0) < 2.0)
          << "sample " << i << " at " << q.transpose();
    }
  }
  EXPECT_GT(square, 0);
  EXPECT_GT(hidden, 500) << "the square hides part of the visible cap";
  EXPECT_LT(disagree, 0.01 * s.points.size()) << disagree << " of " << s.points.size();
}

TEST(SurfaceVisibilityTest, OpposedCamerasCountTwiceOnlyWhereBothSee) {
  TriangleMesh mesh;
  AddSphere(&mesh);
  calib::Rig rig;
  rig.sensors.push_back(Camera("front", Transform::Identity()));
  // At z = 3 looking back along -z (180° about y).
  Transform back = Transform::Identity();
  back.linear() = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitY()).toRotationMatrix();
  back.translation() = Eigen::Vector3d(0, 0, 3);
  rig.sensors.push_back(Camera("back", back));
  ASSERT_OK_AND_ASSIGN(const MeshSamples s, SampleMeshSurface(mesh, {.num_samples = 20000, .seed = 5}));
  ASSERT_OK_AND_ASSIGN(const std::vector<uint8_t> count, CountObservingCameras(rig, mesh, s.points, s.triangles));
  int disagree = 0, twice = 0, none = 0;
  for (size_t i = 0; i < s.points.size(); ++i) {
    const double a = SphereIncidenceDeg(s.points[i], Eigen::Vector3d::Zero());
    const double b = SphereIncidenceDeg(s.points[i], Eigen::Vector3d(0, 0, 3));
    const int expected = (a <= 75.0) + (b <= 75.0);
    twice += count[i] == 2;
    none += count[i] == 0;
    if (count[i] != expected) {
      ++disagree;
      EXPECT_TRUE(std::abs(a - 75.0) < 2.0 || std::abs(b - 75.0) < 2.0) << "sample " << i;
    }
  }
  // Each camera's cap ends about 64° from its pole (75° incidence from 1.5 m): a belt of ~44 % is
  // seen by neither and no point by both.
  EXPECT_EQ(twice, 0);
  EXPECT_GT(none, 0.1 * s.points.size());
  EXPECT_LT(disagree, 0.01 * s.points.size());

  // With a 90° limit each cap reaches the tangent cone (acos(0.3 / 1.5) = 78.5° from its pole):
  // the belt shrinks to ~20 %.
  ASSERT_OK_AND_ASSIGN(const std::vector<uint8_t> wide,
                       CountObservingCameras(rig, mesh, s.points, s.triangles, {.max_incidence_deg = 90}));
  int wide_none = 0;
  for (uint8_t c : wide) wide_none += c == 0;
  EXPECT_LT(wide_none, none);
}

TEST(SurfaceVisibilityTest, RangeAndBadInput) {
  TriangleMesh mesh;
  AddSphere(&mesh);
  calib::Rig rig;
  rig.sensors.push_back(Camera("front", Transform::Identity()));
  rig.sensors[0].max_depth_m = 1.1;  // the sphere starts at 1.2 m
  ASSERT_OK_AND_ASSIGN(const MeshSamples s, SampleMeshSurface(mesh, {.num_samples = 2000, .seed = 6}));
  ASSERT_OK_AND_ASSIGN(const std::vector<uint8_t> count, CountObservingCameras(rig, mesh, s.points, s.triangles));
  for (uint8_t c : count) EXPECT_EQ(c, 0);

  const std::vector<int> short_triangles(s.triangles.begin(), s.triangles.end() - 1);
  const Status mismatch = CountObservingCameras(rig, mesh, s.points, short_triangles).status();
  EXPECT_EQ(mismatch.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(mismatch.message(), HasSubstr("one per point"));
  std::vector<int> bad = s.triangles;
  bad[7] = static_cast<int>(mesh.triangles.size());
  const Status range = CountObservingCameras(rig, mesh, s.points, bad).status();
  EXPECT_THAT(range.message(), HasSubstr("triangles[7]"));
  const Status incidence =
      CountObservingCameras(rig, mesh, s.points, s.triangles, {.max_incidence_deg = 120}).status();
  EXPECT_THAT(incidence.message(), HasSubstr("max_incidence_deg"));
}

}  // namespace
}  // namespace holocap::capture
