// rig.yaml reading and writing with validation, and calibration import from OpenCV FileStorage
// YAML and Kalibr camchain.yaml (all parsed with yaml-cpp through core/config.h; cv::FileStorage
// cannot read Kalibr files). The rig.yaml layout is documented in docs/sequence-format.md.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(calib::Rig rig, calib::LoadRig("takes/walk/rig.yaml"));
//   // "rig.yaml:5:7: missing key 'sensors[0].depth.K'"
//   HOLOCAP_RETURN_IF_ERROR(calib::SaveRig(rig, "out/rig.yaml"));  // exact round trip
#pragma once

#include <string>

#include "calib/rig.h"
#include "core/config.h"
#include "core/status.h"

namespace holocap::calib {

// Reads and validates a rig.yaml. kNotFound when the file cannot be read or a required key is
// missing; kInvalidArgument for malformed YAML, a wrong type, an unknown key, a bad id, a
// non-rigid transform or a bad range. Every message names the file, the line and the key path
// ("rig.yaml:12:7: key 'sensors[1].depth.K': expected 4 numbers [fx, fy, cx, cy], got 3").
Result<Rig> LoadRig(const std::string& path);

// The same on an already loaded document; `root` is the map holding `sensors:`.
Result<Rig> ParseRig(const ConfigNode& root);

// Writes `rig` (validated first) as rig.yaml. Numbers are written in their shortest exact decimal
// form, so LoadRig(SaveRig(rig)) gives back the same doubles bit for bit. Atomic: a temporary
// file beside `path`, then rename. kInvalidArgument for an invalid rig, kDataLoss when the write
// fails (disk full, permissions); the previous file, if any, is then left untouched.
Status SaveRig(const Rig& rig, const std::string& path);

// The rig as rig.yaml text (what SaveRig writes).
std::string RigToYaml(const Rig& rig);

struct OpenCvImportOptions {
  std::string sensor_id = "cam0";
  // R and T, when present, are taken as camera_T_world (x_cam = R x_world + T, the convention of
  // cv::calibrateCamera's per-view extrinsics and cv::solvePnP); T is multiplied by this to give
  // metres (e.g. 0.001 when the target was measured in mm).
  double translation_unit_m = 1.0;
  double depth_unit_m = 0.001;  // depth unit of the resulting sensor
};

// A one-sensor rig from an OpenCV FileStorage YAML (cv::FileStorage output, "%YAML:1.0" header
// and `!!opencv-matrix {rows, cols, dt, data}` nodes): camera_matrix (3x3),
// distortion_coefficients (4 or 5 values; more only when the extra ones are zero), image_width,
// image_height, optional R (3x3 or a 3-vector Rodrigues rotation) and T (3 values). The camera
// is used for both the depth and the colour model (color_T_depth = identity); edit the result
// for a real depth/colour pair. Errors name the file, line and key.
Result<Rig> ImportOpenCvCalibration(const std::string& path, const OpenCvImportOptions& options = {});

// A rig from a Kalibr camchain.yaml: one sensor per camN (id "camN"; depth and colour both set to
// that camera), pinhole intrinsics [fu fv pu pv], distortion_model radtan → brown_conrady
// [k1 k2 p1 p2 0] (none → no distortion; equidistant is rejected: CameraModel has no fisheye
// model), resolution [w h]. T_cn_cnm1 (camera n from camera n−1) is composed along the chain,
// and cam0 is the world: world_T_depth(camN) = (T_cn_cnm1(N) ⋯ T_cn_cnm1(1))⁻¹.
Result<Rig> ImportKalibrCamchain(const std::string& path, double depth_unit_m = 0.001);

}  // namespace holocap::calib
