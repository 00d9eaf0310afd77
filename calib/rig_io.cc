#include "calib/rig_io.h"

#include "core/file_io.h"
#include "core/se3.h"

#include <fmt/format.h>
#include <unistd.h>

#include <Eigen/Geometry>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

namespace holocap::calib {
namespace {

namespace fs = std::filesystem;

// `key` of `node` as exactly `n` numbers; `what` describes them for the message.
Result<std::vector<double>> GetNumbers(const ConfigNode& node, std::string_view key, size_t n,
                                       std::string_view what) {
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode child, node.Child(key));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> v, child.As<std::vector<double>>());
  if (v.size() != n) return child.Error(fmt::format("expected {} numbers {}, got {}", n, what, v.size()));
  return v;
}

Result<std::array<int, 2>> GetSize(const ConfigNode& node, std::string_view key) {
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode child, node.Child(key));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<int> v, child.As<std::vector<int>>());
  if (v.size() != 2) return child.Error(fmt::format("expected 2 integers [width, height], got {}", v.size()));
  if (v[0] <= 0 || v[1] <= 0) return child.Error(fmt::format("size [{}, {}] must be positive", v[0], v[1]));
  return std::array<int, 2>{v[0], v[1]};
}

Result<Transform> GetTransform(const ConfigNode& node, std::string_view key) {
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode child, node.Child(key));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> v, GetNumbers(node, key, 16, "(a 4x4 matrix, row-major)"));
  std::array<double, 16> a;
  std::copy(v.begin(), v.end(), a.begin());
  const Transform t = TransformFromRowMajor(a);
  if (!IsRigid(t.matrix(), 1e-5))
    return child.Error(
        "is not a rigid transform (the rotation block must be orthonormal with det +1 and the last row "
        "[0, 0, 0, 1]; check the row-major order)");
  return t;
}

Result<Distortion> ParseDistortion(const ConfigNode& camera) {
  if (!camera.Has("distortion")) return Distortion::None();
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode d, camera.Child("distortion"));
  if (!d.IsMap()) return d.Error("expected a map such as {model: none} or {model: brown_conrady, k: [k1, k2, p1, p2, k3]}");
  HOLOCAP_RETURN_IF_ERROR(d.CheckKnownKeys({"model", "k"}));
  HOLOCAP_ASSIGN_OR_RETURN(std::string model, d.Get<std::string>("model"));
  if (model == "none") {
    if (d.Has("k")) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode k, d.Child("k"));
      return k.Error("model 'none' takes no coefficients (use model: brown_conrady)");
    }
    return Distortion::None();
  }
  if (model != "brown_conrady") {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode m, d.Child("model"));
    return m.Error(fmt::format("unknown distortion model '{}' (expected none or brown_conrady)", model));
  }
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> k, GetNumbers(d, "k", 5, "[k1, k2, p1, p2, k3]"));
  return Distortion::BrownConrady(k[0], k[1], k[2], k[3], k[4]);
}

Result<CameraModel> ParseCamera(const ConfigNode& camera) {
  using Size = std::array<int, 2>;
  HOLOCAP_ASSIGN_OR_RETURN(Size size, GetSize(camera, "size"));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> k, GetNumbers(camera, "K", 4, "[fx, fy, cx, cy]"));
  HOLOCAP_ASSIGN_OR_RETURN(Distortion distortion, ParseDistortion(camera));
  CameraModel model = CameraModel::Pinhole(size[0], size[1], k[0], k[1], k[2], k[3], distortion);
  if (Status s = model.Validate(); !s.ok()) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode kn, camera.Child("K"));
    return kn.Error(s.message());
  }
  return model;
}

bool ValidId(const std::string& id) {
  if (id.empty()) return false;
  for (char c : id)
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-')) return false;
  return true;
}

