// Which points of a surface a rig's depth cameras can observe: the part of the ground truth a
// reconstruction can be asked to recover. `holocap eval` splits completeness into the observed
// surface and the rest with it, so a shortfall reads as the rig's coverage (surface no camera
// sees) or as the pipeline's.
//
// A point on triangle t is observed by a depth camera when, in that camera's pinhole model (the
// simulator's render before lens distortion):
//   - it lies in front of the camera within the sensor's range [min_depth_m, max_depth_m] and
//     projects inside the image;
//   - t's front faces the camera, at no more than `max_incidence_deg` between the ray and t's
//     normal (the sensor model drops pixels beyond that: sensor_model.h step 1);
//   - it is not occluded: the z-buffer of the mesh (back faces culled, as the simulator renders)
//     at its pixel holds t itself, or a depth within `depth_tolerance_m` plus the depth change of t
//     over one pixel.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::vector<uint8_t> views,
//                            CountObservingCameras(rig, gt_mesh, samples.points, samples.triangles));
//   // views[i] == 0: no depth camera of the rig sees sample i
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <span>
#include <vector>

#include "calib/rig.h"
#include "core/mesh.h"
#include "core/status.h"

namespace holocap::capture {

struct SurfaceVisibilityOptions {
  double max_incidence_deg = 75.0;  // SensorModelOptions::max_incidence_deg's default
  double depth_tolerance_m = 0.005;

  // kInvalidArgument naming the field.
  Status Validate() const;
};

// For each point (world frame, on mesh triangle triangles[i]), how many of the rig's depth
// cameras observe it (saturating at 255). kInvalidArgument when the spans differ in length, a
// triangle index is out of range, or the mesh is empty.
Result<std::vector<uint8_t>> CountObservingCameras(const calib::Rig& rig, const TriangleMesh& mesh,
                                                   std::span<const Eigen::Vector3d> points,
                                                   std::span<const int> triangles,
                                                   const SurfaceVisibilityOptions& options = {});

}  // namespace holocap::capture
