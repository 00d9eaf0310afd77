#include "capture/import/tum_importer.h"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <fstream>
#include <sstream>
#include <tuple>

#include "capture/image_io.h"
#include "capture/sequence.h"

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;

struct Entry {
  int64_t stamp_ns = 0;
  double stamp_s = 0;
  std::string file;
};

// rgb.txt / depth.txt: "timestamp filename" per line.
Result<std::vector<Entry>> ReadList(const fs::path& path) {
  std::ifstream in(path);
  if (!in) return NotFoundError(fmt::format("{}: no such file (a TUM folder has rgb.txt and depth.txt)", path.string()));
  std::vector<Entry> entries;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const size_t first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    std::istringstream fields(line);
    std::string stamp, file, extra;
    fields >> stamp >> file;
    Entry e;
    if (file.empty() || (fields >> extra) || !internal::ParseTimestampNs(stamp, &e.stamp_ns))
      return InvalidArgumentError(
          fmt::format("{}:{}: expected 'timestamp filename' (e.g. '1305031102.175304 rgb/1305031102.175304.png'), got "
                      "'{}'",
                      path.string(), line_no, line));
    e.stamp_s = std::stod(stamp);
    e.file = file;
    entries.push_back(std::move(e));
  }
  std::stable_sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) { return a.stamp_ns < b.stamp_ns; });
  return entries;
}

}  // namespace

namespace internal {

bool ParseTimestampNs(std::string_view text, int64_t* ns) {
  if (text.empty()) return false;
  const size_t dot = text.find('.');
  const std::string_view whole = text.substr(0, dot);
  const std::string_view frac = dot == std::string_view::npos ? std::string_view() : text.substr(dot + 1);
  if (whole.empty() || frac.size() > 9) return false;
  int64_t seconds = 0;
  auto [p, ec] = std::from_chars(whole.data(), whole.data() + whole.size(), seconds);
  if (ec != std::errc() || p != whole.data() + whole.size() || seconds < 0) return false;
  int64_t sub = 0;
  for (size_t i = 0; i < 9; ++i) {
    int digit = 0;
    if (i < frac.size()) {
      if (frac[i] < '0' || frac[i] > '9') return false;
      digit = frac[i] - '0';
    }
    sub = sub * 10 + digit;
  }
  if (seconds > INT64_MAX / 1000000000 - 1) return false;
  *ns = seconds * 1000000000 + sub;
  return true;
}

std::vector<std::pair<size_t, size_t>> AssociateNearest(const std::vector<int64_t>& a, const std::vector<int64_t>& b,
                                                        int64_t max_difference_ns) {
  // Candidates within the window (both lists sorted), then associate.py's greedy closest-first.
  std::vector<std::tuple<int64_t, size_t, size_t>> candidates;
  size_t lo = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    while (lo < b.size() && b[lo] <= a[i] - max_difference_ns) ++lo;
    for (size_t j = lo; j < b.size() && b[j] < a[i] + max_difference_ns; ++j)
      candidates.emplace_back(std::llabs(a[i] - b[j]), i, j);
  }
  std::sort(candidates.begin(), candidates.end());
  std::vector<bool> used_a(a.size()), used_b(b.size());
  std::vector<std::pair<size_t, size_t>> matches;
  for (const auto& [diff, i, j] : candidates) {
    if (used_a[i] || used_b[j]) continue;
    used_a[i] = used_b[j] = true;
    matches.emplace_back(i, j);
  }
  std::sort(matches.begin(), matches.end());
  return matches;
}

}  // namespace internal