Result<Sensor> ParseSensor(const ConfigNode& s) {
  if (!s.IsMap()) return s.Error("expected a map with id, depth, color, color_T_depth, world_T_depth");
  HOLOCAP_RETURN_IF_ERROR(s.CheckKnownKeys(
      {"id", "serial", "depth", "color", "color_T_depth", "world_T_depth", "time_offset_ns"}));
  Sensor sensor;
  HOLOCAP_ASSIGN_OR_RETURN(sensor.id, s.Get<std::string>("id"));
  if (!ValidId(sensor.id)) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode id, s.Child("id"));
    return id.Error(fmt::format("sensor id '{}' must match [a-z0-9_-]+ (it is also the folder name)", sensor.id));
  }
  HOLOCAP_ASSIGN_OR_RETURN(sensor.serial, s.GetOr<std::string>("serial", ""));

  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode depth, s.Child("depth"));
  HOLOCAP_RETURN_IF_ERROR(depth.CheckKnownKeys({"size", "K", "distortion", "unit_m", "range_m"}));
  HOLOCAP_ASSIGN_OR_RETURN(sensor.depth, ParseCamera(depth));
  HOLOCAP_ASSIGN_OR_RETURN(sensor.depth_unit_m, depth.Get<double>("unit_m"));
  if (!(sensor.depth_unit_m > 0)) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode u, depth.Child("unit_m"));
    return u.Error(fmt::format("must be positive (metres per depth count, e.g. 0.001), got {}", sensor.depth_unit_m));
  }
  if (depth.Has("range_m")) {
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> r, GetNumbers(depth, "range_m", 2, "[min, max] in metres"));
    if (!(r[0] >= 0 && r[1] > r[0])) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode rn, depth.Child("range_m"));
      return rn.Error(fmt::format("[{}, {}] must satisfy 0 <= min < max", r[0], r[1]));
    }
    sensor.min_depth_m = r[0];
    sensor.max_depth_m = r[1];
  }

  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode color, s.Child("color"));
  HOLOCAP_RETURN_IF_ERROR(color.CheckKnownKeys({"size", "K", "distortion"}));
  HOLOCAP_ASSIGN_OR_RETURN(sensor.color, ParseCamera(color));

  HOLOCAP_ASSIGN_OR_RETURN(sensor.color_T_depth, GetTransform(s, "color_T_depth"));
  HOLOCAP_ASSIGN_OR_RETURN(sensor.world_T_depth, GetTransform(s, "world_T_depth"));
  HOLOCAP_ASSIGN_OR_RETURN(sensor.time_offset_ns, s.GetOr<int64_t>("time_offset_ns", 0));
  return sensor;
}

// Shortest decimal text that reads back as the same double ({fmt}'s default for "{}").
std::string Num(double v) { return fmt::format("{}", v); }

std::string Numbers(const double* v, size_t n) {
  std::string out = "[";
  for (size_t i = 0; i < n; ++i) out += (i ? ", " : "") + Num(v[i]);
  return out + "]";
}

// A YAML double-quoted scalar (written by hand: the emitter's output style is not ours to pick).
std::string Quoted(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += static_cast<char>(c);
    } else if (c < 0x20 || c == 0x7f) {
      out += fmt::format("\\x{:02x}", c);
    } else {
      out += static_cast<char>(c);
    }
  }
  return out + "\"";
}

std::string CameraYaml(const CameraModel& c, const std::string& indent) {
  std::string out;
  out += fmt::format("{}size: [{}, {}]\n", indent, c.width, c.height);
  const double k[4] = {c.fx, c.fy, c.cx, c.cy};
  out += fmt::format("{}K: {}\n", indent, Numbers(k, 4));
  if (c.distortion.model == Distortion::Model::kNone)
    out += fmt::format("{}distortion: {{model: none}}\n", indent);
  else
    out += fmt::format("{}distortion: {{model: brown_conrady, k: {}}}\n", indent, Numbers(c.distortion.k.data(), 5));
  return out;
}


Result<std::string> ReadText(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return NotFoundError(fmt::format("{}: no such file (check the path)", path));
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(fmt::format("{}: cannot open the file", path));
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return DataLossError(fmt::format("{}: read error", path));
  return ss.str();
}

