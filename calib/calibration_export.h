// Exports a rig's calibration for other tools: a Kalibr camchain.yaml (one camN per sensor, the
// read side is calib::ImportKalibrCamchain) and one sensor as OpenCV FileStorage YAML (the read side
// is calib::ImportOpenCvCalibration). Numbers are written in their shortest exact decimal form.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(std::string text, calib::RigToKalibrCamchain(rig, calib::ExportCamera::kColor));
//   HOLOCAP_RETURN_IF_ERROR(WriteFileAtomically("camchain.yaml", text));
#pragma once

#include <string>

#include "calib/rig.h"
#include "core/status.h"

namespace holocap::calib {

enum class ExportCamera { kColor, kDepth };

// cam0 … camN in sensor order: pinhole intrinsics [fu fv pu pv], distortion_model radtan [k1 k2
// p1 p2] (none when the camera has no distortion), resolution, rostopic /<id>/<color|depth>, and for
// camN>0 T_cn_cnm1 = camN_T_world · world_T_cam(N−1). kInvalidArgument naming the sensor when k3
// is not zero (Kalibr's radtan has no k3; calibrate with --fix-k3) or the rig is invalid.
Result<std::string> RigToKalibrCamchain(const Rig& rig, ExportCamera camera);

// One sensor's camera in cv::FileStorage YAML: image_width, image_height, camera_matrix,
// distortion_coefficients (k1 k2 p1 p2 k3) and R, T = camera_T_world (x_cam = R x_world + T,
// metres). kNotFound for an unknown sensor id.
Result<std::string> SensorToOpenCvYaml(const Rig& rig, const std::string& sensor_id, ExportCamera camera);

}  // namespace holocap::calib
