#include "capture/import/seven_scenes_importer.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cmath>
#include <regex>

#include "capture/image_io.h"
#include "capture/sequence.h"
#include "core/se3.h"

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;

fs::path FramePath(const fs::path& dir, int64_t frame, std::string_view suffix) {
  return dir / fmt::format("frame-{:06d}.{}", frame, suffix);
}

Result<Transform> ReadPose(const fs::path& path) {
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> v, internal::ReadNumberFile(path));
  if (v.size() != 16)
    return InvalidArgumentError(fmt::format("{}: expected a 4x4 matrix (16 numbers), got {}", path.string(), v.size()));
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = v[r * 4 + c];
  // KinectFusion's poses are orthonormal to about 3e-4 only; anything far worse is not a pose.
  if (!IsRigid(m, 1e-2))
    return InvalidArgumentError(fmt::format("{}: not a rigid camera-to-world transform", path.string()));
  Transform t = Transform::Identity();
  t.linear() = NearestRotation(m.topLeftCorner<3, 3>());
  t.translation() = m.topRightCorner<3, 1>();
  return t;
}

}  // namespace

Result<ImportSummary> ImportSevenScenes(const ImportOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(options.in_dir, ec))
    return NotFoundError(fmt::format("{}: no such 7-Scenes folder", options.in_dir.string()));
  fs::path frames_dir = options.in_dir;
  if (!fs::exists(FramePath(frames_dir, 0, "depth.png"), ec) &&
      fs::exists(FramePath(options.in_dir / "frames", 0, "depth.png"), ec))
    frames_dir = options.in_dir / "frames";

  // Count the frames: frame-NNNNNN.depth.png, numbered from 0 without gaps.
  const std::regex pattern(R"(frame-(\d{6})\.depth\.png)");
  int64_t max_index = -1, count = 0;
  for (const fs::directory_entry& e : fs::directory_iterator(frames_dir, ec)) {
    std::smatch m;
    const std::string name = e.path().filename().string();
    if (std::regex_match(name, m, pattern)) {
      max_index = std::max<int64_t>(max_index, std::stoll(m[1].str()));
      ++count;
    }
  }
  if (ec) return NotFoundError(fmt::format("{}: cannot list the folder: {}", frames_dir.string(), ec.message()));
  if (count == 0)
    return NotFoundError(fmt::format("{}: no frame-NNNNNN.depth.png files (is this a 7-Scenes seq-NN folder?)",
                                     frames_dir.string()));
  ImportSummary summary;
  summary.source_frames = count;
  if (max_index + 1 != count) {
    for (int64_t i = 0; i <= max_index; ++i)
      if (!fs::exists(FramePath(frames_dir, i, "depth.png"), ec))
        return NotFoundError(fmt::format("{}: missing ({} depth frames found, numbered up to {}; frames must be "
                                         "numbered 0, 1, 2, ... without gaps)",
                                         FramePath(frames_dir, i, "depth.png").string(), count, max_index));
  }
  const int64_t n = options.max_frames >= 0 ? std::min(options.max_frames, count) : count;

  double fx = 585, fy = 585, cx = 320, cy = 240;
  summary.intrinsics_source = "nominal 7-Scenes intrinsics (fx = fy = 585, cx = 320, cy = 240)";
  for (const fs::path& k_path : {options.in_dir / "camera-intrinsics.txt", frames_dir / "camera-intrinsics.txt"}) {
    if (!fs::exists(k_path, ec)) continue;
    HOLOCAP_ASSIGN_OR_RETURN(std::vector<double> k, internal::ReadNumberFile(k_path));
    if (k.size() != 9 || k[1] != 0 || k[3] != 0 || k[6] != 0 || k[7] != 0 || k[8] != 1)
      return InvalidArgumentError(fmt::format("{}: expected a 3x3 intrinsic matrix [fx 0 cx; 0 fy cy; 0 0 1]",
                                              k_path.string()));
    fx = k[0], cx = k[2], fy = k[4], cy = k[5];
    summary.intrinsics_source = k_path.string();
    break;
  }

  HOLOCAP_ASSIGN_OR_RETURN(DepthImage first_depth, ReadDepthPng(FramePath(frames_dir, 0, "depth.png"), 0.001));
  const fs::path first_color = FramePath(frames_dir, 0, "color.jpg");
  HOLOCAP_ASSIGN_OR_RETURN(ImageShape color_shape, ProbeImage(first_color));
  HOLOCAP_ASSIGN_OR_RETURN(Transform first_pose, ReadPose(FramePath(frames_dir, 0, "pose.txt")));

  calib::Sensor sensor;
  sensor.id = "kinect";
  sensor.serial = "7scenes";
  sensor.depth = CameraModel::Pinhole(first_depth.width(), first_depth.height(), fx, fy, cx, cy);
  sensor.depth_unit_m = 0.001;
  sensor.min_depth_m = 0.4;  // Kinect v1 working range
  sensor.max_depth_m = 8.0;
  // 7-Scenes gives no colour calibration: the depth intrinsics scaled to the colour size.
  const double sx = double(color_shape.width) / first_depth.width(), sy = double(color_shape.height) / first_depth.height();
  sensor.color = CameraModel::Pinhole(color_shape.width, color_shape.height, fx * sx, fy * sy, cx * sx, cy * sy);
  sensor.world_T_depth = first_pose;
  calib::Rig rig;
  rig.sensors.push_back(sensor);

  SequenceInfo info;
  info.name = options.name.empty() ? fs::absolute(options.in_dir).lexically_normal().filename().string() : options.name;
  if (info.name.empty()) info.name = "7scenes";
  info.fps = kSevenScenesFps;
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SequenceWriter> writer,
                           SequenceWriter::Create(options.out_dir, info, rig, {.overwrite = options.overwrite}));
  std::vector<TimedPose> poses;
  poses.reserve(n);
  for (int64_t i = 0; i < n; ++i) {
    const fs::path depth_path = FramePath(frames_dir, i, "depth.png");
    HOLOCAP_ASSIGN_OR_RETURN(DepthImage depth, i == 0 ? Result<DepthImage>(first_depth) : ReadDepthPng(depth_path, 0.001));
    if (depth.width() != sensor.depth.width || depth.height() != sensor.depth.height)
      return InvalidArgumentError(fmt::format("{}: image is {}x{}, frame 0 is {}x{}", depth_path.string(),
                                              depth.width(), depth.height(), sensor.depth.width, sensor.depth.height));
    for (uint16_t& c : depth.counts.pixels()) {
      if (c == 65535) {
        c = 0;
        ++summary.invalid_depth_pixels;
      }
    }
    HOLOCAP_ASSIGN_OR_RETURN(Transform pose, i == 0 ? Result<Transform>(first_pose) : ReadPose(FramePath(frames_dir, i, "pose.txt")));
    FrameSet set;
    set.index = i;
    set.rig_time_ns = std::llround(i * 1e9 / kSevenScenesFps);
    Frame frame;
    frame.sensor_index = 0;
    frame.stamp_ns = set.rig_time_ns;
    frame.depth = std::move(depth);
    set.frames.push_back(std::move(frame));
    HOLOCAP_RETURN_IF_ERROR(writer->WriteFrameSet(set));
    HOLOCAP_RETURN_IF_ERROR(writer->CopyColorFile(0, i, FramePath(frames_dir, i, "color.jpg")));
    poses.push_back({.timestamp_s = i / kSevenScenesFps, .world_T_sensor = pose});
  }
  HOLOCAP_RETURN_IF_ERROR(writer->WriteGroundTruthTrajectory(poses));
  HOLOCAP_RETURN_IF_ERROR(writer->Finish());
  summary.frames_written = n;
  summary.trajectory = true;
  return summary;
}

}  // namespace holocap::capture