// An OpenCV FileStorage matrix node {rows, cols, dt, data}; `expected` lists the accepted shapes.
Result<Eigen::MatrixXd> GetOpenCvMatrix(const ConfigNode& root, std::string_view key) {
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode m, root.Child(key));
  if (!m.IsMap()) return m.Error("expected an OpenCV matrix (!!opencv-matrix with rows, cols, dt, data)");
  HOLOCAP_RETURN_IF_ERROR(m.CheckKnownKeys({"rows", "cols", "dt", "data"}));
  HOLOCAP_ASSIGN_OR_RETURN(int rows, m.Get<int>("rows"));
  HOLOCAP_ASSIGN_OR_RETURN(int cols, m.Get<int>("cols"));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> data, m.Get<std::vector<double>>("data"));
  if (rows <= 0 || cols <= 0 || data.size() != static_cast<size_t>(rows) * cols)
    return m.Error(fmt::format("rows x cols = {} x {} but data has {} values", rows, cols, data.size()));
  Eigen::MatrixXd out(rows, cols);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) out(r, c) = data[static_cast<size_t>(r) * cols + c];
  return out;
}

}  // namespace

Result<Rig> ParseRig(const ConfigNode& root) {
  if (!root.IsMap()) return root.Error("expected a map with a 'sensors' list");
  HOLOCAP_RETURN_IF_ERROR(root.CheckKnownKeys({"sensors"}));
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode sensors, root.Child("sensors"));
  if (!sensors.IsSequence() || sensors.size() == 0)
    return sensors.Error("expected a non-empty list of sensors (- id: bar0 ...)");
  Rig rig;
  for (size_t i = 0; i < sensors.size(); ++i) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode s, sensors.Element(i));
    HOLOCAP_ASSIGN_OR_RETURN(Sensor sensor, ParseSensor(s));
    if (rig.Find(sensor.id) != nullptr) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode id, s.Child("id"));
      return id.Error(fmt::format("sensor id '{}' appears twice (ids must be unique)", sensor.id));
    }
    rig.sensors.push_back(std::move(sensor));
  }
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext(root.file()));
  return rig;
}

Result<Rig> LoadRig(const std::string& path) {
  HOLOCAP_ASSIGN_OR_RETURN(Config config, Config::Load(path));
  return ParseRig(config.root());
}

std::string RigToYaml(const Rig& rig) {
  std::string out = "# holocap rig (docs/sequence-format.md). K: fx, fy, cx, cy in pixels; transforms 4x4 row-major.\n";
  out += "sensors:\n";
  for (const Sensor& s : rig.sensors) {
    out += fmt::format("  - id: {}\n", s.id);
    out += fmt::format("    serial: {}\n", Quoted(s.serial));
    out += "    depth:\n";
    out += CameraYaml(s.depth, "      ");
    out += fmt::format("      unit_m: {}\n", Num(s.depth_unit_m));
    out += fmt::format("      range_m: [{}, {}]\n", Num(s.min_depth_m), Num(s.max_depth_m));
    out += "    color:\n";
    out += CameraYaml(s.color, "      ");
    out += fmt::format("    color_T_depth: {}\n", Numbers(TransformToRowMajor(s.color_T_depth).data(), 16));
    out += fmt::format("    world_T_depth: {}\n", Numbers(TransformToRowMajor(s.world_T_depth).data(), 16));
    out += fmt::format("    time_offset_ns: {}\n", s.time_offset_ns);
  }
  return out;
}

Status SaveRig(const Rig& rig, const std::string& path) {
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext(fmt::format("{}: not written", path)));
  return WriteFileAtomically(path, RigToYaml(rig));
}