Result<ImportSummary> ImportTum(const TumImportOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(options.in_dir, ec))
    return NotFoundError(fmt::format("{}: no such TUM folder", options.in_dir.string()));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<Entry> depth, ReadList(options.in_dir / "depth.txt"));
  HOLOCAP_ASSIGN_OR_RETURN(std::vector<Entry> rgb, ReadList(options.in_dir / "rgb.txt"));
  if (depth.empty()) return InvalidArgumentError(fmt::format("{}: lists no images", (options.in_dir / "depth.txt").string()));
  const int64_t window_ns = std::llround(options.max_time_difference_s * 1e9);
  auto stamps = [](const std::vector<Entry>& v) {
    std::vector<int64_t> s;
    for (const Entry& e : v) s.push_back(e.stamp_ns);
    return s;
  };
  ImportSummary summary;
  summary.source_frames = static_cast<int64_t>(depth.size());
  std::vector<std::pair<size_t, size_t>> pairs = internal::AssociateNearest(stamps(depth), stamps(rgb), window_ns);
  summary.skipped_unmatched = static_cast<int64_t>(depth.size() - pairs.size());

  std::vector<TimedPose> gt;
  const fs::path gt_path = options.in_dir / "groundtruth.txt";
  const bool has_gt = fs::exists(gt_path, ec);
  std::vector<Transform> frame_poses;
  if (has_gt) {
    HOLOCAP_ASSIGN_OR_RETURN(gt, ::holocap::ReadTumTrajectory(gt_path.string()));
    std::sort(gt.begin(), gt.end(), [](const TimedPose& a, const TimedPose& b) { return a.timestamp_s < b.timestamp_s; });
    std::vector<int64_t> frame_ns, gt_ns;
    for (const auto& [d, r] : pairs) frame_ns.push_back(depth[d].stamp_ns);
    for (const TimedPose& p : gt) gt_ns.push_back(std::llround(p.timestamp_s * 1e9));
    const auto with_pose = internal::AssociateNearest(frame_ns, gt_ns, window_ns);
    std::vector<std::pair<size_t, size_t>> kept;
    for (const auto& [f, g] : with_pose) {
      kept.push_back(pairs[f]);
      frame_poses.push_back(gt[g].world_T_sensor);
    }
    summary.skipped_no_pose = static_cast<int64_t>(pairs.size() - kept.size());
    pairs = std::move(kept);
  }
  if (pairs.empty())
    return InvalidArgumentError(fmt::format("{}: no depth image has a colour image{} within {} s", options.in_dir.string(),
                                            has_gt ? " and a ground-truth pose" : "", options.max_time_difference_s));
  const size_t n = options.max_frames >= 0 ? std::min<size_t>(pairs.size(), options.max_frames) : pairs.size();

  const fs::path first_depth_path = options.in_dir / depth[pairs[0].first].file;
  HOLOCAP_ASSIGN_OR_RETURN(DepthImage first_depth, ReadDepthPng(first_depth_path, kTumDepthUnitM));
  HOLOCAP_ASSIGN_OR_RETURN(ImageShape color_shape, ProbeImage(options.in_dir / rgb[pairs[0].second].file));
  const auto& [fx, fy, cx, cy] = options.intrinsics;
  calib::Sensor sensor;
  sensor.id = "kinect";
  sensor.serial = "tum";
  sensor.depth = CameraModel::Pinhole(first_depth.width(), first_depth.height(), fx, fy, cx, cy);
  sensor.color = CameraModel::Pinhole(color_shape.width, color_shape.height, fx, fy, cx, cy);
  sensor.depth_unit_m = kTumDepthUnitM;
  sensor.min_depth_m = 0.4;
  sensor.max_depth_m = 8.0;
  if (has_gt) sensor.world_T_depth = frame_poses[0];
  calib::Rig rig;
  rig.sensors.push_back(sensor);
  summary.intrinsics_source = fmt::format("fx={} fy={} cx={} cy={}", fx, fy, cx, cy);

  SequenceInfo info;
  info.name = options.name.empty() ? fs::absolute(options.in_dir).lexically_normal().filename().string() : options.name;
  if (info.name.empty()) info.name = "tum";
  info.fps = options.fps;
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SequenceWriter> writer,
                           SequenceWriter::Create(options.out_dir, info, rig, {.overwrite = options.overwrite}));
  std::vector<TimedPose> poses;
  for (size_t i = 0; i < n; ++i) {
    const Entry& d = depth[pairs[i].first];
    const fs::path depth_path = options.in_dir / d.file;
    HOLOCAP_ASSIGN_OR_RETURN(DepthImage image, ReadDepthPng(depth_path, kTumDepthUnitM));
    if (image.width() != sensor.depth.width || image.height() != sensor.depth.height)
      return InvalidArgumentError(fmt::format("{}: image is {}x{}, the first depth image is {}x{}", depth_path.string(),
                                              image.width(), image.height(), sensor.depth.width, sensor.depth.height));
    FrameSet set;
    set.index = static_cast<int64_t>(i);
    set.rig_time_ns = d.stamp_ns;
    Frame frame;
    frame.stamp_ns = d.stamp_ns;
    frame.depth = std::move(image);
    set.frames.push_back(std::move(frame));
    HOLOCAP_RETURN_IF_ERROR(writer->WriteFrameSet(set));
    HOLOCAP_RETURN_IF_ERROR(writer->CopyColorFile(0, set.index, options.in_dir / rgb[pairs[i].second].file));
    if (has_gt) poses.push_back({.timestamp_s = d.stamp_ns / 1e9, .world_T_sensor = frame_poses[i]});
  }
  if (has_gt) HOLOCAP_RETURN_IF_ERROR(writer->WriteGroundTruthTrajectory(poses));
  HOLOCAP_RETURN_IF_ERROR(writer->Finish());
  summary.frames_written = static_cast<int64_t>(n);
  summary.trajectory = has_gt;
  return summary;
}

}  // namespace holocap::capture
