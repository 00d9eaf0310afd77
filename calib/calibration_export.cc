#include "calib/calibration_export.h"

#include <fmt/format.h>

namespace holocap::calib {
namespace {

const CameraModel& Camera(const Sensor& s, ExportCamera camera) {
  return camera == ExportCamera::kColor ? s.color : s.depth;
}

Transform WorldTCamera(const Sensor& s, ExportCamera camera) {
  return camera == ExportCamera::kColor ? s.world_T_color() : s.world_T_depth;
}

std::string Row(const double* v, int n) {
  std::string out = "[";
  for (int i = 0; i < n; ++i) out += fmt::format("{}{}", i ? ", " : "", v[i]);
  return out + "]";
}

std::string OpenCvMatrix(const char* name, int rows, int cols, const double* v) {
  std::string data;
  for (int i = 0; i < rows * cols; ++i) data += fmt::format("{}{}", i ? ", " : "", v[i]);
  return fmt::format("{}: !!opencv-matrix\n   rows: {}\n   cols: {}\n   dt: d\n   data: [ {} ]\n", name, rows, cols,
                     data);
}

}  // namespace

Result<std::string> RigToKalibrCamchain(const Rig& rig, ExportCamera camera) {
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext("Kalibr export"));
  std::string out;
  const char* kind = camera == ExportCamera::kColor ? "color" : "depth";
  for (size_t i = 0; i < rig.sensors.size(); ++i) {
    const Sensor& s = rig.sensors[i];
    const CameraModel& c = Camera(s, camera);
    if (!c.distortion.IsNone() && c.distortion.k[4] != 0)
      return InvalidArgumentError(fmt::format(
          "Kalibr export: sensor '{}' ({} camera) has k3 = {}, which Kalibr's radtan model cannot hold; calibrate "
          "with --fix-k3, or export OpenCV YAML instead",
          s.id, kind, c.distortion.k[4]));
    out += fmt::format("cam{}:\n  camera_model: pinhole\n", i);
    const double k[4] = {c.fx, c.fy, c.cx, c.cy};
    out += fmt::format("  intrinsics: {}\n", Row(k, 4));
    if (c.distortion.IsNone()) {
      out += "  distortion_model: none\n  distortion_coeffs: [0, 0, 0, 0]\n";
    } else {
      out += fmt::format("  distortion_model: radtan\n  distortion_coeffs: {}\n", Row(c.distortion.k.data(), 4));
    }
    out += fmt::format("  resolution: [{}, {}]\n  rostopic: /{}/{}\n", c.width, c.height, s.id, kind);
    if (i > 0) {
      const Transform t = WorldTCamera(s, camera).inverse() * WorldTCamera(rig.sensors[i - 1], camera);
      out += "  T_cn_cnm1:\n";
      for (int r = 0; r < 4; ++r) {
        const double row[4] = {t.matrix()(r, 0), t.matrix()(r, 1), t.matrix()(r, 2), t.matrix()(r, 3)};
        out += fmt::format("  - {}\n", Row(row, 4));
      }
    }
  }
  return out;
}

Result<std::string> SensorToOpenCvYaml(const Rig& rig, const std::string& sensor_id, ExportCamera camera) {
  const Sensor* s = rig.Find(sensor_id);
  if (s == nullptr) return NotFoundError(fmt::format("OpenCV export: no sensor '{}' in the rig", sensor_id));
  const CameraModel& c = Camera(*s, camera);
  const Transform camera_T_world = WorldTCamera(*s, camera).inverse();
  std::string out = "%YAML:1.0\n---\n";
  out += fmt::format("image_width: {}\nimage_height: {}\n", c.width, c.height);
  const double k[9] = {c.fx, 0, c.cx, 0, c.fy, c.cy, 0, 0, 1};
  out += OpenCvMatrix("camera_matrix", 3, 3, k);
  double d[5] = {0, 0, 0, 0, 0};
  if (!c.distortion.IsNone())
    for (int i = 0; i < 5; ++i) d[i] = c.distortion.k[i];
  out += OpenCvMatrix("distortion_coefficients", 5, 1, d);
  double r[9], t[3];
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) r[3 * a + b] = camera_T_world.linear()(a, b);
    t[a] = camera_T_world.translation()(a);
  }
  out += OpenCvMatrix("R", 3, 3, r);
  out += OpenCvMatrix("T", 3, 1, t);
  return out;
}

}  // namespace holocap::calib