Result<Rig> ImportOpenCvCalibration(const std::string& path, const OpenCvImportOptions& options) {
  HOLOCAP_ASSIGN_OR_RETURN(std::string text, ReadText(path));
  // cv::FileStorage writes a "%YAML:1.0" directive, which is not YAML 1.2 syntax; blank that line
  // (keeping the line numbers of everything else) before yaml-cpp sees it.
  if (text.rfind("%YAML", 0) == 0) {
    const size_t eol = text.find('\n');
    text = eol == std::string::npos ? std::string() : text.substr(eol);
  }
  HOLOCAP_ASSIGN_OR_RETURN(Config config, Config::Parse(text, path));
  const ConfigNode root = config.root();
  HOLOCAP_ASSIGN_OR_RETURN(Eigen::MatrixXd k, GetOpenCvMatrix(root, "camera_matrix"));
  if (k.rows() != 3 || k.cols() != 3) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, root.Child("camera_matrix"));
    return n.Error(fmt::format("expected a 3x3 matrix, got {}x{}", k.rows(), k.cols()));
  }
  HOLOCAP_ASSIGN_OR_RETURN(int width, root.Get<int>("image_width"));
  HOLOCAP_ASSIGN_OR_RETURN(int height, root.Get<int>("image_height"));
  Distortion distortion = Distortion::None();
  if (root.Has("distortion_coefficients")) {
    HOLOCAP_ASSIGN_OR_RETURN(Eigen::MatrixXd d, GetOpenCvMatrix(root, "distortion_coefficients"));
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode dn, root.Child("distortion_coefficients"));
    if (d.rows() != 1 && d.cols() != 1) return dn.Error("expected a row or column vector");
    const Eigen::VectorXd v = Eigen::Map<const Eigen::VectorXd>(d.data(), d.size());
    if (v.size() < 4) return dn.Error(fmt::format("expected 4 or 5 coefficients (k1 k2 p1 p2 [k3]), got {}", v.size()));
    for (Eigen::Index i = 5; i < v.size(); ++i)
      if (v[i] != 0)
        return dn.Error(fmt::format(
            "coefficient {} is {}: the rational/thin-prism/tilted models (8, 12, 14 values) are not supported, "
            "only k1 k2 p1 p2 k3",
            i, v[i]));
    distortion = Distortion::BrownConrady(v[0], v[1], v[2], v[3], v.size() > 4 ? v[4] : 0.0);
    if (distortion.IsNone()) distortion = Distortion::None();
  }
  Sensor sensor;
  sensor.id = options.sensor_id;
  sensor.depth = CameraModel::Pinhole(width, height, k(0, 0), k(1, 1), k(0, 2), k(1, 2), distortion);
  sensor.color = sensor.depth;
  sensor.depth_unit_m = options.depth_unit_m;
  if (root.Has("R") != root.Has("T"))
    return InvalidArgumentError(fmt::format("{}: R and T must be given together (found only {})", path,
                                            root.Has("R") ? "R" : "T"));
  if (root.Has("R")) {
    HOLOCAP_ASSIGN_OR_RETURN(Eigen::MatrixXd r, GetOpenCvMatrix(root, "R"));
    HOLOCAP_ASSIGN_OR_RETURN(Eigen::MatrixXd t, GetOpenCvMatrix(root, "T"));
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode rn, root.Child("R"));
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode tn, root.Child("T"));
    Eigen::Matrix3d rotation;
    if (r.rows() == 3 && r.cols() == 3) {
      rotation = r;
    } else if (r.size() == 3) {
      const Eigen::Vector3d w(r(0), r(1), r(2));  // Rodrigues vector
      rotation = w.norm() > 0 ? Eigen::AngleAxisd(w.norm(), w.normalized()).toRotationMatrix()
                              : Eigen::Matrix3d::Identity();
    } else {
      return rn.Error(fmt::format("expected a 3x3 rotation or a 3-vector, got {}x{}", r.rows(), r.cols()));
    }
    if (t.size() != 3) return tn.Error(fmt::format("expected 3 values, got {}", t.size()));
    Transform camera_T_world = Transform::Identity();
    camera_T_world.linear() = rotation;
    camera_T_world.translation() = Eigen::Vector3d(t(0), t(1), t(2)) * options.translation_unit_m;
    if (!IsRigid(camera_T_world.matrix(), 1e-5)) return rn.Error("is not a rotation (orthonormal, det +1)");
    sensor.world_T_depth = camera_T_world.inverse();
  }
  Rig rig;
  rig.sensors.push_back(std::move(sensor));
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext(path));
  return rig;
}

Result<Rig> ImportKalibrCamchain(const std::string& path, double depth_unit_m) {
  HOLOCAP_ASSIGN_OR_RETURN(Config config, Config::Load(path));
  const ConfigNode root = config.root();
  if (!root.IsMap() || !root.Has("cam0"))
    return InvalidArgumentError(fmt::format("{}: expected a Kalibr camchain with cam0, cam1, ... at the top level", path));
  std::vector<std::string_view> allowed;
  std::vector<std::string> names;
  for (int i = 0; root.Has(fmt::format("cam{}", i)); ++i) names.push_back(fmt::format("cam{}", i));
  for (const std::string& n : names) allowed.push_back(n);
  HOLOCAP_RETURN_IF_ERROR(root.CheckKnownKeys(allowed));

  Rig rig;
  Transform camn_T_cam0 = Transform::Identity();
  for (size_t i = 0; i < names.size(); ++i) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode cam, root.Child(names[i]));
    HOLOCAP_RETURN_IF_ERROR(cam.CheckKnownKeys({"camera_model", "intrinsics", "distortion_model", "distortion_coeffs",
                                                "resolution", "rostopic", "T_cn_cnm1", "T_cam_imu",
                                                "timeshift_cam_imu", "cam_overlaps"}));
    HOLOCAP_ASSIGN_OR_RETURN(std::string model, cam.GetOr<std::string>("camera_model", "pinhole"));
    if (model != "pinhole") {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode m, cam.Child("camera_model"));
      return m.Error(fmt::format("camera model '{}' is not supported (only pinhole)", model));
    }
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> k, GetNumbers(cam, "intrinsics", 4, "[fu, fv, pu, pv]"));
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<int> res, cam.Get<std::vector<int>>("resolution"));
    if (res.size() != 2) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode r, cam.Child("resolution"));
      return r.Error(fmt::format("expected [width, height], got {} values", res.size()));
    }
    HOLOCAP_ASSIGN_OR_RETURN(std::string dmodel, cam.GetOr<std::string>("distortion_model", "none"));
    Distortion distortion = Distortion::None();
    if (dmodel == "radtan") {
      HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> d, GetNumbers(cam, "distortion_coeffs", 4, "[k1, k2, p1, p2]"));
      distortion = Distortion::BrownConrady(d[0], d[1], d[2], d[3], 0.0);
    } else if (dmodel != "none") {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode m, cam.Child("distortion_model"));
      return m.Error(fmt::format("distortion model '{}' is not supported (radtan or none; holocap has no "
                                 "equidistant/fisheye model yet)",
                                 dmodel));
    }
    Sensor sensor;
    sensor.id = names[i];
    sensor.depth = CameraModel::Pinhole(res[0], res[1], k[0], k[1], k[2], k[3], distortion);
    if (Status s = sensor.depth.Validate(); !s.ok()) {
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode kn, cam.Child("intrinsics"));
      return kn.Error(s.message());
    }
    sensor.color = sensor.depth;
    sensor.depth_unit_m = depth_unit_m;
    if (i > 0) {
      // T_cn_cnm1 maps camera n−1 points into camera n; compose: camN_T_cam0 = T_cn_cnm1 · cam(N−1)_T_cam0.
      if (!cam.Has("T_cn_cnm1"))
        return cam.Error(fmt::format("missing key '{}.T_cn_cnm1' (needed to place {} relative to {})", cam.path(),
                                     names[i], names[i - 1]),
                         StatusCode::kNotFound);
      HOLOCAP_ASSIGN_OR_RETURN(ConfigNode tn, cam.Child("T_cn_cnm1"));
      if (!tn.IsSequence() || tn.size() != 4) return tn.Error("expected 4 rows of 4 numbers");
      Eigen::Matrix4d m;
      for (size_t r = 0; r < 4; ++r) {
        HOLOCAP_ASSIGN_OR_RETURN(ConfigNode row, tn.Element(r));
        HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> v, row.As<std::vector<double>>());
        if (v.size() != 4) return row.Error(fmt::format("expected 4 numbers, got {}", v.size()));
        for (int c = 0; c < 4; ++c) m(static_cast<int>(r), c) = v[c];
      }
      if (!IsRigid(m, 1e-5)) {
        // Kalibr prints 8 to 10 digits; re-orthonormalise only what is within printing error.
        if (!IsRigid(m, 1e-4)) return tn.Error("is not a rigid transform");
        m.topLeftCorner<3, 3>() = NearestRotation(m.topLeftCorner<3, 3>());
      }
      Transform t;
      t.matrix() = m;
      camn_T_cam0 = t * camn_T_cam0;
    }
    sensor.world_T_depth = camn_T_cam0.inverse();
    rig.sensors.push_back(std::move(sensor));
  }
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext(path));
  return rig;
}

}  // namespace holocap::calib
